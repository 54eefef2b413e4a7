// A small procedural world for exercising the engine without downloads: textured walls
// rendered by a column raycaster, routes with loops, and odometry derived from the route
// with seeded noise and bias. It is a test instrument, not a renderer: simple enough to
// read, deterministic (same seed, same bytes), and rich enough that places look different
// while repeated facades make perceptual aliasing possible.
#ifndef RATSLAM_EVAL_SIM_H_
#define RATSLAM_EVAL_SIM_H_

#include <cstdint>
#include <vector>

#include "core/types.h"
#include "eval/dataset.h"
#include "eval/odometry.h"

namespace ratslam::sim {

using eval::OdometryNoise;
using eval::TimedPose;

struct CameraOptions {
  int width = 160;
  int height = 60;
  double fov_deg = 70;     // horizontal
  double height_m = 1.5;   // above the ground
};

// A wall segment from (x0, y0) to (x1, y1); its texture is chosen by `style`.
struct Wall {
  double x0, y0, x1, y1;
  uint32_t style;
};

class World {
 public:
  // An arena of `width_m` x `depth_m` metres around the origin with a building block in
  // the middle and kiosks around it; `seed` decides every texture. Facades take one of
  // `styles` looks, so fewer styles mean more places that look alike (perceptual
  // aliasing, and false loop closures).
  explicit World(uint64_t seed, uint32_t styles = kDefaultStyles, double width_m = 90, double depth_m = 70);

  static constexpr uint32_t kDefaultStyles = 32;

  const std::vector<Wall>& walls() const { return walls_; }

  // Renders a grey image (row-major, camera.width x camera.height bytes) seen from
  // `pose`; `lighting` scales the brightness.
  void Render(const Pose2D& pose, const CameraOptions& camera, double lighting,
              std::vector<uint8_t>& image) const;

 private:
  uint8_t WallShade(const Wall& wall, double along_m, double up_m) const;

  uint64_t seed_;
  std::vector<Wall> walls_;
  double wall_height_m_ = 6;
};

// `laps` laps of a rounded rectangle of `width_m` x `depth_m` metres centred on the
// origin, counter-clockwise, at `speed_mps`, sampled at `rate_hz`.
std::vector<TimedPose> LoopRoute(double width_m, double depth_m, int laps, double speed_mps,
                                 double rate_hz);

struct LoopSequenceOptions {
  uint64_t seed = 7;
  int laps = 2;
  double width_m = 50;  // of the route
  double depth_m = 30;
  double speed_mps = 2;
  double rate_hz = 5;
  double lighting = 1;
  uint32_t facade_styles = World::kDefaultStyles;
  CameraOptions camera;
  OdometryNoise noise;  // its seed is combined with `seed`
};

// A camera driven around a loop route in a World: ground truth, odometry and images.
class LoopSequence {
 public:
  explicit LoopSequence(const LoopSequenceOptions& options);

  size_t size() const { return route_.size(); }
  const TimedPose& truth(size_t i) const { return route_[i]; }
  const Odometry& odometry(size_t i) const { return odometry_[i]; }
  const CameraOptions& camera() const { return options_.camera; }

  // Frame i's grey image into `image` (camera().width x camera().height bytes).
  void Render(size_t i, std::vector<uint8_t>& image) const;

 private:
  LoopSequenceOptions options_;
  World world_;
  std::vector<TimedPose> route_;
  std::vector<Odometry> odometry_;
};

// A LoopSequence as a Dataset: frames rendered on demand, the sequence's odometry and
// ground truth.
class LoopDataset : public eval::Dataset {
 public:
  explicit LoopDataset(const LoopSequenceOptions& options);

 protected:
  absl::StatusOr<cv::Mat> LoadImage(size_t i, std::string* name) override;

 private:
  LoopSequence sequence_;
  std::vector<uint8_t> buffer_;
};

}  // namespace ratslam::sim

#endif  // RATSLAM_EVAL_SIM_H_
