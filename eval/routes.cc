#include "eval/routes.h"

#include <filesystem>

#include "eval/trajectory_io.h"

namespace ratslam::eval {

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

}  // namespace ratslam::eval
