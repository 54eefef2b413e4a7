#include "sim/routes.h"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "core/angles.h"
#include "dataset/trajectory_io.h"

namespace ratslam::sim {

using dataset::PlanarFromBodyFrame;
using dataset::PlanarFromKittiCamera;
using dataset::PlanarFromOpticalFrame;
using dataset::ReadKittiTrajectory;
using dataset::ReadTumTrajectory;
using dataset::TimedPose;
using dataset::Trajectory;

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

std::vector<TimedPose> LoopRoute(double width_m, double depth_m, int laps, double speed_mps, double rate_hz) {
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

absl::StatusOr<std::vector<TimedPose>> ReadKittiRoute(const std::string& poses_path, std::string times_path) {
  namespace fs = std::filesystem;
  if (times_path.empty()) {
    const fs::path guess = fs::path(poses_path).parent_path() / "times" / fs::path(poses_path).filename();
    if (fs::exists(guess)) times_path = guess.string();
  }
  absl::StatusOr<Trajectory> t = ReadKittiTrajectory(poses_path, times_path);
  if (!t.ok()) return t.status();
  std::vector<TimedPose> route;
  for (size_t i = 0; i < t->size(); ++i) {
    const double time = t->stamps.empty() ? static_cast<double>(i) / 10.0 : t->stamps[i];
    route.push_back({time, PlanarFromKittiCamera(t->positions[i], t->orientations[i])});
  }
  return route;
}

absl::StatusOr<std::vector<TimedPose>> ReadTumRoute(const std::string& path, bool optical) {
  absl::StatusOr<Trajectory> t = ReadTumTrajectory(path);
  if (!t.ok()) return t.status();
  std::vector<TimedPose> route;
  for (size_t i = 0; i < t->size(); ++i) {
    route.push_back({t->stamps[i], optical ? PlanarFromOpticalFrame(t->positions[i], t->orientations[i])
                                           : PlanarFromBodyFrame(t->positions[i], t->orientations[i])});
  }
  std::sort(route.begin(), route.end(), [](const TimedPose& a, const TimedPose& b) { return a.t < b.t; });
  return route;
}

}  // namespace ratslam::sim
