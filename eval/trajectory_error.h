// Position error of an estimated planar trajectory against ground truth, after the rigid
// motion that aligns them best (2-D Umeyama without scale). The full ATE tool (SE(3) and
// Sim(3), TUM association) builds on this in `ratslam-eval ate`.
#ifndef RATSLAM_EVAL_TRAJECTORY_ERROR_H_
#define RATSLAM_EVAL_TRAJECTORY_ERROR_H_

#include <vector>

#include "core/types.h"

namespace ratslam::eval {

struct ErrorStats {
  size_t n = 0;
  double rmse = 0;
  double mean = 0;
  double median = 0;
  double max = 0;
};

// Errors of `estimate[i]` against `truth[i]` (equal lengths, matched by index) after
// aligning the estimate to the truth by the least-squares rotation and translation.
ErrorStats AlignedPositionError(const std::vector<Pose2D>& estimate, const std::vector<Pose2D>& truth);

}  // namespace ratslam::eval

#endif  // RATSLAM_EVAL_TRAJECTORY_ERROR_H_
