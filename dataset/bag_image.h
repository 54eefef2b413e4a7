// What the ROS 1 and ROS 2 bag readers share about images: which encodings and formats
// they read, and decoding them to 8-bit grey or BGR with errors that name the image.
#ifndef RATSLAM_DATASET_BAG_IMAGE_H_
#define RATSLAM_DATASET_BAG_IMAGE_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"

namespace ratslam::dataset::bag {

// sensor_msgs/Image encodings read: mono8 (1 channel), bgr8 and rgb8 (3); 0 for others.
int ChannelsOf(const std::string& encoding);

// A sensor_msgs/CompressedImage format read: JPEG or PNG ("jpeg", "png", or
// image_transport's "bgr8; jpeg compressed bgr8").
bool IsJpegOrPng(const std::string& format);

// That a raw image's fields describe pixels its data holds. `name` ("X.bag: /t #3")
// starts the error: InvalidArgument for an encoding not read, DataLoss for sizes that lie.
absl::Status CheckRawImage(uint32_t width, uint32_t height, uint32_t step, const std::string& encoding,
                           size_t data_bytes, const std::string& name);

// The checked raw image as 8-bit grey or BGR (a copy).
cv::Mat RawImageToMat(uint32_t width, uint32_t height, uint32_t step, const std::string& encoding, const uint8_t* data);

// JPEG or PNG bytes as an 8-bit image: DataLoss when they do not decode, ResourceExhausted
// when the picture is too large to hold.
absl::StatusOr<cv::Mat> DecodeCompressedImage(const std::vector<uint8_t>& data, const std::string& format,
                                              const std::string& name);

}  // namespace ratslam::dataset::bag

#endif  // RATSLAM_DATASET_BAG_IMAGE_H_
