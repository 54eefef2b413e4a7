#include "core/view_preprocessor.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/status_macros.h"

namespace ratslam {
namespace {

// Standard deviations at or below this are treated as a flat patch. Far below one 8-bit
// grey level (1/255); it only catches rounding noise, which would otherwise turn a flat
// patch into 0 or 1 instead of 0.5.
constexpr double kFlatPatchStd = 1e-9;

}  // namespace

ViewPreprocessor::ViewPreprocessor(const LocalViewOptions& options)
    : options_(options),
      x_size_(options.template_x_size()),
      y_size_(options.template_y_size()),
      intensities_(static_cast<size_t>(x_size_) * y_size_),
      scratch_(intensities_.size()),
      row_sums_(static_cast<size_t>(x_size_)) {}

ViewPreprocessor::Window ViewPreprocessor::CropWindow(const ImageView& image) const {
  return Window{
      options_.image_crop_x_min(),
      options_.image_crop_x_max() == -1 ? image.width : options_.image_crop_x_max(),
      options_.image_crop_y_min(),
      options_.image_crop_y_max() == -1 ? image.height : options_.image_crop_y_max(),
  };
}

absl::Status ViewPreprocessor::CheckImage(const ImageView& image) const {
  if (image.data == nullptr || image.width <= 0 || image.height <= 0) {
    return FieldError("image", absl::StrCat("image is empty (", image.width, "x", image.height, ")"));
  }
  if (image.stride < image.width * BytesPerPixel(image.format)) {
    return FieldError("image", absl::StrCat("image stride ", image.stride, " is less than width * bytes per pixel = ",
                                            image.width * BytesPerPixel(image.format)));
  }
  const Window w = CropWindow(image);
  if (w.x1 > image.width || w.y1 > image.height) {
    return FieldError("image", absl::StrCat("crop window columns [", w.x0, ", ", w.x1, ") rows [", w.y0, ", ", w.y1,
                                            ") (local_view.image_crop_*) lies outside the ", image.width, "x",
                                            image.height, " image"));
  }
  if (w.x1 - w.x0 < x_size_ || w.y1 - w.y0 < y_size_) {
    return FieldError("image", absl::StrCat("crop window of ", w.x1 - w.x0, "x", w.y1 - w.y0, " pixels in the ",
                                            image.width, "x", image.height, " image is smaller than the ", x_size_, "x",
                                            y_size_, " template (local_view.template_x_size/template_y_size)"));
  }
  return absl::OkStatus();
}

void ViewPreprocessor::Downsample(const ImageView& image, const Window& w) {
  const int bx = (w.x1 - w.x0) / x_size_;
  const int by = (w.y1 - w.y0) / y_size_;
  const int channels = BytesPerPixel(image.format);
  // Grey is the channel mean, so dividing the block's channel sum by channels * 255 * area
  // gives the mean intensity; the order of the channels does not matter.
  const double scale = 1.0 / (255.0 * channels * bx * by);
  const int row_bytes = bx * channels;
  for (int ty = 0; ty < y_size_; ++ty) {
    std::fill(row_sums_.begin(), row_sums_.end(), 0);
    for (int y = w.y0 + ty * by; y < w.y0 + (ty + 1) * by; ++y) {
      const uint8_t* row = image.data + static_cast<size_t>(y) * image.stride + static_cast<size_t>(w.x0) * channels;
      for (int tx = 0; tx < x_size_; ++tx) {
        const uint8_t* block = row + static_cast<size_t>(tx) * row_bytes;
        uint64_t sum = 0;
        for (int i = 0; i < row_bytes; ++i) sum += block[i];
        row_sums_[tx] += sum;
      }
    }
    for (int tx = 0; tx < x_size_; ++tx) {
      intensities_[static_cast<size_t>(ty) * x_size_ + tx] = static_cast<double>(row_sums_[tx]) * scale;
    }
  }
}

void ViewPreprocessor::Normalise() {
  const double target = options_.vt_normalisation();
  double mean = 0;
  for (double v : intensities_) mean += v;
  mean /= static_cast<double>(intensities_.size());
  if (mean <= 0) return;  // a black view stays black rather than dividing by zero
  for (double& v : intensities_) v = std::clamp(v * target / mean, 0.0, 1.0);
}

void ViewPreprocessor::PatchNormalise() {
  const int p = options_.vt_patch_normalise();
  const double min_std = options_.vt_min_patch_normalisation_std();
  const double count = static_cast<double>((2 * p + 1) * (2 * p + 1));
  std::copy(intensities_.begin(), intensities_.end(), scratch_.begin());
  auto at = [&](int x, int y) {
    x = std::clamp(x, 0, x_size_ - 1);  // edges replicated
    y = std::clamp(y, 0, y_size_ - 1);
    return scratch_[static_cast<size_t>(y) * x_size_ + x];
  };
  for (int y = 0; y < y_size_; ++y) {
    for (int x = 0; x < x_size_; ++x) {
      double sum = 0;
      for (int py = y - p; py <= y + p; ++py) {
        for (int px = x - p; px <= x + p; ++px) sum += at(px, py);
      }
      const double mean = sum / count;
      double squares = 0;
      for (int py = y - p; py <= y + p; ++py) {
        for (int px = x - p; px <= x + p; ++px) {
          const double d = at(px, py) - mean;
          squares += d * d;
        }
      }
      const double std = std::sqrt(squares / count);
      double& out = intensities_[static_cast<size_t>(y) * x_size_ + x];
      if (std < min_std || std <= kFlatPatchStd) {
        out = 0.5;
      } else {
        out = std::clamp(((at(x, y) - mean) / std + 3.0) / 6.0, 0.0, 1.0);
      }
    }
  }
}

absl::Status ViewPreprocessor::Process(const ImageView& image, std::span<uint8_t> cells) {
  RATSLAM_RETURN_IF_ERROR(CheckImage(image));
  if (cells.size() != intensities_.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("view buffer holds ", cells.size(), " cells, the template has ", intensities_.size()));
  }
  Downsample(image, CropWindow(image));
  if (options_.vt_normalisation() > 0) Normalise();
  if (options_.vt_patch_normalise() > 0) PatchNormalise();
  for (size_t i = 0; i < cells.size(); ++i) {
    cells[i] = static_cast<uint8_t>(std::lround(std::clamp(intensities_[i], 0.0, 1.0) * 255.0));
  }
  return absl::OkStatus();
}

}  // namespace ratslam
