#include "eval/offline_run.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_split.h"
#include "core/angles.h"
#include "dataset/trajectory_io.h"
#include "eval/recognition.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "sim/sim.h"
#include "tests/test_util.h"

namespace ratslam::eval {
namespace {

using ::ratslam::testing::IsOk;

namespace fs = std::filesystem;

RatSlamOptions SimOptions() {
  RatSlamOptions o;
  o.mutable_local_view()->set_template_x_size(40);
  o.mutable_local_view()->set_template_y_size(15);
  o.mutable_local_view()->set_vt_shift_match(4);
  o.mutable_local_view()->set_vt_create_threshold(0.06);
  o.mutable_local_view()->set_vt_recognize_threshold(0.03);
  o.mutable_pose_cells()->set_pc_dim_xy(30);
  o.mutable_pose_cells()->set_pc_cell_x_size(2);
  o.mutable_pose_cells()->set_exp_delta_pc_threshold(1);
  o.mutable_pose_cells()->set_pc_vt_restore(0.04);
  o.mutable_experience_map()->set_exp_loops(20);
  return o;
}

// One run of the simulated loop, shared by the tests (they only read it).
struct SharedRun {
  SharedRun() {
    sim::LoopSequenceOptions sequence;
    sequence.noise.rot_bias = 0.01;
    sequence.noise.trans_sigma = 0.05;
    sequence.noise.rot_sigma = 0.01;
    dataset = sim::MakeLoopDataset(sequence);
    engine = std::move(*Engine::Create(SimOptions()));
    map = engine->NewMap();
    agent = engine->NewAgent();
    RunOptions options;
    options.keep_views = true;
    options.progress = false;
    absl::StatusOr<RunResult> result = RunDataset(*engine, *map, agent, *dataset, options);
    EXPECT_THAT(result, IsOk());
    if (result.ok()) run = std::move(*result);
  }
  std::unique_ptr<dataset::Dataset> dataset;
  std::unique_ptr<Engine> engine;
  std::unique_ptr<Map> map;
  Agent agent;
  RunResult run;
};

class OfflineRunTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { shared_ = new SharedRun(); }
  static void TearDownTestSuite() { delete shared_; }
  void SetUp() override { ASSERT_EQ(shared_->run.frames.size(), shared_->dataset->size()); }
  static SharedRun* shared_;
  dataset::Dataset* dataset_ = shared_->dataset.get();
  Map* map_ = shared_->map.get();
  const RunResult& run_ = shared_->run;
};
SharedRun* OfflineRunTest::shared_ = nullptr;

TEST_F(OfflineRunTest, ASimulatedLoopClosesAndBeatsOdometry) {
  ASSERT_EQ(run_.frames.size(), dataset_->size());
  EXPECT_EQ(run_.views.size(), dataset_->size() * 600);
  const RunSummary s = Summarise(*map_, run_, Alignment::kSe3);
  EXPECT_EQ(s.frames, dataset_->size());
  EXPECT_EQ(s.landmarks, map_->templates().size());
  EXPECT_EQ(s.frames_created, s.landmarks);
  EXPECT_EQ(s.frames_created + s.frames_matched + s.frames_without_landmark, s.frames);
  EXPECT_GT(s.loop_closures, 10u);
  ASSERT_TRUE(s.ate && s.map_ate && s.odometry_ate);
  EXPECT_EQ(s.ate->n, s.frames);
  EXPECT_EQ(s.map_ate->n, s.experiences);
  EXPECT_LT(s.map_ate->mean * 4, s.odometry_ate->mean);
  EXPECT_LT(s.ate->mean, s.odometry_ate->mean);
  EXPECT_EQ(s.map_bytes, map_->ToSnapshot().ByteSizeLong());
}

TEST_F(OfflineRunTest, TruthThatIsNoPositionGivesNoPositionError) {
  // Nordland's truth, the frame's place along the route: revisits still count, no ATE.
  RunResult places = run_;
  places.truth_is_position = false;
  const RunSummary s = Summarise(*map_, places, Alignment::kSe3);
  EXPECT_FALSE(s.ate || s.map_ate || s.engine_map_ate || s.odometry_ate);
  EXPECT_EQ(s.revisits.has_value(), Summarise(*map_, run_, Alignment::kSe3).revisits.has_value());
  EXPECT_EQ(s.landmarks, map_->templates().size());
}

TEST_F(OfflineRunTest, WritesTrajectoriesFramesAndSummary) {
  const RunSummary s = Summarise(*map_, run_, Alignment::kSe3);
  const std::string dir = (fs::path(::testing::TempDir()) / "offline_run_out" / "nested").string();
  fs::remove_all(dir);
  ASSERT_TRUE(WriteRun(dir, run_, s, R"({"dataset": "sim"})").ok());

  absl::StatusOr<dataset::Trajectory> tum = dataset::ReadTumTrajectory(dir + "/trajectory.tum");
  ASSERT_THAT(tum, IsOk());
  ASSERT_EQ(tum->size(), run_.frames.size());
  absl::StatusOr<dataset::Trajectory> kitti = dataset::ReadKittiTrajectory(dir + "/trajectory.kitti");
  ASSERT_THAT(kitti, IsOk());
  ASSERT_EQ(kitti->size(), run_.frames.size());
  for (size_t i : {size_t{0}, size_t{100}, run_.frames.size() - 1}) {
    const Pose2D& p = run_.frames[i].result.pose;
    EXPECT_NEAR(tum->positions[i].x(), p.x, 1e-5);
    EXPECT_NEAR(tum->positions[i].y(), p.y, 1e-5);
    // KITTI's camera frame: z forward (our x), x right (our -y).
    EXPECT_NEAR(kitti->positions[i].z(), p.x, 1e-5);
    EXPECT_NEAR(kitti->positions[i].x(), -p.y, 1e-5);
    const Eigen::Matrix3d r = kitti->orientations[i].toRotationMatrix();
    EXPECT_NEAR(std::atan2(-r(0, 2), r(2, 2)), p.theta, 1e-6);
  }

  std::ifstream csv(dir + "/frames.csv");
  std::string header, line;
  std::getline(csv, header);
  EXPECT_EQ(header.substr(0, 48), "frame,t,landmark,template,distance,s_c,s_m,exper");
  size_t rows = 0;
  while (std::getline(csv, line)) {
    // The thresholds each frame was decided under.
    const std::vector<std::string> fields = absl::StrSplit(line, ',');
    ASSERT_GT(fields.size(), 6u);
    EXPECT_NEAR(std::stod(fields[5]), run_.frames[rows].result.thresholds.create, 1e-6) << line;
    EXPECT_NEAR(std::stod(fields[6]), run_.frames[rows].result.thresholds.recognize, 1e-6) << line;
    ++rows;
  }
  EXPECT_EQ(rows, run_.frames.size());

  std::ifstream json_file(dir + "/summary.json");
  const nlohmann::json j = nlohmann::json::parse(json_file);
  EXPECT_EQ(j["dataset"], "sim");
  EXPECT_EQ(j["frames"], run_.frames.size());
  EXPECT_EQ(j["landmarks"], s.landmarks);
  EXPECT_EQ(j["experiences"], s.experiences);
  EXPECT_EQ(j["links"], s.links);
  EXPECT_EQ(j["map_bytes"], s.map_bytes);
  EXPECT_GT(j["seconds"].get<double>(), 0);
  EXPECT_NEAR(j["ate"]["rmse"].get<double>(), s.ate->rmse, 1e-12);
  ASSERT_TRUE(s.revisits);
  EXPECT_EQ(j["revisits"]["frames"], s.revisits->frames);
  EXPECT_EQ(j["revisits"]["matched_right"], s.revisits->matched_right);
  EXPECT_EQ(j["revisits"]["false_recognitions"], s.revisits->false_recognitions);
}

TEST_F(OfflineRunTest, TheLoopsLapsAfterTheFirstAreRecognisedAsItsPlaces) {
  const RunSummary s = Summarise(*map_, run_, Alignment::kSe3);
  ASSERT_TRUE(s.revisits);
  const RevisitRecognition& r = *s.revisits;
  // Every lap after the first comes back to the first one's places.
  EXPECT_GT(r.frames, run_.frames.size() / 3);
  EXPECT_EQ(r.matched_right + r.matched_other + r.matched_unknown + r.in_gap + r.created, r.frames);
  EXPECT_EQ(r.matched_unknown, 0u);  // every landmark was made in this run, with ground truth
  EXPECT_GT(r.matched_right, r.frames / 4);
  EXPECT_LT(r.false_recognitions * 20, r.recognitions);
}

// Two laps of a 30 m square at 1 m/s, one frame a second. The first lap makes a landmark
// per frame; each stretch of the second is one case, with the counts it must add.
TEST(RevisitRecognitionTest, CountsEachRevisitByWhatItGotAndEachRecognitionByItsPlace) {
  constexpr int kLap = 120;
  auto place = [](int s) {
    const int side = (s / 30) % 4, along = s % 30;
    const double heading = side * kPi / 2;
    const Pose2D corners[] = {{0, 0, 0}, {30, 0, 0}, {30, 30, 0}, {0, 30, 0}};
    return Pose2D{corners[side].x + along * std::cos(heading), corners[side].y + along * std::sin(heading), heading};
  };
  RunResult run;
  uint32_t next_landmark = 0;
  auto add = [&](double t, std::optional<Pose2D> truth, LandmarkKind kind, uint32_t id) {
    FrameRecord f;
    f.index = run.frames.size();
    f.timestamp = t;
    f.truth = truth;
    f.result.landmark.kind = kind;
    f.result.landmark.id = kind == LandmarkKind::kCreated ? next_landmark++ : id;
    run.frames.push_back(f);
  };
  for (int p = 0; p < kLap; ++p) add(p, place(p), LandmarkKind::kCreated, 0);
  const auto matched = LandmarkKind::kMatched;
  uint32_t recent = 0;
  for (int p = 0; p < kLap; ++p) {
    const double t = kLap + p;
    Pose2D at = place(p);
    const auto u = static_cast<uint32_t>(p);
    if (p < 40) {
      add(t, at, matched, u);  // the landmark of its place: right
    } else if (p < 50) {
      add(t, at, matched, (u + kLap / 2) % kLap);  // across the square, 30 m or more: other, false
    } else if (p < 55) {
      add(t, at, matched, u - 15);  // 15 m back: other, neither this place nor another
    } else if (p < 60) {
      add(t, at, LandmarkKind::kNone, 0);  // the gap
    } else if (p < 70) {
      add(t, at, LandmarkKind::kCreated, 0);  // a new landmark
    } else if (p < 75) {
      at.y += 2.5;  // across the street, still within 3 m: right
      add(t, at, matched, u);
    } else if (p < 80) {
      at.theta += 0.7;  // facing 40 degrees away: no revisit, but a recognition
      add(t, at, matched, u);
    } else if (p < 85) {
      at.y += 4;  // 4 m away: no revisit, but a recognition
      add(t, at, matched, u);
    } else if (p < 90) {
      add(t, at, matched, 1000);  // a landmark of a map made before the run: unknown place
    } else if (p == 95) {
      recent = next_landmark;
      add(t, at, LandmarkKind::kCreated, 0);
    } else if (p > 95 && p < 100) {
      add(t, at, matched, recent);  // made a second ago: other, and no recognition
    } else {
      if (p >= 90) at.theta = WrapToPi(at.theta);  // the last side's heading, -90 degrees for 270
      add(t, at, LandmarkKind::kNone, 0);
    }
  }
  // A landmark made without ground truth has no place; a frame without it counts nowhere.
  const uint32_t unplaced = next_landmark;
  add(2 * kLap, std::nullopt, LandmarkKind::kCreated, 0);
  add(2 * kLap + 1, place(0), matched, unplaced);
  add(2 * kLap + 2, std::nullopt, matched, 0);

  const std::optional<RevisitRecognition> r = MeasureRevisits(run);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->frames, 111u);
  EXPECT_EQ(r->matched_right, 45u);
  EXPECT_EQ(r->matched_other, 19u);
  EXPECT_EQ(r->matched_unknown, 6u);
  EXPECT_EQ(r->in_gap, 30u);
  EXPECT_EQ(r->created, 11u);
  EXPECT_EQ(r->recognitions, 70u);
  EXPECT_EQ(r->false_recognitions, 10u);

  // Without ground truth there is nothing to measure.
  for (FrameRecord& f : run.frames) f.truth.reset();
  EXPECT_FALSE(MeasureRevisits(run));
}

TEST_F(OfflineRunTest, AnUnwritableDirectoryIsReported) {
  const RunSummary s = Summarise(*map_, run_, Alignment::kSe3);
  const std::string file = (fs::path(::testing::TempDir()) / "a_file").string();
  std::ofstream(file) << "x";
  absl::Status status = WriteRun(file + "/sub", run_, s, "");
  EXPECT_FALSE(status.ok());
  EXPECT_THAT(status.message(), ::testing::HasSubstr("a_file"));
}

}  // namespace
}  // namespace ratslam::eval

namespace ratslam::eval {
namespace {

// The built-in loop's first lap as the route, and the same frames again as its revisit:
// one image at a time the revisit is answered as the route's own frames, and mapped on as
// a stream it matches the route's landmarks, rightly.
TEST(RecognitionTest, ARevisitOfTheSameFramesIsRecognisedAsTheRouteItself) {
  sim::LoopSequenceOptions loop;
  loop.laps = 1;
  loop.noise.rot_bias = 0.01;
  std::unique_ptr<dataset::Dataset> route = sim::MakeLoopDataset(loop), revisit = sim::MakeLoopDataset(loop);
  RatSlamOptions options = *LoadOptionsFile(ratslam::testing::SourcePath("config/sim_loop_adaptive.pbtxt"));
  absl::StatusOr<RecognitionReport> report = MeasureRecognition(options, *route, revisit.get(), {}, 5, false);
  ASSERT_THAT(report, IsOk());
  const RecognitionShares& own = report->own_route;
  EXPECT_EQ(own.frames, route->size());
  EXPECT_EQ(own.found + own.ambiguous + own.not_found, own.frames);
  EXPECT_GT(own.found, own.frames * 8 / 10);
  EXPECT_GT(own.found_right, own.found * 8 / 10);
  EXPECT_EQ(report->revisit.found, own.found);
  EXPECT_EQ(report->revisit.found_right, own.found_right);
  EXPECT_GT(report->revisit_matched_to_route, report->revisit_frames / 4);
  EXPECT_GT(report->revisit_matched_right, report->revisit_matched_to_route * 9 / 10);
  EXPECT_TRUE(report->adaptive_thresholds);
  const nlohmann::json j = nlohmann::json::parse(RecognitionJson(*report));
  EXPECT_EQ(j["own_route"]["found"], own.found);
  EXPECT_EQ(j["revisit_stream"]["frames"], report->revisit_frames);
}

}  // namespace
}  // namespace ratslam::eval

namespace ratslam::eval {
namespace {

// The clusters' run of the local view alone decides as the engine does, adaptive
// thresholds included.
TEST(LocalViewRunTest, DecidesAsTheEngineDoesWithAdaptiveThresholds) {
  sim::LoopSequenceOptions loop;
  loop.noise.rot_bias = 0.01;
  const RatSlamOptions options = *LoadOptionsFile(ratslam::testing::SourcePath("config/sim_loop_adaptive.pbtxt"));
  std::unique_ptr<dataset::Dataset> a = sim::MakeLoopDataset(loop), b = sim::MakeLoopDataset(loop);
  absl::StatusOr<LocalViewRun> local = RunLocalView(options.local_view(), *a, false);
  ASSERT_THAT(local, IsOk());
  auto engine = std::move(*Engine::Create(options));
  auto map = engine->NewMap();
  Agent agent = engine->NewAgent();
  RunOptions run_options;
  run_options.progress = false;
  absl::StatusOr<RunResult> full = RunDataset(*engine, *map, agent, *b, run_options);
  ASSERT_THAT(full, IsOk());
  EXPECT_TRUE(local->adaptive_thresholds);
  EXPECT_EQ(local->templates.size(), map->templates().size());
  EXPECT_EQ(local->thresholds.create, map->thresholds().create);
  EXPECT_EQ(local->thresholds.recognize, map->thresholds().recognize);
  EXPECT_NE(local->thresholds.create, ConfiguredThresholds(options.local_view()).create);
  ASSERT_EQ(local->cluster.size(), full->frames.size());
  for (size_t i = 0; i < full->frames.size(); ++i) {
    const LandmarkEvent& e = full->frames[i].result.landmark;
    EXPECT_EQ(local->cluster[i], e.kind == LandmarkKind::kNone ? std::nullopt : std::optional<uint32_t>(e.id)) << i;
  }
}

}  // namespace
}  // namespace ratslam::eval
