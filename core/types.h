// Plain value types shared by the engine's modules.
#ifndef RATSLAM_CORE_TYPES_H_
#define RATSLAM_CORE_TYPES_H_

#include <cstdint>
#include <optional>
#include <span>

namespace ratslam {

// Pixel layouts the engine accepts. Grey conversion of colour input is the mean of the
// three channels (as OpenRatSLAM does for bgr8), so BGR8 and RGB8 of the same picture give
// the same view; the layout still matters for reading the right bytes.
enum class PixelFormat { kGray8, kBgr8, kRgb8 };

inline int BytesPerPixel(PixelFormat format) { return format == PixelFormat::kGray8 ? 1 : 3; }

// A borrowed image: `height` rows of `width` pixels, rows `stride` bytes apart.
struct ImageView {
  const uint8_t* data = nullptr;
  int width = 0;
  int height = 0;
  int stride = 0;
  PixelFormat format = PixelFormat::kGray8;
};

// Translational (m/s) and rotational (rad/s, counter-clockwise) velocity.
struct Odometry {
  double v_trans = 0;
  double v_rot = 0;
};

// One input frame. At least one of image and odometry must be present. A frame without
// odometry takes its velocities from visual odometry on the image; a frame without an
// image only integrates odometry.
struct Frame {
  double timestamp = 0;  // seconds; strictly increasing within one agent
  std::optional<ImageView> image;
  std::optional<Odometry> odometry;
  // Instead of an image: its view, already preprocessed (template_x_size *
  // template_y_size levels, as Engine::last_view gives them). For evaluation tools that
  // run many configurations over the same frames; such a frame needs odometry.
  std::optional<std::span<const uint8_t>> view;
};

// A planar pose in the experience-map frame: metres and radians in (-pi, pi].
struct Pose2D {
  double x = 0;
  double y = 0;
  double theta = 0;
};

}  // namespace ratslam

#endif  // RATSLAM_CORE_TYPES_H_
