// The shared matchers: each accepts what it should and refuses the rest, or every test
// that uses them could pass whatever the code does.
#include "tests/test_util.h"

#include "gtest/gtest.h"

namespace ratslam::testing {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

TEST(MatchersTest, StatusIsChecksTheCodeAndTheMessage) {
  const absl::Status missing = absl::NotFoundError("no map named 'x'");
  EXPECT_THAT(missing, StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(missing, Not(StatusIs(absl::StatusCode::kInvalidArgument)));
  EXPECT_THAT(missing, StatusIs(absl::StatusCode::kNotFound, HasSubstr("'x'")));
  EXPECT_THAT(missing, Not(StatusIs(absl::StatusCode::kNotFound, HasSubstr("'y'"))));
  const absl::StatusOr<int> value = 3;
  EXPECT_THAT(value, IsOk());
  EXPECT_THAT(absl::StatusOr<int>(missing), Not(IsOk()));
  EXPECT_THAT(absl::StatusOr<int>(missing), StatusIs(absl::StatusCode::kNotFound));
}

TEST(MatchersTest, PoseNearChecksEveryCoordinate) {
  const Pose2D pose{1.0, 2.0, 0.5};
  EXPECT_THAT(pose, PoseNear(1.0, 2.0, 0.5, 1e-9));
  EXPECT_THAT(pose, Not(PoseNear(1.1, 2.0, 0.5, 0.01)));
  EXPECT_THAT(pose, Not(PoseNear(1.0, 2.1, 0.5, 0.01)));
  EXPECT_THAT(pose, Not(PoseNear(1.0, 2.0, 0.6, 0.01)));
}

}  // namespace
}  // namespace ratslam::testing
