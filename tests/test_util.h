// Helpers shared by the tests: real data from ../shared/data and small image builders.
#ifndef RATSLAM_TESTS_TEST_UTIL_H_
#define RATSLAM_TESTS_TEST_UTIL_H_

#include <cstdint>
#include <string>
#include <vector>

#include "core/types.h"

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
  ImageView view() const {
    return ImageView{pixels.data(), width, height, width * BytesPerPixel(format), format};
  }
};

// Loads a picture with OpenCV as grey (kGray8) or as BGR (kBgr8). Fails the test if it
// cannot be read.
OwnedImage LoadImage(const std::string& path, PixelFormat format);

// Nordland frame `index` (1-based: images-00010.png is frame 1) of "summer" or "winter".
std::string NordlandFrame(const std::string& season, int index);

}  // namespace ratslam::testing

#endif  // RATSLAM_TESTS_TEST_UTIL_H_
