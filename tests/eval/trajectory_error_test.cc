#include "eval/trajectory_error.h"

#include <cmath>

#include "gtest/gtest.h"

namespace ratslam::eval {
namespace {

TEST(TrajectoryErrorTest, ARigidlyMovedCopyHasNoError) {
  std::vector<Pose2D> truth, moved;
  for (int i = 0; i < 50; ++i) {
    const Pose2D p{std::cos(i * 0.2) * 10, std::sin(i * 0.3) * 5, 0};
    truth.push_back(p);
    const double a = 1.1, c = std::cos(a), s = std::sin(a);
    moved.push_back({c * p.x - s * p.y + 7, s * p.x + c * p.y - 3, 0});
  }
  const ErrorStats e = AlignedPositionError(moved, truth);
  EXPECT_EQ(e.n, 50u);
  EXPECT_LT(e.max, 1e-9);
}

TEST(TrajectoryErrorTest, OffsetsThatAlignmentCannotRemoveAreMeasured) {
  // Two points one metre too far apart: after the best alignment each is off by 0.5 m.
  const ErrorStats e = AlignedPositionError({{0, 0, 0}, {3, 0, 0}}, {{0, 0, 0}, {2, 0, 0}});
  EXPECT_NEAR(e.mean, 0.5, 1e-12);
  EXPECT_NEAR(e.median, 0.5, 1e-12);
  EXPECT_NEAR(e.rmse, 0.5, 1e-12);
  EXPECT_NEAR(e.max, 0.5, 1e-12);
  const ErrorStats three = AlignedPositionError({{0, 0, 0}, {1, 0, 0}, {5, 0, 0}}, {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}});
  EXPECT_NEAR(three.median, 1.0, 1e-12);  // errors 1, 1, 2 after centring the x offsets
  EXPECT_EQ(AlignedPositionError({}, {}).n, 0u);
}

}  // namespace
}  // namespace ratslam::eval
