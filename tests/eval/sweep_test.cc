#include "eval/sweep.h"

#include <filesystem>
#include <fstream>

#include "cli/dataset_args.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "sim/sim.h"
#include "tests/test_util.h"

namespace ratslam::eval {
namespace {

using ::ratslam::testing::IsOk;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

TEST(SweepTest, ParsesRanges) {
  EXPECT_THAT(ParseRange("0.1:0.3:0.1").value(), ElementsAre(0.1, 0.2, 0.3));
  EXPECT_THAT(ParseRange("0.05").value(), ElementsAre(0.05));
  EXPECT_THAT(ParseRange("0.3:0.1:0.1").status().message(), HasSubstr("A <= B"));
  EXPECT_THAT(ParseRange("0.1:0.2").status().message(), HasSubstr("A:B:STEP"));
  EXPECT_THAT(ParseRange("a:b:c").status().message(), HasSubstr("not a number"));
}

RatSlamOptions SimOptions() {
  RatSlamOptions o;
  o.mutable_local_view()->set_template_x_size(40);
  o.mutable_local_view()->set_template_y_size(15);
  o.mutable_local_view()->set_vt_shift_match(4);
  o.mutable_pose_cells()->set_pc_dim_xy(30);
  o.mutable_pose_cells()->set_pc_cell_x_size(2);
  o.mutable_pose_cells()->set_exp_delta_pc_threshold(1);
  o.mutable_experience_map()->set_exp_loops(20);
  return o;
}

TEST(SweepTest, EveryPairRunsAsAFullRunWouldWhateverTheThreads) {
  sim::LoopSequenceOptions loop;
  loop.noise.rot_bias = 0.01;
  std::unique_ptr<dataset::Dataset> dataset = sim::MakeLoopDataset(loop);
  const RatSlamOptions base = SimOptions();
  absl::StatusOr<CachedFrames> frames = CacheFrames(base, *dataset, false);
  ASSERT_THAT(frames, IsOk());
  SweepOptions options;
  options.s_c = {0.03, 0.06};
  options.s_m = {0.03, 0.06};
  options.progress = false;
  options.threads = 1;
  absl::StatusOr<std::vector<SweepPoint>> one = RunSweep(base, *frames, options);
  options.threads = 2;
  absl::StatusOr<std::vector<SweepPoint>> two = RunSweep(base, *frames, options);
  ASSERT_TRUE(one.ok() && two.ok());
  ASSERT_EQ(one->size(), 3u);  // (0.03, 0.03), (0.06, 0.03), (0.06, 0.06): s_m <= s_c only
  EXPECT_EQ((*one)[1].s_c, 0.06);
  EXPECT_EQ((*one)[1].s_m, 0.03);
  for (size_t k = 0; k < one->size(); ++k) {
    EXPECT_EQ((*one)[k].runs[0].landmarks, (*two)[k].runs[0].landmarks);
    EXPECT_EQ((*one)[k].runs[0].ate->mean, (*two)[k].runs[0].ate->mean);
  }
  // The same as running the engine on the images with those thresholds.
  RatSlamOptions o = base;
  o.mutable_local_view()->set_vt_create_threshold(0.06);
  o.mutable_local_view()->set_vt_recognize_threshold(0.03);
  auto engine = std::move(*Engine::Create(o));
  auto map = engine->NewMap();
  Agent agent = engine->NewAgent();
  RunOptions run_options;
  run_options.progress = false;
  absl::StatusOr<RunResult> full = RunDataset(*engine, *map, agent, *dataset, run_options);
  ASSERT_TRUE(full.ok());
  const RunSummary direct = Summarise(*map, *full, Alignment::kSe3);
  EXPECT_EQ((*one)[1].runs[0].landmarks, direct.landmarks);
  EXPECT_EQ((*one)[1].runs[0].experiences, direct.experiences);
  EXPECT_EQ((*one)[1].runs[0].ate->mean, direct.ate->mean);
  // More landmarks at the lower creation threshold.
  EXPECT_GT((*one)[0].runs[0].landmarks, (*one)[1].runs[0].landmarks);

  const std::string csv = (std::filesystem::path(::testing::TempDir()) / "sweep.csv").string();
  ASSERT_TRUE(WriteSweepCsv(*one, csv).ok());
  std::ifstream in(csv);
  std::string header, line;
  std::getline(in, header);
  EXPECT_THAT(header, HasSubstr("s_c,s_m,runs,landmarks"));
  size_t rows = 0;
  while (std::getline(in, line)) ++rows;
  EXPECT_EQ(rows, 3u);
}

TEST(SweepTest, ParsesSeeds) {
  EXPECT_THAT(cli::ParseSeeds("1,2,5").value(), ElementsAre(1, 2, 5));
  EXPECT_THAT(cli::ParseSeeds("1-3,7").value(), ElementsAre(1, 2, 3, 7));
  EXPECT_THAT(cli::ParseSeeds("4").value(), ElementsAre(4));
  EXPECT_THAT(cli::ParseSeeds("3-1").status().message(), HasSubstr("A <= B"));
  EXPECT_THAT(cli::ParseSeeds("x").status().message(), HasSubstr("not a seed"));
  EXPECT_THAT(cli::ParseSeeds("").status().message(), HasSubstr("no seed"));
  EXPECT_THAT(cli::ParseSeeds("1-5000").status().message(), HasSubstr("at most 1000"));
}

// Each seed's odometry, over the same cached views: the runs differ where the odometry
// does, the repetition of one seed gives that seed's run, and the sweep's figures are the
// means over them.
TEST(SweepTest, RepeatsOverOdometrySeeds) {
  cli::DatasetArgs args;  // the built-in loop
  absl::StatusOr<std::vector<std::vector<Odometry>>> odometry = cli::OdometryForSeeds(args, {1, 2, 1});
  ASSERT_THAT(odometry, IsOk());
  ASSERT_EQ(odometry->size(), 3u);
  EXPECT_NE((*odometry)[0][10].v_rot, (*odometry)[1][10].v_rot);
  EXPECT_EQ((*odometry)[0][10].v_rot, (*odometry)[2][10].v_rot);

  std::unique_ptr<dataset::Dataset> dataset = *cli::OpenDatasetFromArgs(args);
  const RatSlamOptions base = SimOptions();
  absl::StatusOr<CachedFrames> frames = CacheFrames(base, *dataset, false);
  ASSERT_THAT(frames, IsOk());
  SweepOptions options;
  options.s_c = {0.06};
  options.s_m = {0.03};
  options.odometry_runs = *odometry;
  options.progress = false;
  absl::StatusOr<std::vector<SweepPoint>> points = RunSweep(base, *frames, options);
  ASSERT_THAT(points, IsOk());
  ASSERT_EQ(points->size(), 1u);
  const std::vector<RunSummary>& runs = (*points)[0].runs;
  ASSERT_EQ(runs.size(), 3u);
  EXPECT_NE(runs[0].ate->mean, runs[1].ate->mean);
  EXPECT_EQ(runs[0].ate->mean, runs[2].ate->mean);
  EXPECT_EQ(runs[0].landmarks, runs[1].landmarks);  // the views decide the landmarks
  const Spread spread = SpreadOf(runs, [](const RunSummary& r) { return std::optional(r.ate->mean); });
  EXPECT_NEAR(spread.mean, (2 * runs[0].ate->mean + runs[1].ate->mean) / 3, 1e-12);
  EXPECT_GT(spread.std, 0);

  absl::StatusOr<std::vector<RepeatedRun>> adaptive =
      RunRepeated(WithAdaptiveThresholds(base), *frames, *odometry, Alignment::kSe3);
  ASSERT_THAT(adaptive, IsOk());
  ASSERT_EQ(adaptive->size(), 3u);
  EXPECT_TRUE((*adaptive)[0].summary.adaptive_thresholds);
  EXPECT_NE((*adaptive)[0].summary.final_thresholds.create,
            ConfiguredThresholds(WithAdaptiveThresholds(base).local_view()).create);

  // Seeds of the noise are meaningless for a dataset's own odometry.
  args.path = ".";
  args.odometry = "dataset";
  EXPECT_THAT(cli::OdometryForSeeds(args, {1}).status().message(), HasSubstr("--odometry groundtruth"));
}

TEST(SweepTest, InvalidThresholdsAreRefused) {
  CachedFrames frames;
  SweepOptions options;
  options.s_c = {0.05};
  options.s_m = {0.1};
  EXPECT_THAT(RunSweep(SimOptions(), frames, options).status().message(), HasSubstr("s_m <= s_c"));
  options.s_c = {2.0};
  options.s_m = {0.1};
  EXPECT_THAT(RunSweep(SimOptions(), frames, options).status().message(), HasSubstr("vt_create_threshold"));
}

}  // namespace
}  // namespace ratslam::eval
