// End to end: the adaptive thresholds follow the views. The same config on the demo loop
// seen by a camera and by one with half the exposure (every distance between views halves)
// ends with thresholds about half as large, each mapping its own route with few landmarks,
// where the other's would not (measured: s_c 0.056 and 0.028; 48 and 33 landmarks; 2.3 and
// 3.1 m against 8.2 m for dead reckoning; swapped, 4 landmarks and 1 closure on the dark
// loop, 121 landmarks on the bright one).
#include <memory>

#include "core/engine.h"
#include "eval/offline_run.h"
#include "eval/sweep.h"
#include "gtest/gtest.h"
#include "sim/sim.h"
#include "tests/test_util.h"

namespace ratslam::eval {
namespace {

using ::ratslam::testing::IsOk;

struct Outcome {
  Thresholds thresholds;
  size_t landmarks = 0;
  size_t loop_closures = 0;
  double ate = 0;       // online poses, mean
  double odometry = 0;  // dead reckoning, mean
};

// With the landmarks alone: the thresholds are what is tested, and sequences of places
// close loops whatever they are (docs/localisation.md).
Outcome RunOn(RatSlamOptions options, double lighting) {
  options.mutable_place_recognition()->set_close_loops(false);
  sim::LoopSequenceOptions loop;
  loop.lighting = lighting;
  loop.noise.rot_bias = 0.01;
  loop.noise.trans_sigma = 0.05;
  loop.noise.rot_sigma = 0.01;
  std::unique_ptr<dataset::Dataset> dataset = sim::MakeLoopDataset(loop);
  auto engine = std::move(*Engine::Create(options));
  auto map = engine->NewMap();
  Agent agent = engine->NewAgent();
  RunOptions run_options;
  run_options.progress = false;
  absl::StatusOr<RunResult> run = RunDataset(*engine, *map, agent, *dataset, run_options);
  EXPECT_THAT(run, IsOk());
  const RunSummary s = Summarise(*map, *run, Alignment::kSe3);
  return {map->thresholds(), s.landmarks, s.loop_closures, s.ate->mean, s.odometry_ate->mean};
}

TEST(AdaptiveEndToEndTest, ThresholdsFollowTheViewsAndWorkWhereFixedOnesWouldNot) {
  const RatSlamOptions adaptive = *LoadOptionsFile(ratslam::testing::SourcePath("config/sim_loop_adaptive.pbtxt"));
  const Outcome bright = RunOn(adaptive, 1.0), dark = RunOn(adaptive, 0.5);
  // Half the exposure, about half the thresholds; s_m never above s_c.
  EXPECT_LT(dark.thresholds.create, 0.7 * bright.thresholds.create);
  EXPECT_GT(dark.thresholds.create, 0.3 * bright.thresholds.create);
  for (const Outcome& o : {bright, dark}) {
    EXPECT_LE(o.thresholds.recognize, o.thresholds.create);
    // Each maps its route: loops closed, the error well under dead reckoning's.
    EXPECT_GT(o.loop_closures, 10u);
    EXPECT_LT(o.ate, 0.6 * o.odometry);
  }
  // Fixed at the other route's thresholds, neither works as well. The bright route's on
  // the dark one: hardly any view is ever far enough from the landmarks to make a new one,
  // so the map hardly forms and hardly a loop closes. The dark route's on the bright one:
  // the map works, but with several times the landmarks, which is what two thresholds are
  // there to save.
  const Outcome swapped_dark =
      RunOn(WithFixedThresholds(adaptive, bright.thresholds.create, bright.thresholds.recognize), 0.5);
  EXPECT_LT(swapped_dark.landmarks * 4, dark.landmarks);
  EXPECT_LT(swapped_dark.loop_closures * 4, dark.loop_closures);
  EXPECT_GT(swapped_dark.ate, dark.ate);
  const Outcome swapped_bright =
      RunOn(WithFixedThresholds(adaptive, dark.thresholds.create, dark.thresholds.recognize), 1.0);
  EXPECT_GT(swapped_bright.landmarks, 2 * bright.landmarks);
}

}  // namespace
}  // namespace ratslam::eval
