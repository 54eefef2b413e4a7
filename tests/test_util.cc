#include "tests/test_util.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"

namespace ratslam::testing {

std::string SharedDataPath(const std::string& relative) {
  return std::string(RATSLAM_SHARED_DATA_DIR) + "/" + relative;
}

bool RequireSharedData(const std::string& relative) {
  const std::string path = SharedDataPath(relative);
  if (std::filesystem::exists(path)) return true;
  const char* ci = std::getenv("CI");
  if (ci != nullptr && std::string(ci) == "true") {
    ADD_FAILURE() << "shared dataset missing under CI: " << path;
  } else {
    GTEST_LOG_(WARNING) << "shared dataset missing, test skipped: " << path;
  }
  return false;
}

std::string SourcePath(const std::string& relative) {
  return std::string(RATSLAM_SOURCE_DIR) + "/" + relative;
}

OwnedImage LoadImage(const std::string& path, PixelFormat format) {
  OwnedImage image;
  cv::Mat mat = cv::imread(path, format == PixelFormat::kGray8 ? cv::IMREAD_GRAYSCALE : cv::IMREAD_COLOR);
  EXPECT_FALSE(mat.empty()) << "cannot read " << path;
  if (mat.empty()) return image;
  image.width = mat.cols;
  image.height = mat.rows;
  image.format = format;
  const size_t row_bytes = static_cast<size_t>(mat.cols) * mat.elemSize();
  image.pixels.resize(row_bytes * static_cast<size_t>(mat.rows));
  for (int y = 0; y < mat.rows; ++y) {
    std::copy(mat.ptr<uint8_t>(y), mat.ptr<uint8_t>(y) + row_bytes, image.pixels.data() + row_bytes * y);
  }
  return image;
}

std::string NordlandFrame(const std::string& season, int index) {
  char name[64];
  std::snprintf(name, sizeof(name), "nordland/%s/images-%05d.png", season.c_str(), index * 10);
  return SharedDataPath(name);
}

}  // namespace ratslam::testing
