#include "tests/test_images.h"

#include <algorithm>
#include <cstdint>

#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"

namespace ratslam::testing {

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

}  // namespace ratslam::testing
