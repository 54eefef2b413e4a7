#include "dataset/bag_image.h"

#include <new>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace ratslam::dataset::bag {

int ChannelsOf(const std::string& encoding) {
  if (encoding == "mono8") return 1;
  if (encoding == "bgr8" || encoding == "rgb8") return 3;
  return 0;
}

bool IsJpegOrPng(const std::string& format) {
  const std::string f = absl::AsciiStrToLower(format);
  return absl::StrContains(f, "jpeg") || absl::StrContains(f, "jpg") || absl::StrContains(f, "png");
}

absl::Status CheckRawImage(uint32_t width, uint32_t height, uint32_t step, const std::string& encoding,
                           size_t data_bytes, const std::string& name) {
  const int channels = ChannelsOf(encoding);
  if (channels == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(name, " has encoding \"", encoding, "\"; mono8, bgr8 and rgb8 are supported"));
  }
  const uint64_t row = static_cast<uint64_t>(width) * static_cast<uint64_t>(channels);
  if (width == 0 || height == 0 || step < row || data_bytes < static_cast<uint64_t>(step) * height) {
    return absl::DataLossError(absl::StrCat(name, " is ", width, "x", height, " ", encoding, " with step ", step,
                                            " but carries ", data_bytes, " bytes"));
  }
  return absl::OkStatus();
}

cv::Mat RawImageToMat(uint32_t width, uint32_t height, uint32_t step, const std::string& encoding,
                      const uint8_t* data) {
  const cv::Mat view(static_cast<int>(height), static_cast<int>(width), ChannelsOf(encoding) == 1 ? CV_8UC1 : CV_8UC3,
                     const_cast<uint8_t*>(data), step);
  cv::Mat out;
  if (encoding == "rgb8") {
    cv::cvtColor(view, out, cv::COLOR_RGB2BGR);
  } else {
    out = view.clone();
  }
  return out;
}

absl::StatusOr<cv::Mat> DecodeCompressedImage(const std::vector<uint8_t>& data, const std::string& format,
                                              const std::string& name) {
  const std::string what = absl::StrCat(name, " (", format, ", ", data.size(), " bytes)");
  if (data.empty()) return absl::DataLossError(absl::StrCat(what, " has no picture"));
  try {
    cv::Mat out = cv::imdecode(data, cv::IMREAD_UNCHANGED);
    if (out.empty()) return absl::DataLossError(absl::StrCat(what, " does not decode"));
    return out;
  } catch (const cv::Exception& e) {  // a header claiming more pixels than OpenCV allows, ...
    return absl::DataLossError(absl::StrCat(what, " does not decode: ", e.err));
  } catch (const std::bad_alloc&) {
    return absl::ResourceExhaustedError(absl::StrCat(what, " is too large to decode"));
  }
}

}  // namespace ratslam::dataset::bag
