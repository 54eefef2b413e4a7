// Absolute trajectory error: associate an estimated trajectory with ground truth, align it
// (Umeyama: SE(3), or Sim(3) for monocular scale), and summarise the translational errors.
// The numbers follow evo's APE (translation part) and TUM's evaluate_ate.py.
#ifndef RATSLAM_EVAL_ATE_H_
#define RATSLAM_EVAL_ATE_H_

#include <utility>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/types.h"
#include "dataset/trajectory_io.h"

namespace ratslam::eval {

enum class Alignment { kNone, kSe3, kSim3 };

struct AteResult {
  size_t n = 0;  // pairs compared
  double rmse = 0;
  double mean = 0;
  double median = 0;
  double std = 0;  // population standard deviation, as numpy's and evo's
  double min = 0;
  double max = 0;
  double sse = 0;
  double scale = 1;                                         // Sim(3) only
  Eigen::Matrix4d alignment = Eigen::Matrix4d::Identity();  // applied to the estimate
  std::vector<double> errors;                               // per pair, in pair order
  std::vector<std::pair<size_t, size_t>> pairs;
};

struct AteOptions {
  Alignment alignment = Alignment::kSe3;
  // Associate TUM trajectories (both with timestamps) by time; otherwise by index.
  bool by_time = true;
  double max_dt = 0.02;  // TUM's evaluate_ate.py default; evo uses 0.01
  double offset = 0.0;   // added to the estimate's timestamps
};

// InvalidArgument when the trajectories cannot be compared (no pairs, different lengths
// when pairing by index, too few pairs or degenerate geometry for the alignment).
absl::StatusOr<AteResult> ComputeAte(const dataset::Trajectory& gt, const dataset::Trajectory& est,
                                     const AteOptions& options);

// The planar case: poses paired by index, z = 0.
absl::StatusOr<AteResult> ComputePlanarAte(const std::vector<Pose2D>& gt, const std::vector<Pose2D>& est,
                                           Alignment alignment = Alignment::kSe3);

}  // namespace ratslam::eval

#endif  // RATSLAM_EVAL_ATE_H_
