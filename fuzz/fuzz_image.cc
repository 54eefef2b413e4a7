// Image checks, decoding and preprocessing: any bytes as a wire image.
//
// The first byte picks the encoding, the next four the width and height (two bytes each);
// the rest is the image's data.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/options.h"
#include "core/view_preprocessor.h"
#include "server/frames.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 5) return 0;
  ratslam::v1::Image image;
  image.set_encoding(static_cast<ratslam::v1::Image::Encoding>(data[0] % 6));
  image.set_width(static_cast<uint32_t>(data[1] | data[2] << 8));
  image.set_height(static_cast<uint32_t>(data[3] | data[4] << 8));
  image.set_data(reinterpret_cast<const char*>(data + 5), size - 5);
  if (!ratslam::server::CheckImage(image, 1 << 20).ok()) return 0;
  cv::Mat decoded;
  absl::StatusOr<ratslam::ImageView> view = ratslam::server::DecodeImage(image, 1 << 20, decoded);
  if (!view.ok()) return 0;
  static const ratslam::LocalViewOptions options = [] {
    ratslam::LocalViewOptions o;
    o.set_template_x_size(60);
    o.set_template_y_size(10);
    o.set_vt_patch_normalise(2);
    return o;
  }();
  static ratslam::ViewPreprocessor preprocessor(options);
  std::vector<uint8_t> out(60 * 10);
  preprocessor.Process(*view, out).IgnoreError();
  return 0;
}
