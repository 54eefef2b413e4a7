#include "common/check.h"

#include "gtest/gtest.h"

namespace ratslam {
namespace {

int Evaluations(int& count) { return ++count; }

TEST(CheckDeathTest, AFailedCheckSaysWhereAndWhatAndAborts) {
  const int zero = 0;
  EXPECT_DEATH(RATSLAM_CHECK(zero > 0), "check_test.cc:[0-9]+: check failed: zero > 0 \\(a bug");
}

TEST(CheckTest, AHeldCheckEvaluatesItsConditionOnceAndGoesOn) {
  int count = 0;
  RATSLAM_CHECK(Evaluations(count) == 1);
  EXPECT_EQ(count, 1);
}

}  // namespace
}  // namespace ratslam
