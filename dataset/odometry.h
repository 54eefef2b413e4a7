// Odometry derived from a ground-truth route: how the KITTI routes are driven here, and
// how any dataset without wheel odometry can be, with seeded noise and bias.
#ifndef RATSLAM_DATASET_ODOMETRY_H_
#define RATSLAM_DATASET_ODOMETRY_H_

#include <cstdint>
#include <vector>

#include "core/types.h"

namespace ratslam::dataset {

struct TimedPose {
  double t;
  Pose2D pose;
};

struct OdometryNoise {
  uint64_t seed = 1;
  double trans_sigma = 0;  // m/s, per sample
  double rot_sigma = 0;    // rad/s, per sample
  double trans_scale = 1;  // multiplies every translation speed
  double rot_bias = 0;     // rad/s added to every rotation speed
};

// Velocities that take pose i-1 to pose i (element 0 is zero), with noise. Samples with no
// time between them get zero velocity.
std::vector<Odometry> OdometryFromRoute(const std::vector<TimedPose>& route, const OdometryNoise& noise);

}  // namespace ratslam::dataset

#endif  // RATSLAM_DATASET_ODOMETRY_H_
