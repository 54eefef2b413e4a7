// A small procedural world for exercising the engine without downloads: textured walls
// rendered by a column raycaster, routes with loops, and odometry derived from the route
// with seeded noise and bias. It is a test instrument, not a renderer: simple enough to
// read, deterministic (same seed, same bytes), and rich enough that places look different
// while repeated facades make perceptual aliasing possible.
#ifndef RATSLAM_SIM_SIM_H_
#define RATSLAM_SIM_SIM_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/types.h"
#include "dataset/dataset.h"
#include "dataset/odometry.h"

namespace ratslam::sim {

using dataset::OdometryNoise;
using dataset::TimedPose;

struct CameraOptions {
  int width = 160;
  int height = 60;
  double fov_deg = 70;    // horizontal
  double height_m = 1.5;  // above the ground
};

enum class WallKind { kFacade, kTree, kPole };

// A vertical wall segment from (x0, y0) to (x1, y1), `height_m` tall; its texture is
// chosen by `kind` and `style`.
struct Wall {
  double x0, y0, x1, y1;
  uint32_t style;
  double height_m = 6;
  WallKind kind = WallKind::kFacade;
};

// Where the buildings, trees and poles of a world built along a route go.
struct RouteWorldOptions {
  double road_half_width_m = 7;  // nothing stands closer to the route than this
  double facade_width_m = 10;
  double gap_probability = 0.1;  // side streets and open lots between buildings
  double min_height_m = 6;
  double max_height_m = 20;
  double tree_spacing_m = 14;  // one tree per this much route, on a random side
  double pole_spacing_m = 30;
  uint32_t styles = 32;  // facade looks; fewer means more alike places
};

class World {
 public:
  // An arena of `width_m` x `depth_m` metres around the origin with a building block in
  // the middle and kiosks around it; `seed` decides every texture. Facades take one of
  // `styles` looks, so fewer styles mean more places that look alike (perceptual
  // aliasing, and false loop closures).
  explicit World(uint64_t seed, uint32_t styles = kDefaultStyles, double width_m = 90, double depth_m = 70);

  // A town along `route`: facades on both sides of the road (one per place, however often
  // the route passes it), trees, poles, and a skyline that tells the heading.
  static World AlongRoute(uint64_t seed, const std::vector<TimedPose>& route, const RouteWorldOptions& options);

  static constexpr uint32_t kDefaultStyles = 32;

  const std::vector<Wall>& walls() const { return walls_; }

  // Renders a grey image (row-major, camera.width x camera.height bytes) seen from
  // `pose`; `lighting` scales the brightness.
  void Render(const Pose2D& pose, const CameraOptions& camera, double lighting, std::vector<uint8_t>& image) const;

 private:
  World() = default;
  uint8_t Shade(const Wall& wall, double along_m, double up_m) const;
  double SkylineSlope(double angle) const;

  uint64_t seed_ = 0;
  std::vector<Wall> walls_;
  bool skyline_ = false;
  double view_range_m_ = 1e9;  // walls farther than this are not drawn
};

// A drive through a street grid of `blocks_x` x `blocks_y` square blocks of `block_m`
// metres, from the south-west crossing heading east. At every crossing it goes straight on
// or turns, at random (never back the way it came, never off the grid), with corners
// rounded to `corner_radius_m`, until `length_m` is driven. A random walk on a small grid
// drives streets again, in both directions and from other streets: the revisits a
// place-recognition system must close. With `revisit` false it never passes a crossing
// twice (a longest such drive is searched for; it may end short of the length where the
// grid has no longer one): a route with no loop.
// The car wanders across its lane by up to `lane_wander_m` either way, as a function of the
// distance driven, so that a street driven again is seen from a little to the side and at
// a slightly other angle, as real revisits are. The same seed gives the same route.
struct GridRouteOptions {
  uint64_t seed = 1;
  int blocks_x = 4;
  int blocks_y = 3;
  double block_m = 100;
  double length_m = 4000;
  double speed_mps = 10;
  double rate_hz = 10;
  double corner_radius_m = 8;
  double lane_wander_m = 1.5;
  bool revisit = true;
};

// InvalidArgument for options that make no grid or drive.
absl::StatusOr<std::vector<TimedPose>> GridRoute(const GridRouteOptions& options);

struct SimulationOptions {
  uint64_t seed = 7;
  CameraOptions camera;
  double lighting = 1;             // brightness factor
  double lighting_change = 0;      // the factor swings by this fraction ...
  double lighting_period_s = 300;  // ... over this period (a day compressed)
  double pixel_noise = 0;          // standard deviation of grey-level noise per pixel
  OdometryNoise noise;             // its seed is combined with `seed`
};

// A camera driven along a route in a world: ground truth, odometry and images.
class Simulation {
 public:
  Simulation(World world, std::vector<TimedPose> route, const SimulationOptions& options);

  size_t size() const { return route_.size(); }
  const TimedPose& truth(size_t i) const { return route_[i]; }
  const Odometry& odometry(size_t i) const { return odometry_[i]; }
  const CameraOptions& camera() const { return options_.camera; }
  const World& world() const { return world_; }

  // Frame i's grey image into `image` (camera().width x camera().height bytes).
  void Render(size_t i, std::vector<uint8_t>& image) const;

 private:
  SimulationOptions options_;
  World world_;
  std::vector<TimedPose> route_;
  std::vector<Odometry> odometry_;
};

// The built-in loop: a rounded-rectangle route in the arena world.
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

Simulation MakeLoopSimulation(const LoopSequenceOptions& options);

// A Simulation as a Dataset: frames rendered on demand, with the simulation's odometry and
// ground truth.
class SimulatedDataset : public dataset::Dataset {
 public:
  SimulatedDataset(Simulation simulation, std::string description);

 protected:
  absl::StatusOr<cv::Mat> LoadImage(size_t i, std::string* name) override;

 private:
  Simulation simulation_;
  std::vector<uint8_t> buffer_;
};

// The built-in loop as a dataset (the README's demo).
std::unique_ptr<dataset::Dataset> MakeLoopDataset(const LoopSequenceOptions& options);

}  // namespace ratslam::sim

#endif  // RATSLAM_SIM_SIM_H_
