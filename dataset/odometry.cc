#include "dataset/odometry.h"

#include <cmath>

#include "core/angles.h"
#include "dataset/random.h"

namespace ratslam::dataset {

std::vector<Odometry> OdometryFromRoute(const std::vector<TimedPose>& route, const OdometryNoise& noise) {
  std::vector<Odometry> odometry(route.size());
  Random random(noise.seed);
  for (size_t i = 1; i < route.size(); ++i) {
    const double dt = route[i].t - route[i - 1].t;
    if (!(dt > 0)) continue;
    const Pose2D& a = route[i - 1].pose;
    const Pose2D& b = route[i].pose;
    Odometry& o = odometry[i];
    o.v_trans = std::hypot(b.x - a.x, b.y - a.y) / dt * noise.trans_scale + noise.trans_sigma * random.Gaussian();
    o.v_rot = SignedDeltaAngle(a.theta, b.theta) / dt + noise.rot_bias + noise.rot_sigma * random.Gaussian();
  }
  return odometry;
}

}  // namespace ratslam::dataset
