// Visual odometry from scanline intensity profiles (OpenRatSLAM's method): the column
// profile of one image region gives rotation by its best horizontal shift between frames,
// another region's profile gives translation by the size of its residual difference.
#ifndef RATSLAM_CORE_VISUAL_ODOMETRY_H_
#define RATSLAM_CORE_VISUAL_ODOMETRY_H_

#include <vector>

#include "absl/status/status.h"
#include "core/options.h"
#include "core/types.h"

namespace ratslam {

// One agent's visual-odometry history.
struct VisualOdometryState {
  bool has_previous = false;  // the previous frame was processed by visual odometry
  std::vector<double> vtrans_profile;
  std::vector<double> vrot_profile;
};

// Thread safety: not thread-safe (scratch buffers, so that Process does not allocate once
// warmed up); one per thread. States are independent.
class VisualOdometry {
 public:
  // `options` must be valid (ValidateOptions).
  explicit VisualOdometry(const VisualOdometryOptions& options);

  // InvalidArgument, naming the keys, when a region lies outside `image` or is not wider
  // than vo_max_shift.
  absl::Status CheckImage(const ImageView& image) const;

  // Velocities from the change since the previous frame, `dt` seconds ago; zero when there
  // is no previous frame (OpenRatSLAM compares its first frame with a black one).
  // Rotation: best shift * field of view per pixel / dt. Translation: the residual
  // profile difference * vtrans_scaling / camera_hz / dt (so a frame 1 / camera_hz apart
  // gives exactly OpenRatSLAM's speed), at most vtrans_max. `image` must pass CheckImage.
  Odometry Process(const ImageView& image, double dt, VisualOdometryState& state);

 private:
  struct Region {
    int x0, x1, y0, y1;
  };
  Region VtransRegion(const ImageView& image) const;
  Region VrotRegion(const ImageView& image) const;
  absl::Status CheckRegion(const ImageView& image, const Region& region, const char* name) const;

  VisualOdometryOptions options_;
  std::vector<double> vtrans_scratch_;
  std::vector<double> vrot_scratch_;
};

}  // namespace ratslam

#endif  // RATSLAM_CORE_VISUAL_ODOMETRY_H_
