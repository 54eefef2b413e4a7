// Routes for the simulator: the built-in loop, and real ground-truth trajectories projected
// on the ground plane.
#ifndef RATSLAM_SIM_ROUTES_H_
#define RATSLAM_SIM_ROUTES_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "dataset/odometry.h"

namespace ratslam::sim {

// `laps` laps of a rounded rectangle of `width_m` x `depth_m` metres centred on the
// origin, counter-clockwise, at `speed_mps`, sampled at `rate_hz`.
std::vector<dataset::TimedPose> LoopRoute(double width_m, double depth_m, int laps, double speed_mps, double rate_hz);

// KITTI poses (3x4 per line) with their times (KITTI's times.txt; empty: `times_path`
// derived as <dir>/times/<name> if that exists, else 10 Hz).
absl::StatusOr<std::vector<dataset::TimedPose>> ReadKittiRoute(const std::string& poses_path,
                                                               std::string times_path = "");

// A TUM-format trajectory of a camera (optical axis z, z-up world), as TUM RGB-D's
// ground truth, or of a body (x forward) when `optical` is false.
absl::StatusOr<std::vector<dataset::TimedPose>> ReadTumRoute(const std::string& path, bool optical = true);

}  // namespace ratslam::sim

#endif  // RATSLAM_SIM_ROUTES_H_
