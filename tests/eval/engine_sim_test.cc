// The engine on the simulated loop: the tests that need the simulator's rendered images,
// its odometry and its ground truth. They are eval's tests because the simulator is eval's;
// core_tests links neither eval nor OpenCV (tests/core/engine_test.cc has the engine's
// tests that need no images).
#include "core/engine.h"

#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <vector>

#include "core/angles.h"
#include "core/view_preprocessor.h"
#include "eval/ate.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "sim/sim.h"
#include "tests/engine_run.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {
using ::ratslam::testing::EngineRun;
using ::ratslam::testing::IsOk;
using ::ratslam::testing::RestoredThroughBytes;
using ::ratslam::testing::StartEngineRun;
using ::ratslam::testing::StatusIs;
using ::ratslam::testing::StepFrames;
using ::testing::HasSubstr;

enum class Rule { kOneThreshold, kTwoThresholds, kAdaptive };

RatSlamOptions SimOptions(Rule rule) {
  RatSlamOptions o;
  LocalViewOptions& lv = *o.mutable_local_view();
  lv.set_template_x_size(40);
  lv.set_template_y_size(15);
  lv.set_vt_shift_match(4);
  lv.set_vt_step_match(1);
  switch (rule) {
    case Rule::kOneThreshold:
      lv.set_vt_match_threshold(0.03);
      break;
    case Rule::kTwoThresholds:
      lv.set_vt_create_threshold(0.06);
      lv.set_vt_recognize_threshold(0.03);
      break;
    case Rule::kAdaptive:
      lv.set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_ADAPTIVE);
      break;
  }
  o.mutable_pose_cells()->set_pc_dim_xy(30);
  o.mutable_pose_cells()->set_pc_cell_x_size(2.0);
  o.mutable_pose_cells()->set_exp_delta_pc_threshold(1.0);
  o.mutable_pose_cells()->set_pc_vt_restore(0.04);
  o.mutable_experience_map()->set_exp_loops(20);
  return o;
}

sim::LoopSequenceOptions SequenceOptions(int laps, double rot_bias) {
  sim::LoopSequenceOptions s;
  s.laps = laps;
  s.noise.rot_bias = rot_bias;
  s.noise.trans_sigma = 0.05;
  s.noise.rot_sigma = 0.01;
  return s;
}

// Frames of a sequence with their images kept alive.
class Frames {
 public:
  explicit Frames(const sim::Simulation& sequence) : sequence_(sequence) {
    images_.resize(sequence.size());
    for (size_t i = 0; i < sequence.size(); ++i) sequence.Render(i, images_[i]);
  }
  size_t size() const { return images_.size(); }
  Frame Get(size_t i, bool with_image = true, bool with_odometry = true) const {
    Frame f;
    f.timestamp = sequence_.truth(i).t;
    const auto& cam = sequence_.camera();
    if (with_image) f.image = ImageView{images_[i].data(), cam.width, cam.height, cam.width, PixelFormat::kGray8};
    if (with_odometry) f.odometry = sequence_.odometry(i);
    return f;
  }

 private:
  const sim::Simulation& sequence_;
  std::vector<std::vector<uint8_t>> images_;
};

void ExpectSameResult(const FrameResult& a, const FrameResult& b, size_t i) {
  EXPECT_EQ(a.landmark.kind, b.landmark.kind) << i;
  EXPECT_EQ(a.landmark.id, b.landmark.id) << i;
  EXPECT_EQ(a.landmark.distance, b.landmark.distance) << i;
  EXPECT_EQ(a.action, b.action) << i;
  EXPECT_EQ(a.experience_id, b.experience_id) << i;
  EXPECT_EQ(a.pose.x, b.pose.x) << i;  // bit-identical, not merely close
  EXPECT_EQ(a.pose.y, b.pose.y) << i;
  EXPECT_EQ(a.pose.theta, b.pose.theta) << i;
  EXPECT_EQ(a.new_template, b.new_template) << i;
  EXPECT_EQ(a.new_experience, b.new_experience) << i;
  EXPECT_EQ(a.new_link, b.new_link) << i;
}

class EngineTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    sequence_ = new sim::Simulation(sim::MakeLoopSimulation(SequenceOptions(2, 0.01)));
    frames_ = new Frames(*sequence_);
  }
  static void TearDownTestSuite() {
    delete frames_;
    delete sequence_;
  }
  static sim::Simulation* sequence_;
  static Frames* frames_;
};
sim::Simulation* EngineTest::sequence_ = nullptr;
Frames* EngineTest::frames_ = nullptr;

TEST_F(EngineTest, IsDeterministic) {
  for (Rule rule : {Rule::kOneThreshold, Rule::kTwoThresholds, Rule::kAdaptive}) {
    EngineRun a = StartEngineRun(SimOptions(rule)), b = StartEngineRun(SimOptions(rule));
    StepFrames(a, *frames_, 0, frames_->size());
    StepFrames(b, *frames_, 0, frames_->size());
    ASSERT_EQ(a.results.size(), b.results.size());
    for (size_t i = 0; i < a.results.size(); ++i) ExpectSameResult(a.results[i], b.results[i], i);
    EXPECT_EQ(a.map->ToSnapshot().SerializeAsString(), b.map->ToSnapshot().SerializeAsString());
  }
}

class RestoreTest : public EngineTest, public ::testing::WithParamInterface<Rule> {};

TEST_P(RestoreTest, ExportedAndRestoredRunsContinueIdentically) {
  // Every place laid (the default): a resumed session's place history starts empty
  // (core/agent.h), so with places_where_recognised off it lays places while the history
  // refills where the whole run, recognising the route, laid none.
  RatSlamOptions options = SimOptions(GetParam());
  options.mutable_place_recognition()->set_places_where_recognised(true);
  EngineRun whole = StartEngineRun(options);
  StepFrames(whole, *frames_, 0, frames_->size());
  for (size_t cut : {size_t{1}, size_t{137}, size_t{420}, frames_->size() - 1}) {
    EngineRun first = StartEngineRun(options);
    StepFrames(first, *frames_, 0, cut);
    EngineRun resumed = RestoredThroughBytes(first);
    StepFrames(resumed, *frames_, cut, frames_->size());
    for (size_t i = cut; i < frames_->size(); ++i) ExpectSameResult(whole.results[i], resumed.results[i - cut], i);
    EXPECT_EQ(whole.map->ToSnapshot().SerializeAsString(), resumed.map->ToSnapshot().SerializeAsString())
        << "cut at " << cut;
    EXPECT_EQ(AgentToState(whole.agent).SerializeAsString(), AgentToState(resumed.agent).SerializeAsString());
  }
}

INSTANTIATE_TEST_SUITE_P(Rules, RestoreTest, ::testing::Values(Rule::kTwoThresholds, Rule::kAdaptive),
                         [](const ::testing::TestParamInfo<Rule>& param) {
                           return param.param == Rule::kAdaptive ? "Adaptive" : "TwoThresholds";
                         });

// Every decision of an adaptive map is eq. 5 under the thresholds it reports, taken over
// every template without pruning; the thresholds move from their start, s_m never above s_c.
TEST_F(EngineTest, AdaptiveThresholdsDecideByEquationFiveUnderTheThresholdsTheyReport) {
  const RatSlamOptions options = SimOptions(Rule::kAdaptive);
  EngineRun run = StartEngineRun(options);
  const LocalViewMatcher matcher(options.local_view());
  const Thresholds initial = ConfiguredThresholds(options.local_view());
  double moved = 0;
  for (size_t i = 0; i < frames_->size(); ++i) {
    const Thresholds before = run.map->thresholds();
    // Every template's exact distance to this frame's view, before the step adds one.
    const Frame frame = frames_->Get(i);
    ViewPreprocessor preprocessor(options.local_view());
    std::vector<uint8_t> view(static_cast<size_t>(matcher.cell_count()));
    ASSERT_TRUE(preprocessor.Process(*frame.image, view).ok());
    double nearest = std::numeric_limits<double>::infinity();
    for (uint32_t id = 0; id < run.map->templates().size(); ++id) {
      nearest = std::min(nearest, matcher.DistanceTo(run.map->templates(), id, view));
    }
    FrameResult r;
    ASSERT_TRUE(run.engine->Step(*run.map, run.agent, frame, &r).ok()) << i;
    EXPECT_EQ(r.thresholds.create, before.create) << i;
    EXPECT_EQ(r.thresholds.recognize, before.recognize) << i;
    ASSERT_LE(r.thresholds.recognize, r.thresholds.create) << i;
    const LandmarkKind expected = nearest <= before.recognize ? LandmarkKind::kMatched
                                  : nearest >= before.create  ? LandmarkKind::kCreated
                                                              : LandmarkKind::kNone;
    ASSERT_EQ(r.landmark.kind, expected) << "frame " << i << ": d(b) = " << nearest << ", s_m = " << before.recognize
                                         << ", s_c = " << before.create;
    moved = std::max(moved, std::fabs(run.map->thresholds().create - initial.create));
  }
  EXPECT_GT(moved, 0.005) << "the thresholds never left their start";
  const AdaptiveThresholds* adaptive = run.map->adaptive_thresholds();
  ASSERT_NE(adaptive, nullptr);
  EXPECT_EQ(adaptive->samples(),
            (frames_->size() - 1) * static_cast<uint64_t>(options.local_view().vt_adaptive().samples_per_frame()));
}

TEST_F(EngineTest, LoopClosuresOnTheBiasedLoopMakeABetterMapThanOdometry) {
  EngineRun run = StartEngineRun(SimOptions(Rule::kOneThreshold));
  StepFrames(run, *frames_, 0, frames_->size());
  std::vector<Pose2D> truth, dead_reckoned;
  Pose2D odo = sequence_->truth(0).pose;
  size_t second_lap_closures = 0;
  for (size_t i = 0; i < run.results.size(); ++i) {
    if (i > 0) {
      const double dt = sequence_->truth(i).t - sequence_->truth(i - 1).t;
      odo.theta = WrapToPi(odo.theta + sequence_->odometry(i).v_rot * dt);
      odo.x += sequence_->odometry(i).v_trans * dt * std::cos(odo.theta);
      odo.y += sequence_->odometry(i).v_trans * dt * std::sin(odo.theta);
    }
    if (run.results[i].new_experience) {
      truth.push_back(sequence_->truth(i).pose);
      dead_reckoned.push_back(odo);
    }
    if (i > run.results.size() / 2) second_lap_closures += run.results[i].loop_closure;
  }
  ASSERT_EQ(truth.size(), run.map->graph().size());
  EXPECT_GT(second_lap_closures, 20u);
  std::vector<Pose2D> relaxed;
  for (const Experience& e : run.map->graph().experiences()) relaxed.push_back({e.x, e.y, e.th});
  // Where each experience is in the final map against where it truly was; the same for
  // dead reckoning with the same odometry.
  const double map_error = eval::ComputePlanarAte(truth, relaxed).value().mean;
  const double odometry_error = eval::ComputePlanarAte(truth, dead_reckoned).value().mean;
  EXPECT_LT(map_error, 0.5 * odometry_error) << "map " << map_error << " m, odometry " << odometry_error << " m";
}

// The least-squares experience map: solved only when a loop closure adds a link, and a
// final map at least about as good as relaxation's on the biased loop.
TEST_F(EngineTest, TheLeastSquaresSolverMapsAsWellAndSolvesOnlyAtNewClosures) {
  auto map_error = [&](const RatSlamOptions& options, size_t* solves) {
    EngineRun run = StartEngineRun(options);
    StepFrames(run, *frames_, 0, frames_->size());
    std::vector<Pose2D> truth, mapped;
    for (size_t i = 0; i < run.results.size(); ++i) {
      const FrameResult& r = run.results[i];
      if (r.new_experience) truth.push_back(sequence_->truth(i).pose);
      if (solves != nullptr && r.relaxed) {
        ++*solves;
        EXPECT_EQ(r.action, ExperienceAction::kLinked) << i;
        EXPECT_TRUE(r.new_link.has_value()) << i;
      }
    }
    for (const Experience& e : run.map->graph().experiences()) mapped.push_back({e.x, e.y, e.th});
    return eval::ComputePlanarAte(truth, mapped).value().mean;
  };
  RatSlamOptions least_squares = SimOptions(Rule::kOneThreshold);
  least_squares.mutable_experience_map()->set_exp_solver(ExperienceMapOptions::SOLVER_LEAST_SQUARES);
  size_t solves = 0;
  const double relaxation_error = map_error(SimOptions(Rule::kOneThreshold), nullptr);
  const double least_squares_error = map_error(least_squares, &solves);
  EXPECT_GT(solves, 0u);
  // Measured: 1.05 m against 0.87 m on this short loop (1.05 against 1.04 before a young
  // map's templates injected as in OpenRatSLAM); the online solve lags relaxation a little
  // here, and the kept map is solved at the end for either.
  EXPECT_LT(least_squares_error, 1.3 * relaxation_error)
      << "least squares " << least_squares_error << " m, relaxation " << relaxation_error << " m";
}

TEST_F(EngineTest, RelaxingAroundTheAgentMapsAsWellAsRelaxingTheWholeGraph) {
  auto run_with_region = [&](int experiences) {
    RatSlamOptions options = SimOptions(Rule::kOneThreshold);
    options.mutable_experience_map()->set_exp_relax_experiences(experiences);
    EngineRun run = StartEngineRun(options);
    StepFrames(run, *frames_, 0, frames_->size());
    return run;
  };
  auto online_error = [&](const EngineRun& run) {
    std::vector<Pose2D> truth, online;
    for (size_t i = 0; i < run.results.size(); ++i) {
      truth.push_back(sequence_->truth(i).pose);
      online.push_back(run.results[i].pose);
    }
    return eval::ComputePlanarAte(truth, online).value().mean;
  };
  const EngineRun whole = run_with_region(0);
  // A region that reaches the whole loop is whole-graph relaxation, pose for pose.
  const EngineRun reaching = run_with_region(100000);
  ASSERT_EQ(reaching.results.size(), whole.results.size());
  for (size_t i = 0; i < whole.results.size(); ++i) {
    ASSERT_EQ(reaching.results[i].pose.x, whole.results[i].pose.x) << i;
    ASSERT_EQ(reaching.results[i].pose.y, whole.results[i].pose.y) << i;
  }
  // A region of a quarter of the loop's graph still maps it, if not as well: measured 2.46
  // against 2.13 m, and 3.04 m without relaxation (the same as a region of two, whose one
  // link a new experience already agrees with).
  ASSERT_GT(whole.map->graph().size(), 100u);
  const EngineRun near = run_with_region(32);
  RatSlamOptions unrelaxed = SimOptions(Rule::kOneThreshold);
  unrelaxed.mutable_experience_map()->set_exp_loops(0);
  EngineRun none = StartEngineRun(unrelaxed);
  StepFrames(none, *frames_, 0, frames_->size());
  EXPECT_LT(online_error(near), 1.25 * online_error(whole))
      << "32 experiences " << online_error(near) << " m, the whole graph " << online_error(whole) << " m";
  EXPECT_LT(online_error(near), online_error(none) - 0.25)
      << "32 experiences " << online_error(near) << " m, no relaxation " << online_error(none) << " m";
}

// Eq. 5's gap as the landmarks see it; a sequence of places may still close a loop there
// (EnginePlacesTest.ASequenceClosesALoopTheLandmarksLeaveInTheGap), so that is off here.
TEST_F(EngineTest, FramesWithoutALandmarkInjectNothingAndKeepTheExperience) {
  RatSlamOptions options = SimOptions(Rule::kTwoThresholds);
  options.mutable_place_recognition()->set_close_loops(false);
  EngineRun run = StartEngineRun(options);
  size_t gaps = 0;
  for (size_t i = 0; i < frames_->size(); ++i) {
    const PoseCellState before = run.agent.pose_cells;
    const ExperienceCursor cursor_before = run.agent.cursor;
    const size_t templates = run.map->templates().size();
    const size_t experiences = run.map->graph().size();
    FrameResult r;
    ASSERT_TRUE(run.engine->Step(*run.map, run.agent, frames_->Get(i), &r).ok());
    if (r.landmark.kind != LandmarkKind::kNone) continue;
    ++gaps;
    EXPECT_EQ(r.action, ExperienceAction::kStayed);
    EXPECT_EQ(run.map->templates().size(), templates);
    EXPECT_EQ(run.map->graph().size(), experiences);
    EXPECT_EQ(run.agent.pose_cells.current_template, before.current_template);
    EXPECT_EQ(run.agent.pose_cells.previous_template, before.previous_template);
    ASSERT_EQ(run.agent.pose_cells.decays.size(), before.decays.size());
    EXPECT_EQ(run.agent.cursor.current, cursor_before.current);
    // Odometry still integrates.
    EXPECT_GT(
        std::hypot(run.agent.cursor.accum_x - cursor_before.accum_x, run.agent.cursor.accum_y - cursor_before.accum_y),
        0.1);
  }
  EXPECT_GT(gaps, 50u);
}

TEST_F(EngineTest, OdometryOnlyFramesIntegrate) {
  EngineRun run = StartEngineRun(SimOptions(Rule::kOneThreshold));
  StepFrames(run, *frames_, 0, 10);
  FrameResult r;
  Frame f = frames_->Get(10, /*with_image=*/false);
  ASSERT_TRUE(run.engine->Step(*run.map, run.agent, f, &r).ok());
  EXPECT_EQ(r.landmark.kind, LandmarkKind::kNone);
  EXPECT_EQ(r.action, ExperienceAction::kStayed);
  const Pose2D& prev = run.results.back().pose;
  const double dt = sequence_->truth(10).t - sequence_->truth(9).t;
  EXPECT_NEAR(std::hypot(r.pose.x - prev.x, r.pose.y - prev.y), sequence_->odometry(10).v_trans * dt, 1e-9);
}

TEST_F(EngineTest, FramesWithoutOdometryUseVisualOdometry) {
  EngineRun run = StartEngineRun(SimOptions(Rule::kOneThreshold));
  FrameResult r;
  for (size_t i = 0; i < 20; ++i) {
    ASSERT_TRUE(run.engine->Step(*run.map, run.agent, frames_->Get(i, true, /*with_odometry=*/false), &r).ok());
    EXPECT_TRUE(r.visual_odometry);
  }
  EXPECT_GT(r.odometry.v_trans, 0);
  EXPECT_GT(std::hypot(r.pose.x, r.pose.y), 0.5);
}

TEST_F(EngineTest, PreprocessedViewsGiveTheSameRunAsImages) {
  EngineRun images = StartEngineRun(SimOptions(Rule::kTwoThresholds)),
            views = StartEngineRun(SimOptions(Rule::kTwoThresholds));
  StepFrames(images, *frames_, 0, 200);
  ViewPreprocessor preprocessor(SimOptions(Rule::kTwoThresholds).local_view());
  std::vector<uint8_t> cells(600);
  for (size_t i = 0; i < 200; ++i) {
    Frame f = frames_->Get(i);
    ASSERT_TRUE(preprocessor.Process(*f.image, cells).ok());
    f.image.reset();
    f.view = std::span<const uint8_t>(cells);
    FrameResult r;
    ASSERT_TRUE(views.engine->Step(*views.map, views.agent, f, &r).ok());
    ExpectSameResult(images.results[i], r, i);
  }
  // A view without odometry, or of the wrong size, is refused.
  Frame no_odometry = frames_->Get(200, false, false);
  no_odometry.view = std::span<const uint8_t>(cells);
  FrameResult r;
  EXPECT_THAT(views.engine->Step(*views.map, views.agent, no_odometry, &r).message(),
              HasSubstr("a frame carrying a view needs odometry"));
  Frame wrong = frames_->Get(200, false, true);
  wrong.view = std::span<const uint8_t>(cells.data(), 10);
  EXPECT_THAT(views.engine->Step(*views.map, views.agent, wrong, &r).message(), HasSubstr("has 10 cells"));
}

TEST_F(EngineTest, BadFramesAreRejectedAndChangeNothing) {
  EngineRun run = StartEngineRun(SimOptions(Rule::kTwoThresholds));
  StepFrames(run, *frames_, 0, 30);
  const std::string map_before = run.map->ToSnapshot().SerializeAsString();
  const std::string agent_before = AgentToState(run.agent).SerializeAsString();
  const std::vector<uint8_t> small(20 * 10, 128);
  struct Case {
    Frame frame;
    const char* message;
  };
  std::vector<Case> cases;
  Frame nan_odometry = frames_->Get(30);
  nan_odometry.odometry->v_trans = std::nan("");
  cases.push_back({nan_odometry, "odometry must be finite"});
  cases.push_back({frames_->Get(29), "timestamps must increase"});
  Frame inf_time = frames_->Get(30);
  inf_time.timestamp = INFINITY;
  cases.push_back({inf_time, "timestamp must be finite"});
  // Finite velocities whose motion over the frame is not (fuzz_stream's first find).
  Frame huge_rotation = frames_->Get(30);
  huge_rotation.odometry->v_rot = 1e306;
  cases.push_back({huge_rotation, "moves more than"});
  Frame far_future = frames_->Get(30);
  far_future.timestamp = 1e300;
  cases.push_back({far_future, "s after the previous frame's"});
  cases.push_back({frames_->Get(30, false, false), "needs an image, odometry, or both"});
  Frame small_image = frames_->Get(30);
  small_image.image = ImageView{small.data(), 20, 10, 20, PixelFormat::kGray8};
  cases.push_back({small_image, "smaller than the 40x15 template"});
  Frame short_stride = frames_->Get(30);
  short_stride.image->stride = 3;
  cases.push_back({short_stride, "stride"});
  for (const Case& c : cases) {
    FrameResult r;
    absl::Status s = run.engine->Step(*run.map, run.agent, c.frame, &r);
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument)) << c.message;
    EXPECT_THAT(s.message(), HasSubstr(c.message));
  }
  // Visual odometry regions that do not fit, on a frame that needs visual odometry.
  RatSlamOptions narrow = SimOptions(Rule::kTwoThresholds);
  narrow.mutable_visual_odometry()->set_vrot_image_x_max(400);
  EngineRun other = StartEngineRun(narrow);
  FrameResult r;
  EXPECT_THAT(other.engine->Step(*other.map, other.agent, frames_->Get(0, true, false), &r).message(),
              HasSubstr("vrot"));
  EXPECT_EQ(run.map->ToSnapshot().SerializeAsString(), map_before);
  EXPECT_EQ(AgentToState(run.agent).SerializeAsString(), agent_before);
  // A frame after the rejected ones is processed normally.
  EXPECT_TRUE(run.engine->Step(*run.map, run.agent, frames_->Get(30), &r).ok());
}

TEST_F(EngineTest, MismatchedMapsAndAgentsAreRefused) {
  EngineRun run = StartEngineRun(SimOptions(Rule::kTwoThresholds));
  RatSlamOptions bigger = SimOptions(Rule::kTwoThresholds);
  bigger.mutable_pose_cells()->set_pc_dim_xy(25);
  bigger.mutable_local_view()->set_template_x_size(30);
  EngineRun other = StartEngineRun(bigger);
  FrameResult r;
  EXPECT_EQ(run.engine->Step(*other.map, run.agent, frames_->Get(0), &r).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(run.engine->Step(*run.map, other.agent, frames_->Get(0), &r).code(), absl::StatusCode::kFailedPrecondition);
}

TEST_F(EngineTest, LocalisationReadsTheMapOnlyAndRelocalises) {
  EngineRun mapper = StartEngineRun(SimOptions(Rule::kOneThreshold));
  const size_t lap = frames_->size() / 2;
  StepFrames(mapper, *frames_, 0, lap);
  const std::string map_before = mapper.map->ToSnapshot().SerializeAsString();
  Agent visitor = mapper.engine->NewAgent();
  size_t matched = 0, closures = 0;
  std::optional<size_t> first_closure;
  for (size_t i = lap; i < frames_->size(); ++i) {
    Frame f = frames_->Get(i);
    FrameResult r;
    ASSERT_TRUE(mapper.engine->Localize(*mapper.map, visitor, f, &r).ok());
    EXPECT_NE(r.landmark.kind, LandmarkKind::kCreated);
    EXPECT_NE(r.action, ExperienceAction::kCreated);
    EXPECT_FALSE(r.new_template || r.new_experience || r.new_link);
    matched += r.landmark.kind == LandmarkKind::kMatched;
    if (r.loop_closure) {
      ++closures;
      if (!first_closure) first_closure = i;
    }
  }
  EXPECT_EQ(mapper.map->ToSnapshot().SerializeAsString(), map_before);
  EXPECT_GT(matched, lap / 2);
  EXPECT_GT(closures, 10u);
  ASSERT_TRUE(first_closure.has_value());
  EXPECT_TRUE(visitor.cursor.current.has_value());
}

TEST_F(EngineTest, TwoAgentsShareOneMap) {
  const RatSlamOptions options = SimOptions(Rule::kOneThreshold);
  EngineRun run = StartEngineRun(options);
  Agent second = run.engine->NewAgent();
  const size_t lap = frames_->size() / 2;
  // The second agent starts when the first is half a lap ahead, on the same route.
  size_t second_closures_into_first = 0;
  std::vector<bool> made_by_first;
  for (size_t i = 0; i < frames_->size(); ++i) {
    FrameResult r;
    ASSERT_TRUE(run.engine->Step(*run.map, run.agent, frames_->Get(i), &r).ok());
    if (r.new_experience) made_by_first.push_back(true);
    if (i >= lap / 2) {
      Frame f = frames_->Get(i - lap / 2);
      FrameResult r2;
      ASSERT_TRUE(run.engine->Step(*run.map, second, f, &r2).ok());
      if (r2.new_experience) made_by_first.push_back(false);
      if (r2.loop_closure && r2.experience_id && made_by_first[*r2.experience_id]) ++second_closures_into_first;
    }
  }
  EXPECT_EQ(made_by_first.size(), run.map->graph().size());
  EXPECT_GT(second_closures_into_first, 10u) << "the second agent should reuse the first agent's experiences";
  // The shared map stays consistent: every link joins existing experiences, every
  // experience names an existing template.
  for (const Link& l : run.map->graph().links()) {
    EXPECT_LT(l.from, run.map->graph().size());
    EXPECT_LT(l.to, run.map->graph().size());
  }
  for (const Experience& e : run.map->graph().experiences()) EXPECT_LT(e.template_id, run.map->templates().size());
}

// One image alone: the frames of the map's own route are found, those between the
// thresholds too unless another place is as near; a copy of a landmark elsewhere makes
// them ambiguous; noise is nowhere.
TEST_F(EngineTest, ImagesOfTheMapsOwnRouteAreRecognisedUnlessAnotherPlaceLooksAlike) {
  const RatSlamOptions options = SimOptions(Rule::kTwoThresholds);
  EngineRun run = StartEngineRun(options);
  const size_t lap = frames_->size() / 2;
  StepFrames(run, *frames_, 0, lap);
  size_t found = 0, in_gap_found = 0, in_gap = 0;
  for (size_t i = 0; i < lap; ++i) {
    Recognition r;
    ASSERT_TRUE(run.engine->Recognize(*run.map, *frames_->Get(i).image, {}, &r).ok());
    found += r.status == RecognitionStatus::kFound;
    if (r.landmark.kind == LandmarkKind::kNone && r.landmark.id != kNoId) {
      ++in_gap;
      in_gap_found += r.status == RecognitionStatus::kFound;
    }
    if (r.status == RecognitionStatus::kAmbiguous) {
      EXPECT_NE(r.rival, kNoId);
      EXPECT_GE(r.rival_distance, r.landmark.distance);
      EXPECT_LT(r.rival_distance, options.local_view().vt_create_threshold());
    }
  }
  EXPECT_GT(in_gap, lap / 10) << "the test wants frames between the thresholds";
  EXPECT_GT(in_gap_found, in_gap / 2);
  EXPECT_GT(found, lap * 8 / 10);

  // The same view stored again as a landmark no experience of the first links to.
  const Frame frame = frames_->Get(40);
  Recognition before;
  ASSERT_TRUE(run.engine->Recognize(*run.map, *frame.image, {}, &before).ok());
  ASSERT_EQ(before.status, RecognitionStatus::kFound);
  ASSERT_GT(before.landmark.distance, 0);
  // A copy of its landmark, elsewhere: as near, so ambiguous (the tie goes to the original).
  const auto cells = run.map->templates().cells(before.landmark.id);
  const uint32_t copy = run.map->AddTemplate(std::vector<uint8_t>(cells.begin(), cells.end()), 0, 0, 0);
  Recognition after;
  ASSERT_TRUE(run.engine->Recognize(*run.map, *frame.image, {}, &after).ok());
  EXPECT_EQ(after.status, RecognitionStatus::kAmbiguous);
  EXPECT_EQ(after.landmark.id, before.landmark.id);
  EXPECT_EQ(after.rival, copy);
  EXPECT_EQ(after.rival_distance, before.landmark.distance);
  // At a ratio of 1 only a rival strictly nearer would do.
  RecognitionOptions ties_found;
  ties_found.rival_ratio = 1.0;
  ASSERT_TRUE(run.engine->Recognize(*run.map, *frame.image, ties_found, &after).ok());
  EXPECT_EQ(after.status, RecognitionStatus::kFound);
  // The view itself, stored elsewhere: far nearer than anything, so found.
  const std::vector<uint8_t> view(run.engine->last_view().begin(), run.engine->last_view().end());
  const uint32_t exact = run.map->AddTemplate(view, 0, 0, 0);
  ASSERT_TRUE(run.engine->Recognize(*run.map, *frame.image, {}, &after).ok());
  EXPECT_EQ(after.status, RecognitionStatus::kFound);
  EXPECT_EQ(after.landmark.id, exact);
  EXPECT_EQ(after.rival, before.landmark.id);

  std::vector<uint8_t> noise(static_cast<size_t>(frame.image->width) * static_cast<size_t>(frame.image->height));
  for (size_t i = 0; i < noise.size(); ++i) noise[i] = static_cast<uint8_t>((i * 7919) % 251);
  Recognition nowhere;
  ASSERT_TRUE(run.engine
                  ->Recognize(*run.map,
                              ImageView{noise.data(), frame.image->width, frame.image->height, frame.image->width,
                                        PixelFormat::kGray8},
                              {}, &nowhere)
                  .ok());
  EXPECT_EQ(nowhere.status, RecognitionStatus::kNotFound);
  EXPECT_EQ(nowhere.landmark.id, kNoId);
}

// The map as kept is the least-squares solve of the graph; solving it never changes what
// the engine does next, and it travels with the snapshot.
TEST_F(EngineTest, TheKeptMapIsSolvedBesideTheEnginesOwnPoses) {
  const RatSlamOptions options = SimOptions(Rule::kOneThreshold);
  EngineRun plain = StartEngineRun(options), solving = StartEngineRun(options);
  const size_t half = frames_->size() / 2 + 60;  // into the second lap: loops are closed
  StepFrames(plain, *frames_, 0, half);
  StepFrames(solving, *frames_, 0, half);
  EXPECT_TRUE(solving.map->solved_poses().empty());
  solving.map->SolveKeptPoses();
  ASSERT_EQ(solving.map->solved_poses().size(), solving.map->graph().size());
  ExperienceGraph reference = solving.map->graph();
  reference.SolveLeastSquares();
  double moved = 0;
  for (uint32_t id = 0; id < reference.size(); ++id) {
    EXPECT_EQ(solving.map->solved_poses()[id].x, reference.experience(id).x) << id;
    EXPECT_EQ(solving.map->solved_poses()[id].theta, reference.experience(id).th) << id;
    moved = std::max(moved, std::hypot(reference.experience(id).x - solving.map->graph().experience(id).x,
                                       reference.experience(id).y - solving.map->graph().experience(id).y));
  }
  EXPECT_GT(moved, 0.01) << "the solve should move poses the relaxation left";

  // Through bytes: the solved poses come back, and the engine's are untouched.
  absl::StatusOr<std::unique_ptr<Map>> copy = Map::FromSnapshot(solving.map->ToSnapshot());
  ASSERT_THAT(copy, IsOk());
  EXPECT_EQ((*copy)->ToSnapshot().SerializeAsString(), solving.map->ToSnapshot().SerializeAsString());

  StepFrames(plain, *frames_, half, frames_->size());
  StepFrames(solving, *frames_, half, frames_->size());
  for (size_t i = 0; i < plain.results.size(); ++i) ExpectSameResult(plain.results[i], solving.results[i], i);
  // Solved poses cover the experiences there at the solve; later ones have none yet.
  EXPECT_LT(solving.map->solved_poses().size(), solving.map->graph().size());
}

// Agents mapping one adaptive map feed its thresholds together: every frame of either
// is sampled, and the same interleaving gives the same map, thresholds and all.
TEST_F(EngineTest, TwoAgentsOnOneAdaptiveMapShareItsThresholds) {
  const RatSlamOptions options = SimOptions(Rule::kAdaptive);
  auto run_both = [&] {
    EngineRun run = StartEngineRun(options);
    Agent second = run.engine->NewAgent();
    const size_t half = frames_->size() / 2;
    for (size_t i = 0; i < half; ++i) {
      FrameResult r;
      EXPECT_TRUE(run.engine->Step(*run.map, run.agent, frames_->Get(i), &r).ok());
      EXPECT_TRUE(run.engine->Step(*run.map, second, frames_->Get(half + i), &r).ok());
    }
    return run;
  };
  EngineRun a = run_both(), b = run_both();
  const uint64_t per_frame = static_cast<uint64_t>(options.local_view().vt_adaptive().samples_per_frame());
  const size_t half = frames_->size() / 2;
  EXPECT_EQ(a.map->adaptive_thresholds()->samples(), (2 * half - 1) * per_frame);
  EXPECT_EQ(a.map->ToSnapshot().SerializeAsString(), b.map->ToSnapshot().SerializeAsString());
}

// With places_where_recognised off, every pause leaves a new run behind, so later laps meet
// several runs on one stretch and the best match moves between them from frame to frame.
// Along the map it stays put: the session still drives a route the index holds and lays
// no places there, only where a sequence spans the end of one run and the start of the
// next. The built-in loop of `ratslam-eval run --laps 10`, default options.
TEST(EngineSimPlacesTest, LaterLapsLayPlacesOnlyWhereTheirSequenceSpansTwoRuns) {
  constexpr int kLaps = 10;
  const sim::Simulation sequence = sim::MakeLoopSimulation(SequenceOptions(kLaps, 0.01));
  const Frames frames(sequence);
  auto run_with = [&](bool places_where_recognised) {
    RatSlamOptions options;
    options.mutable_place_recognition()->set_places_where_recognised(places_where_recognised);
    EngineRun run = StartEngineRun(options);
    StepFrames(run, frames, 0, frames.size());
    return run;
  };
  auto map_error = [&](const EngineRun& run) {
    std::vector<Pose2D> truth, mapped;
    for (size_t i = 0; i < run.results.size(); ++i) {
      if (run.results[i].new_experience) truth.push_back(sequence.truth(i).pose);
    }
    for (const Experience& e : run.map->graph().experiences()) mapped.push_back({e.x, e.y, e.th});
    return eval::ComputePlanarAte(truth, mapped).value().mean;
  };
  const EngineRun every = run_with(true);
  const EngineRun recognised = run_with(false);
  const size_t lap = frames.size() / kLaps;
  size_t late = 0;  // laid in the second half of the drive
  for (size_t i = lap * kLaps / 2; i < recognised.results.size(); ++i)
    late += recognised.results[i].new_place.has_value();
  // Measured: 49 places over laps 5-9 (one lap is 374 frames), against 464 when only a
  // match along one run counted, and 1,870 with every place laid.
  EXPECT_LT(late, lap * kLaps / 2 / 8) << "places laid in the last " << kLaps / 2 << " laps";
  EXPECT_LT(recognised.map->places().size(), every.map->places().size() / 4);
  // The places left out are ones no closure needed: the maps are as good (measured 2.828 m
  // both).
  EXPECT_LT(map_error(recognised), map_error(every) + 0.1)
      << map_error(recognised) << " m, every place laid " << map_error(every) << " m";
  std::printf("places: %u of %zu frames, %u runs; %zu in the last %d laps; map %.3f m (every place %.3f m)\n",
              recognised.map->places().size(), frames.size(), recognised.map->places().run_count(), late, kLaps / 2,
              map_error(recognised), map_error(every));
}

}  // namespace
}  // namespace ratslam
