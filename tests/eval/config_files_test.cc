// The shipped configs against eval's option helpers: each adaptive config is what
// WithAdaptiveThresholds makes of its fixed twin. Here, not in tests/core/config_files_test.cc
// (which loads every config), because it needs eval.
#include <string>
#include <utility>

#include "core/options.h"
#include "eval/sweep.h"
#include "gmock/gmock.h"
#include "google/protobuf/util/message_differencer.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::IsOk;

RatSlamOptions Load(const std::string& relative) {
  absl::StatusOr<RatSlamOptions> options = LoadOptionsFile(testing::SourcePath(relative));
  EXPECT_THAT(options, IsOk());
  return options.ok() ? *options : RatSlamOptions();
}

// An adaptive config is its fixed twin with the thresholds left to the stream, and nothing
// else changed: no value of any route in it.
TEST(ConfigFilesTest, AdaptiveConfigsAreTheirFixedTwinsWithTheThresholdsLeftToTheStream) {
  for (const auto& [adaptive, fixed] :
       {std::pair{"kitti_sim_adaptive", "kitti_sim_two_threshold"}, std::pair{"kitti_adaptive", "kitti_two_threshold"},
        std::pair{"nordland_adaptive", "nordland_two_threshold"}, std::pair{"sim_loop_adaptive", "sim_loop"}}) {
    const RatSlamOptions a = Load(std::string("config/") + adaptive + ".pbtxt");
    EXPECT_TRUE(UsesAdaptiveThresholds(a.local_view())) << adaptive;
    EXPECT_FALSE(a.local_view().has_vt_adaptive()) << adaptive << " tunes the adaptive mode";
    const RatSlamOptions twin = eval::WithAdaptiveThresholds(Load(std::string("config/") + fixed + ".pbtxt"));
    EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equivalent(a, twin))
        << adaptive << " differs from " << fixed << " beyond its thresholds\n"
        << a.DebugString() << "\n"
        << twin.DebugString();
  }
}

}  // namespace
}  // namespace ratslam
