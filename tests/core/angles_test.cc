#include "core/angles.h"

#include "gtest/gtest.h"

namespace ratslam {
namespace {

TEST(AnglesTest, WrapToPiCoversEveryRange) {
  EXPECT_EQ(WrapToPi(0.5), 0.5);
  EXPECT_EQ(WrapToPi(kPi), kPi);
  EXPECT_NEAR(WrapToPi(-kPi), kPi, 1e-15);  // (-pi, pi]: -pi becomes pi
  EXPECT_NEAR(WrapToPi(kPi + 0.25), -kPi + 0.25, 1e-12);
  EXPECT_NEAR(WrapToPi(-kPi - 0.25), kPi - 0.25, 1e-12);
  EXPECT_NEAR(WrapToPi(7 * kTwoPi + 0.3), 0.3, 1e-9);
  EXPECT_NEAR(WrapToPi(-1e6), std::remainder(-1e6, kTwoPi), 1e-9);
  for (double a = -50; a < 50; a += 0.37) {
    const double w = WrapToPi(a);
    EXPECT_GT(w, -kPi);
    EXPECT_LE(w, kPi);
    EXPECT_NEAR(std::remainder(w - a, kTwoPi), 0, 1e-9);
  }
}

TEST(AnglesTest, SignedDeltaAndRings) {
  EXPECT_NEAR(SignedDeltaAngle(kPi - 0.1, -kPi + 0.1), 0.2, 1e-12);
  EXPECT_NEAR(SignedDeltaAngle(0.1, -0.1), -0.2, 1e-12);
  EXPECT_EQ(WrapCell(-0.5, 10), 9.5);
  EXPECT_EQ(WrapCell(10, 10), 0);
  EXPECT_LT(WrapCell(-1e-18, 10), 10.0);
  EXPECT_EQ(RingDistance(9.5, 0.5, 10), 1.0);
  EXPECT_EQ(RingDistance(2, 7, 10), 5.0);
}

}  // namespace
}  // namespace ratslam
