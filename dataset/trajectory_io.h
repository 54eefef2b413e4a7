// Reading trajectories in the formats evaluation tools use: TUM (`t tx ty tz qx qy qz qw`)
// and KITTI (12 numbers per line: the 3x4 camera-to-world matrix, row-major), and pairing
// two trajectories' poses by time (how datasets meet their ground truth, and how ATE pairs).
#ifndef RATSLAM_DATASET_TRAJECTORY_IO_H_
#define RATSLAM_DATASET_TRAJECTORY_IO_H_

#include <string>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "core/types.h"

namespace ratslam::dataset {

struct Trajectory {
  // Seconds, one per pose; empty for KITTI poses read without a times file.
  std::vector<double> stamps;
  std::vector<Eigen::Vector3d> positions;
  std::vector<Eigen::Quaterniond> orientations;
  // Lines whose timestamp repeated an earlier line's (TUM format): each replaced it.
  size_t repeated_stamps = 0;

  size_t size() const { return positions.size(); }
};

enum class TrajectoryFormat { kTum, kKitti };

// TUM format: blank lines and lines starting with '#' are skipped; commas and tabs count
// as spaces (as TUM's tools read them). A repeated timestamp keeps the later line's pose.
absl::StatusOr<Trajectory> ReadTumTrajectory(const std::string& path);

// KITTI format; `times_path`, if not empty, gives one timestamp per pose (KITTI's
// times.txt).
absl::StatusOr<Trajectory> ReadKittiTrajectory(const std::string& path, const std::string& times_path = "");

// Planar poses (x, y, heading) of 3-D poses on the ground plane:
// - KITTI's camera frame (x right, y down, z forward; the world is the first camera):
//   forward z becomes x, left (-x) becomes y, the heading is the optical axis'.
Pose2D PlanarFromKittiCamera(const Eigen::Vector3d& t, const Eigen::Quaterniond& q);
// - a camera's optical frame (z forward) in a z-up world (TUM RGB-D ground truth).
Pose2D PlanarFromOpticalFrame(const Eigen::Vector3d& t, const Eigen::Quaterniond& q);
// - a body frame (x forward) in a z-up world (robots, and what ratslam-sim writes).
Pose2D PlanarFromBodyFrame(const Eigen::Vector3d& t, const Eigen::Quaterniond& q);

// The format of a file, from the number of values on its first data line (8: TUM,
// 12: KITTI).
absl::StatusOr<TrajectoryFormat> DetectTrajectoryFormat(const std::string& path);

// Pairs (ground-truth index, estimate index) as TUM's associate.py makes them: every pair
// with |t_gt - (t_est + offset)| < max_dt is a candidate; candidates are taken in order of
// increasing difference (then ground-truth time, then estimate time) as long as neither
// side is taken yet. Sorted by ground-truth time. With max_dt = 0.01 this gives the pairs
// of evo's default association on the usual data.
std::vector<std::pair<size_t, size_t>> AssociateByTime(const std::vector<double>& gt_stamps,
                                                       const std::vector<double>& est_stamps, double max_dt,
                                                       double offset = 0.0);

}  // namespace ratslam::dataset

#endif  // RATSLAM_DATASET_TRAJECTORY_IO_H_
