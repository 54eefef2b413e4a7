#include "tests/test_util.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "Eigen/Geometry"
#include "gtest/gtest.h"

namespace ratslam::testing {

std::string SharedDataPath(const std::string& relative) {
  return std::string(RATSLAM_SHARED_DATA_DIR) + "/" + relative;
}

bool RequireSharedData(const std::string& relative) {
  const std::string path = SharedDataPath(relative);
  if (std::filesystem::exists(path)) return true;
  const char* ci = std::getenv("CI");
  if (ci != nullptr && std::string(ci) == "true") {
    ADD_FAILURE() << "shared dataset missing under CI: " << path;
  } else {
    GTEST_LOG_(WARNING) << "shared dataset missing, test skipped: " << path;
  }
  return false;
}

std::string SourcePath(const std::string& relative) { return std::string(RATSLAM_SOURCE_DIR) + "/" + relative; }

std::string NordlandFrame(const std::string& season, int index) {
  char name[64];
  std::snprintf(name, sizeof(name), "nordland/%s/images-%05d.png", season.c_str(), index * 10);
  return SharedDataPath(name);
}

double AlignedMeanError(const std::vector<Pose2D>& truth, const std::vector<Pose2D>& estimate) {
  const auto n = static_cast<Eigen::Index>(truth.size());
  Eigen::Matrix3Xd truth_points(3, n), estimate_points(3, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Pose2D& t = truth[static_cast<size_t>(i)];
    const Pose2D& e = estimate[static_cast<size_t>(i)];
    truth_points.col(i) = Eigen::Vector3d(t.x, t.y, 0.0);
    estimate_points.col(i) = Eigen::Vector3d(e.x, e.y, 0.0);
  }
  const Eigen::Matrix4d alignment = Eigen::umeyama(estimate_points, truth_points, false);
  const Eigen::Matrix3d linear = alignment.block<3, 3>(0, 0);
  const Eigen::Vector3d translation = alignment.block<3, 1>(0, 3);
  double sum = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    sum += (linear * estimate_points.col(i) + translation - truth_points.col(i)).norm();
  }
  return sum / static_cast<double>(n);
}

}  // namespace ratslam::testing
