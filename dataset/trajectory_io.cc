#include "dataset/trajectory_io.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <tuple>
#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "dataset/text_file.h"

namespace ratslam::dataset {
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

std::vector<std::pair<size_t, size_t>> AssociateByTime(const std::vector<double>& gt_stamps,
                                                       const std::vector<double>& est_stamps, double max_dt,
                                                       double offset) {
  // Estimate indices in time order, so that the candidates of each ground-truth stamp are
  // a contiguous run.
  std::vector<size_t> est_order(est_stamps.size());
  std::iota(est_order.begin(), est_order.end(), 0);
  std::sort(est_order.begin(), est_order.end(), [&](size_t a, size_t b) { return est_stamps[a] < est_stamps[b]; });
  std::vector<double> shifted(est_order.size());
  for (size_t k = 0; k < est_order.size(); ++k) shifted[k] = est_stamps[est_order[k]] + offset;

  struct Candidate {
    double diff, gt_time, est_time;
    size_t gt, est;
  };
  std::vector<Candidate> candidates;
  for (size_t g = 0; g < gt_stamps.size(); ++g) {
    const double a = gt_stamps[g];
    auto it = std::lower_bound(shifted.begin(), shifted.end(), a - max_dt);
    for (; it != shifted.end() && *it - a < max_dt; ++it) {
      const double diff = std::fabs(a - *it);
      if (diff < max_dt) {
        const size_t k = static_cast<size_t>(it - shifted.begin());
        candidates.push_back({diff, a, est_stamps[est_order[k]], g, est_order[k]});
      }
    }
  }
  std::sort(candidates.begin(), candidates.end(), [](const Candidate& x, const Candidate& y) {
    return std::tie(x.diff, x.gt_time, x.est_time) < std::tie(y.diff, y.gt_time, y.est_time);
  });
  std::vector<bool> gt_used(gt_stamps.size()), est_used(est_stamps.size());
  std::vector<std::pair<size_t, size_t>> pairs;
  for (const Candidate& c : candidates) {
    if (gt_used[c.gt] || est_used[c.est]) continue;
    gt_used[c.gt] = est_used[c.est] = true;
    pairs.emplace_back(c.gt, c.est);
  }
  std::sort(pairs.begin(), pairs.end(),
            [&](const auto& x, const auto& y) { return gt_stamps[x.first] < gt_stamps[y.first]; });
  return pairs;
}

}  // namespace ratslam::dataset
