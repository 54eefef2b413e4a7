// Helpers shared by the tests: real data from ../shared/data, images held by a test, and
// matchers. Nothing here needs more than the core: core_tests links this and ratslam_core
// alone. Reading pictures from files (OpenCV) is tests/test_images.h.
#ifndef RATSLAM_TESTS_TEST_UTIL_H_
#define RATSLAM_TESTS_TEST_UTIL_H_

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "core/types.h"
#include "gmock/gmock.h"

namespace ratslam::testing {

// The shared dataset folder. A test that needs it calls RequireSharedData() first: without
// the data it is skipped on a developer's machine and fails under CI (CI=true).
std::string SharedDataPath(const std::string& relative);
bool RequireSharedData(const std::string& relative);

// The project's source tree (for config/).
std::string SourcePath(const std::string& relative);

// An image held by the test, and a view of it for the engine.
struct OwnedImage {
  int width = 0;
  int height = 0;
  PixelFormat format = PixelFormat::kGray8;
  std::vector<uint8_t> pixels;
  ImageView view() const { return ImageView{pixels.data(), width, height, width * BytesPerPixel(format), format}; }
};

// Nordland frame `index` (1-based: images-00010.png is frame 1) of "summer" or "winter".
std::string NordlandFrame(const std::string& season, int index);

// The mean distance between `estimate` and `truth` (paired by index, at least 3 poses)
// after the rigid motion that best lays one on the other: Umeyama's alignment of the
// positions, as eval::ComputePlanarAte's mean with its default SE(3) alignment, computed
// here so that core's tests need not link eval (tests/eval/ate_test.cc checks the two agree).
double AlignedMeanError(const std::vector<Pose2D>& truth, const std::vector<Pose2D>& estimate);

// The status of an absl::Status or an absl::StatusOr, for the matchers below.
inline const absl::Status& StatusOf(const absl::Status& status) { return status; }
template <typename T>
const absl::Status& StatusOf(const absl::StatusOr<T>& status_or) {
  return status_or.status();
}

// EXPECT_THAT(store->GetMap("x"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("x"))):
// an absl::Status or StatusOr with that code, and a message that the second matcher (when
// given) accepts. The failure shows the whole status.
MATCHER_P(StatusIs, code, absl::StrCat(negation ? "has not" : "has", " code ", absl::StatusCodeToString(code))) {
  const absl::Status& status = StatusOf(arg);
  *result_listener << "whose status is " << status;
  return status.code() == code;
}
MATCHER_P2(StatusIs, code, message,
           absl::StrCat(negation ? "has not" : "has", " code ", absl::StatusCodeToString(code), " with a message that ",
                        ::testing::DescribeMatcher<std::string>(message))) {
  const absl::Status& status = StatusOf(arg);
  *result_listener << "whose status is " << status;
  return status.code() == code && ::testing::Matches(message)(std::string(status.message()));
}
// EXPECT_THAT(store->CreateMap(...), IsOk()).
MATCHER(IsOk, negation ? "is not OK" : "is OK") {
  const absl::Status& status = StatusOf(arg);
  *result_listener << "whose status is " << status;
  return status.ok();
}

// A Pose2D within `metres` of (x, y) in position and `radians` of theta in heading.
MATCHER_P4(PoseNear, x, y, theta, tolerance,
           absl::StrCat("is within ", tolerance, " of (", x, ", ", y, ", ", theta, ")")) {
  *result_listener << "which is (" << arg.x << ", " << arg.y << ", " << arg.theta << ")";
  return std::fabs(arg.x - x) <= tolerance && std::fabs(arg.y - y) <= tolerance &&
         std::fabs(arg.theta - theta) <= tolerance;
}

}  // namespace ratslam::testing

#endif  // RATSLAM_TESTS_TEST_UTIL_H_
