#include "eval/sim.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "core/angles.h"
#include "eval/random.h"

namespace ratslam::sim {

using eval::Hash;
using eval::Unit;
namespace {

constexpr double kFacadeWidthM = 10;

void AddFacades(uint64_t seed, uint32_t styles, double x0, double y0, double x1, double y1,
                std::vector<Wall>& walls) {
  const double length = std::hypot(x1 - x0, y1 - y0);
  const int pieces = std::max(1, static_cast<int>(std::lround(length / kFacadeWidthM)));
  for (int i = 0; i < pieces; ++i) {
    const double a = static_cast<double>(i) / pieces, b = static_cast<double>(i + 1) / pieces;
    const auto style = static_cast<uint32_t>(Hash(seed, walls.size()) % styles);
    walls.push_back({x0 + a * (x1 - x0), y0 + a * (y1 - y0), x0 + b * (x1 - x0), y0 + b * (y1 - y0), style});
  }
}

// The walls of an axis-aligned rectangle, counter-clockwise.
void AddBox(uint64_t seed, uint32_t styles, double cx, double cy, double w, double d,
            std::vector<Wall>& walls) {
  const double x0 = cx - w / 2, x1 = cx + w / 2, y0 = cy - d / 2, y1 = cy + d / 2;
  AddFacades(seed, styles, x0, y0, x1, y0, walls);
  AddFacades(seed, styles, x1, y0, x1, y1, walls);
  AddFacades(seed, styles, x1, y1, x0, y1, walls);
  AddFacades(seed, styles, x0, y1, x0, y0, walls);
}

}  // namespace

World::World(uint64_t seed, uint32_t styles, double width_m, double depth_m) : seed_(seed) {
  AddBox(seed, styles, 0, 0, width_m, depth_m, walls_);  // the arena
  // The central block, a little off centre so that opposite sides of the route differ.
  AddBox(seed, styles, width_m * 0.02, depth_m * 0.015, width_m * 0.45, depth_m * 0.3, walls_);
  // Kiosks and pillars between the route and the arena.
  for (int i = 0; i < 6; ++i) {
    const double angle = kTwoPi * (i + Unit(Hash(seed, 100, i)) * 0.5) / 6;
    const double cx = std::cos(angle) * width_m * 0.42, cy = std::sin(angle) * depth_m * 0.42;
    AddBox(seed, styles, cx, cy, 2 + 3 * Unit(Hash(seed, 101, i)), 2 + 3 * Unit(Hash(seed, 102, i)), walls_);
  }
}

uint8_t World::WallShade(const Wall& wall, double along_m, double up_m) const {
  const uint64_t style = Hash(seed_, 7, wall.style);
  const double base = 60 + 140 * Unit(Hash(style, 1));
  const double spacing_x = 1.5 + 2.0 * Unit(Hash(style, 2));
  const double spacing_y = 1.6 + 1.2 * Unit(Hash(style, 3));
  const double margin = 0.15 + 0.2 * Unit(Hash(style, 4));
  const bool dark_windows = Unit(Hash(style, 5)) < 0.6;
  const double u = along_m / spacing_x, v = (up_m - 1.0) / spacing_y;
  const double fu = u - std::floor(u), fv = v - std::floor(v);
  double shade = base;
  if (up_m > 1.0 && fu > margin && fu < 1 - margin && fv > margin && fv < 1 - margin) {
    const double jitter = Unit(Hash(style, 6, static_cast<uint64_t>(std::floor(u) + 1000),
                                    static_cast<uint64_t>(std::floor(v) + 1000)));
    shade = dark_windows ? 25 + 50 * jitter : 200 + 50 * jitter;
  } else if (up_m < 0.6) {
    shade = base * 0.6;  // plinth
  }
  return static_cast<uint8_t>(std::clamp(shade, 0.0, 255.0));
}

void World::Render(const Pose2D& pose, const CameraOptions& camera, double lighting,
                   std::vector<uint8_t>& image) const {
  const int w = camera.width, h = camera.height;
  image.assign(static_cast<size_t>(w) * h, 0);
  const double focal = (w / 2.0) / std::tan(camera.fov_deg * kPi / 360.0);
  for (int col = 0; col < w; ++col) {
    const double offset = std::atan(((w / 2.0) - col - 0.5) / focal);  // left is positive
    const double angle = pose.theta + offset;
    const double dx = std::cos(angle), dy = std::sin(angle);
    double nearest = 1e9, along = 0;
    const Wall* hit = nullptr;
    for (const Wall& wall : walls_) {
      const double ex = wall.x1 - wall.x0, ey = wall.y1 - wall.y0;
      const double denom = dx * ey - dy * ex;
      if (std::fabs(denom) < 1e-12) continue;
      const double qx = wall.x0 - pose.x, qy = wall.y0 - pose.y;
      const double t = (qx * ey - qy * ex) / denom;  // along the ray
      const double s = (qx * dy - qy * dx) / denom;  // along the wall, 0..1
      if (t > 1e-6 && s >= 0 && s <= 1 && t < nearest) {
        nearest = t;
        along = s * std::hypot(ex, ey);
        hit = &wall;
      }
    }
    const double depth = nearest * std::cos(offset);  // perpendicular: straight walls
    for (int row = 0; row < h; ++row) {
      const double slope = ((h / 2.0) - row - 0.5) / focal;
      const double up = camera.height_m + depth * slope;
      double shade;
      if (hit != nullptr && up >= 0 && up <= wall_height_m_) {
        shade = WallShade(*hit, along, up) * std::clamp(1.2 - depth / 120.0, 0.5, 1.0);
      } else if (slope > 0) {
        shade = 235 - 60 * slope;  // sky
      } else {
        shade = 70 + 40 * std::min(1.0, -slope * 4);  // ground, brighter near the camera
      }
      image[static_cast<size_t>(row) * w + col] =
          static_cast<uint8_t>(std::clamp(shade * lighting, 0.0, 255.0));
    }
  }
}

namespace {

// Pose at arc length s along a rounded rectangle, s = 0 at the middle of the bottom side
// heading +x, counter-clockwise.
Pose2D RoundedRectangleAt(double w, double d, double s) {
  const double r = std::min(w, d) * 0.2;
  const double sx = w - 2 * r, sy = d - 2 * r, arc = kPi * r / 2;
  const double length = 2 * sx + 2 * sy + 4 * arc;
  s = std::fmod(s + sx / 2, length);  // from the bottom-left end of the bottom side
  if (s < 0) s += length;
  const double straight[4] = {sx, sy, sx, sy};
  // Start of each straight side and the centre of the corner after it.
  const double sx0[4] = {-w / 2 + r, w / 2, w / 2 - r, -w / 2};
  const double sy0[4] = {-d / 2, -d / 2 + r, d / 2, d / 2 - r};
  const double cx[4] = {w / 2 - r, w / 2 - r, -w / 2 + r, -w / 2 + r};
  const double cy[4] = {-d / 2 + r, d / 2 - r, d / 2 - r, -d / 2 + r};
  for (int side = 0; side < 4; ++side) {
    const double heading = side * kPi / 2;
    if (s < straight[side]) {
      return {sx0[side] + s * std::cos(heading), sy0[side] + s * std::sin(heading), WrapToPi(heading)};
    }
    s -= straight[side];
    if (s < arc || side == 3) {
      const double a = std::min(s, arc) / r;  // turned so far
      const double radial = heading - kPi / 2 + a;
      return {cx[side] + r * std::cos(radial), cy[side] + r * std::sin(radial), WrapToPi(heading + a)};
    }
    s -= arc;
  }
  return {};
}

}  // namespace

std::vector<TimedPose> LoopRoute(double width_m, double depth_m, int laps, double speed_mps,
                                 double rate_hz) {
  const double r = std::min(width_m, depth_m) * 0.2;
  const double length = 2 * (width_m - 2 * r) + 2 * (depth_m - 2 * r) + kTwoPi * r;
  const auto samples = static_cast<size_t>(std::floor(laps * length / speed_mps * rate_hz)) + 1;
  std::vector<TimedPose> route;
  route.reserve(samples);
  for (size_t i = 0; i < samples; ++i) {
    const double t = static_cast<double>(i) / rate_hz;
    route.push_back({t, RoundedRectangleAt(width_m, depth_m, speed_mps * t)});
  }
  return route;
}

LoopSequence::LoopSequence(const LoopSequenceOptions& options)
    : options_(options),
      world_(options.seed, options.facade_styles),
      route_(LoopRoute(options.width_m, options.depth_m, options.laps, options.speed_mps, options.rate_hz)) {
  OdometryNoise noise = options.noise;
  noise.seed = Hash(options.seed, noise.seed);
  odometry_ = eval::OdometryFromRoute(route_, noise);
}

void LoopSequence::Render(size_t i, std::vector<uint8_t>& image) const {
  world_.Render(route_[i].pose, options_.camera, options_.lighting, image);
}

LoopDataset::LoopDataset(const LoopSequenceOptions& options) : sequence_(options) {
  std::vector<double> stamps;
  std::vector<std::optional<Pose2D>> truth;
  std::vector<Odometry> odometry;
  for (size_t i = 0; i < sequence_.size(); ++i) {
    stamps.push_back(sequence_.truth(i).t);
    truth.emplace_back(sequence_.truth(i).pose);
    odometry.push_back(sequence_.odometry(i));
  }
  Init(eval::DatasetFormat::kSimulated,
       absl::StrCat("simulated ", options.width_m, "x", options.depth_m, " m loop, ", options.laps, " laps, ",
                    sequence_.size(), " frames of ", options.camera.width, "x", options.camera.height,
                    " pixels, seed ", options.seed),
       std::move(stamps), std::move(truth), std::move(odometry));
}

absl::StatusOr<cv::Mat> LoopDataset::LoadImage(size_t i, std::string* name) {
  *name = absl::StrCat("simulated frame ", i);
  sequence_.Render(i, buffer_);
  return cv::Mat(sequence_.camera().height, sequence_.camera().width, CV_8UC1, buffer_.data()).clone();
}

}  // namespace ratslam::sim
