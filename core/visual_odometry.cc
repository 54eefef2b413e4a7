#include "core/visual_odometry.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "core/angles.h"

namespace ratslam {
namespace {

// Mean intensity in [0, 1] of each column of `region`.
void ColumnProfile(const ImageView& image, int x0, int x1, int y0, int y1, std::vector<double>& profile) {
  const int channels = BytesPerPixel(image.format);
  profile.assign(static_cast<size_t>(x1 - x0), 0.0);  // no allocation once sized
  for (int y = y0; y < y1; ++y) {
    const uint8_t* row = image.data + static_cast<size_t>(y) * image.stride;
    for (int x = x0; x < x1; ++x) {
      const uint8_t* px = row + static_cast<size_t>(x) * channels;
      int sum = 0;
      for (int c = 0; c < channels; ++c) sum += px[c];
      profile[static_cast<size_t>(x - x0)] += sum;
    }
  }
  const double scale = 1.0 / (255.0 * channels * (y1 - y0));
  for (double& v : profile) v *= scale;
}

struct ProfileMatch {
  double difference;  // mean absolute difference at the best shift
  int shift;          // pixels
};

// OpenRatSLAM's profile comparison: shifts 0..max_shift each way, the mean absolute
// difference over the overlap, the first minimum kept.
ProfileMatch CompareProfiles(const std::vector<double>& current, const std::vector<double>& previous, int max_shift) {
  const int width = static_cast<int>(current.size());
  ProfileMatch best{1e6, 0};
  for (int offset = 0; offset <= max_shift; ++offset) {
    double diff = 0;
    for (int k = 0; k < width - offset; ++k) diff += std::fabs(current[k] - previous[k + offset]);
    diff /= width - offset;
    if (diff < best.difference) best = {diff, -offset};
  }
  for (int offset = 0; offset <= max_shift; ++offset) {
    double diff = 0;
    for (int k = 0; k < width - offset; ++k) diff += std::fabs(current[k + offset] - previous[k]);
    diff /= width - offset;
    if (diff < best.difference) best = {diff, offset};
  }
  return best;
}

}  // namespace

VisualOdometry::VisualOdometry(const VisualOdometryOptions& options) : options_(options) {}

VisualOdometry::Region VisualOdometry::VtransRegion(const ImageView& image) const {
  const auto& o = options_;
  return {o.vtrans_image_x_min(), o.vtrans_image_x_max() == -1 ? image.width : o.vtrans_image_x_max(),
          o.vtrans_image_y_min(), o.vtrans_image_y_max() == -1 ? image.height : o.vtrans_image_y_max()};
}

VisualOdometry::Region VisualOdometry::VrotRegion(const ImageView& image) const {
  const auto& o = options_;
  return {o.vrot_image_x_min(), o.vrot_image_x_max() == -1 ? image.width : o.vrot_image_x_max(), o.vrot_image_y_min(),
          o.vrot_image_y_max() == -1 ? image.height : o.vrot_image_y_max()};
}

absl::Status VisualOdometry::CheckRegion(const ImageView& image, const Region& r, const char* name) const {
  if (r.x1 > image.width || r.y1 > image.height || r.x0 >= r.x1 || r.y0 >= r.y1) {
    return FieldError("image", absl::StrCat("visual odometry region visual_odometry.", name, "_image_* (columns [",
                                            r.x0, ", ", r.x1, ") rows [", r.y0, ", ", r.y1, ")) lies outside the ",
                                            image.width, "x", image.height, " image"));
  }
  if (r.x1 - r.x0 <= options_.vo_max_shift()) {
    return FieldError(
        "image", absl::StrCat("visual odometry region visual_odometry.", name, "_image_* is ", r.x1 - r.x0,
                              " pixels wide, not wider than visual_odometry.vo_max_shift = ", options_.vo_max_shift()));
  }
  return absl::OkStatus();
}

absl::Status VisualOdometry::CheckImage(const ImageView& image) const {
  if (image.data == nullptr || image.width <= 0 || image.height <= 0 ||
      image.stride < image.width * BytesPerPixel(image.format)) {
    return FieldError("image", "visual odometry needs a non-empty image");
  }
  RATSLAM_RETURN_IF_ERROR(CheckRegion(image, VtransRegion(image), "vtrans"));
  return CheckRegion(image, VrotRegion(image), "vrot");
}

Odometry VisualOdometry::Process(const ImageView& image, double dt, VisualOdometryState& state) {
  const Region t = VtransRegion(image);
  const Region r = VrotRegion(image);
  ColumnProfile(image, t.x0, t.x1, t.y0, t.y1, vtrans_scratch_);
  ColumnProfile(image, r.x0, r.x1, r.y0, r.y1, vrot_scratch_);

  Odometry odometry;
  const bool comparable = state.has_previous && dt > 0 && state.vtrans_profile.size() == vtrans_scratch_.size() &&
                          state.vrot_profile.size() == vrot_scratch_.size();
  if (comparable) {
    const int max_shift = options_.vo_max_shift();
    const ProfileMatch trans = CompareProfiles(vtrans_scratch_, state.vtrans_profile, max_shift);
    const ProfileMatch rot = CompareProfiles(vrot_scratch_, state.vrot_profile, max_shift);
    const double rad_per_pixel = options_.camera_fov_deg() * kPi / 180.0 / image.width;
    odometry.v_rot = rot.shift * rad_per_pixel / dt;
    const double metres = trans.difference * options_.vtrans_scaling() / options_.camera_hz();
    odometry.v_trans = std::min(metres / dt, options_.vtrans_max());
  }
  // The current profiles become the history; the old history's storage is reused next time.
  std::swap(state.vtrans_profile, vtrans_scratch_);
  std::swap(state.vrot_profile, vrot_scratch_);
  state.has_previous = true;
  return odometry;
}

}  // namespace ratslam
