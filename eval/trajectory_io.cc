#include "eval/trajectory_io.h"

#include <cmath>
#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "eval/text_file.h"

namespace ratslam::eval {
namespace {}  // namespace

absl::StatusOr<Trajectory> ReadTumTrajectory(const std::string& path) {
  Trajectory trajectory;
  std::unordered_map<double, size_t> index_of_stamp;
  absl::Status status = ForEachRecord(path, [&](int line, const std::vector<absl::string_view>& fields) {
    absl::StatusOr<std::vector<double>> parsed = ParseNumbers(path, line, fields, 8, "t tx ty tz qx qy qz qw");
    if (!parsed.ok()) return parsed.status();
    const std::vector<double>& v = *parsed;
    const Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    if (q.norm() < 1e-6) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", line, ": the orientation quaternion is zero"));
    }
    const auto [it, inserted] = index_of_stamp.emplace(v[0], trajectory.size());
    if (!inserted) {
      // A repeated timestamp: the later line replaces the earlier one in place, as the
      // dictionary of TUM's tools does (real files have them: fr2/desk line 10863).
      trajectory.positions[it->second] = Eigen::Vector3d(v[1], v[2], v[3]);
      trajectory.orientations[it->second] = q.normalized();
      ++trajectory.repeated_stamps;
      return absl::OkStatus();
    }
    trajectory.stamps.push_back(v[0]);
    trajectory.positions.emplace_back(v[1], v[2], v[3]);
    trajectory.orientations.push_back(q.normalized());
    return absl::OkStatus();
  });
  if (!status.ok()) return status;
  if (trajectory.size() == 0) return absl::InvalidArgumentError(absl::StrCat(path, ": no poses"));
  return trajectory;
}

absl::StatusOr<Trajectory> ReadKittiTrajectory(const std::string& path, const std::string& times_path) {
  Trajectory trajectory;
  absl::Status status = ForEachRecord(path, [&](int line, const std::vector<absl::string_view>& fields) {
    absl::StatusOr<std::vector<double>> parsed = ParseNumbers(path, line, fields, 12, "a 3x4 matrix, row-major");
    if (!parsed.ok()) return parsed.status();
    const std::vector<double>& v = *parsed;
    Eigen::Matrix3d r;
    r << v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10];
    trajectory.positions.emplace_back(v[3], v[7], v[11]);
    trajectory.orientations.emplace_back(r);
    trajectory.orientations.back().normalize();
    return absl::OkStatus();
  });
  if (!status.ok()) return status;
  if (trajectory.size() == 0) return absl::InvalidArgumentError(absl::StrCat(path, ": no poses"));
  if (!times_path.empty()) {
    double previous = -INFINITY;
    status = ForEachRecord(times_path, [&](int line, const std::vector<absl::string_view>& fields) {
      absl::StatusOr<std::vector<double>> parsed = ParseNumbers(times_path, line, fields, 1, "a timestamp");
      if (!parsed.ok()) return parsed.status();
      const std::vector<double>& v = *parsed;
      if (!(v[0] > previous)) {
        return absl::InvalidArgumentError(absl::StrCat(times_path, ":", line, ": timestamps must increase"));
      }
      previous = v[0];
      trajectory.stamps.push_back(v[0]);
      return absl::OkStatus();
    });
    if (!status.ok()) return status;
    if (trajectory.stamps.size() != trajectory.size()) {
      return absl::InvalidArgumentError(absl::StrCat(times_path, " has ", trajectory.stamps.size(),
                                                     " timestamps for the ", trajectory.size(), " poses of ", path));
    }
  }
  return trajectory;
}

Pose2D PlanarFromKittiCamera(const Eigen::Vector3d& t, const Eigen::Quaterniond& q) {
  const Eigen::Matrix3d r = q.toRotationMatrix();
  return {t.z(), -t.x(), std::atan2(-r(0, 2), r(2, 2))};
}

Pose2D PlanarFromOpticalFrame(const Eigen::Vector3d& t, const Eigen::Quaterniond& q) {
  const Eigen::Matrix3d r = q.toRotationMatrix();
  return {t.x(), t.y(), std::atan2(r(1, 2), r(0, 2))};
}

Pose2D PlanarFromBodyFrame(const Eigen::Vector3d& t, const Eigen::Quaterniond& q) {
  const Eigen::Matrix3d r = q.toRotationMatrix();
  return {t.x(), t.y(), std::atan2(r(1, 0), r(0, 0))};
}

absl::StatusOr<TrajectoryFormat> DetectTrajectoryFormat(const std::string& path) {
  size_t columns = 0;
  int first_line = 0;
  absl::Status status = ForEachRecord(path, [&](int line, const std::vector<absl::string_view>& fields) {
    columns = fields.size();
    first_line = line;
    return absl::CancelledError();  // the first data line decides; stop reading
  });
  if (!status.ok()) return status;
  if (columns == 0) return absl::InvalidArgumentError(absl::StrCat(path, ": no poses"));
  if (columns == 8) return TrajectoryFormat::kTum;
  if (columns == 12) return TrajectoryFormat::kKitti;
  return absl::InvalidArgumentError(
      absl::StrCat(path, ":", first_line, ": ", columns, " values per line is neither TUM (8) nor KITTI (12)"));
}

}  // namespace ratslam::eval
