// View preprocessing for the local view cells: crop, grey, box-filter downsampling,
// optional global and patch normalisation, quantisation to 8-bit template cells.
#ifndef RATSLAM_CORE_VIEW_PREPROCESSOR_H_
#define RATSLAM_CORE_VIEW_PREPROCESSOR_H_

#include <cstdint>
#include <span>
#include <vector>

#include "absl/status/status.h"
#include "core/options.h"
#include "core/types.h"

namespace ratslam {

// Turns camera images into views of template_x_size x template_y_size cells.
//
// Each cell is the mean grey level of an integer block of the crop window (the remainder
// columns and rows at the right and bottom are dropped, as in OpenRatSLAM), as an intensity
// in [0, 1]; then the optional normalisations apply; finally each intensity is quantised
// to a level 0..255 (intensity * 255, rounded), the form templates are stored and compared
// in.
//
// Thread safety: not thread-safe (it owns scratch buffers so that Process never allocates
// after the first call); use one per thread.
class ViewPreprocessor {
 public:
  // `options` must be valid (ValidateOptions).
  explicit ViewPreprocessor(const LocalViewOptions& options);

  ViewPreprocessor(const ViewPreprocessor&) = delete;
  ViewPreprocessor& operator=(const ViewPreprocessor&) = delete;

  int cell_count() const { return x_size_ * y_size_; }

  // InvalidArgument, naming the sizes, when `image` cannot be turned into a view (null
  // data, a stride too small for the width, a crop window outside the image, or a crop
  // smaller than the template).
  absl::Status CheckImage(const ImageView& image) const;

  // Writes the view of `image` into `cells` (cell_count() levels, row-major). Fails as
  // CheckImage does, leaving `cells` untouched.
  absl::Status Process(const ImageView& image, std::span<uint8_t> cells);

  // The intensities in [0, 1] of the last successful Process, before quantisation.
  std::span<const double> intensities() const { return intensities_; }

 private:
  struct Window {
    int x0, x1, y0, y1;
  };
  Window CropWindow(const ImageView& image) const;
  void Downsample(const ImageView& image, const Window& window);
  void Normalise();
  void PatchNormalise();

  LocalViewOptions options_;
  int x_size_;
  int y_size_;
  std::vector<double> intensities_;
  std::vector<double> scratch_;
  std::vector<uint64_t> row_sums_;
};

}  // namespace ratslam

#endif  // RATSLAM_CORE_VIEW_PREPROCESSOR_H_
