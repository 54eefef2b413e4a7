#include "eval/ate.h"

#include <algorithm>
#include <cmath>

#include "Eigen/Geometry"
#include "absl/strings/str_cat.h"

namespace ratslam::eval {

absl::StatusOr<AteResult> ComputeAte(const dataset::Trajectory& gt, const dataset::Trajectory& est,
                                     const AteOptions& options) {
  AteResult result;
  const bool by_time = options.by_time && !gt.stamps.empty() && !est.stamps.empty();
  if (by_time) {
    result.pairs = dataset::AssociateByTime(gt.stamps, est.stamps, options.max_dt, options.offset);
    if (result.pairs.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat("no timestamps of the two trajectories are less than ", options.max_dt, " s apart (--max-dt)"));
    }
  } else {
    if (gt.size() != est.size()) {
      return absl::InvalidArgumentError(absl::StrCat("the trajectories have ", gt.size(), " and ", est.size(),
                                                     " poses; without timestamps they are paired by index"));
    }
    for (size_t i = 0; i < gt.size(); ++i) result.pairs.emplace_back(i, i);
  }
  const size_t n = result.pairs.size();
  Eigen::Matrix3Xd gt_points(3, n), est_points(3, n);
  for (size_t i = 0; i < n; ++i) {
    gt_points.col(static_cast<Eigen::Index>(i)) = gt.positions[result.pairs[i].first];
    est_points.col(static_cast<Eigen::Index>(i)) = est.positions[result.pairs[i].second];
  }
  if (options.alignment != Alignment::kNone) {
    if (n < 3) return absl::InvalidArgumentError(absl::StrCat("alignment needs at least 3 pairs, got ", n));
    result.alignment = Eigen::umeyama(est_points, gt_points, options.alignment == Alignment::kSim3);
    if (!result.alignment.allFinite()) {
      return absl::InvalidArgumentError("the estimated positions are degenerate (all equal): cannot align");
    }
    result.scale = options.alignment == Alignment::kSim3 ? result.alignment.block<3, 1>(0, 0).norm() : 1.0;
  }
  const Eigen::Matrix3d linear = result.alignment.block<3, 3>(0, 0);
  const Eigen::Vector3d translation = result.alignment.block<3, 1>(0, 3);
  result.errors.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const auto c = static_cast<Eigen::Index>(i);
    result.errors[i] = (linear * est_points.col(c) + translation - gt_points.col(c)).norm();
  }
  result.n = n;
  double sum = 0;
  for (double e : result.errors) {
    sum += e;
    result.sse += e * e;
  }
  result.mean = sum / static_cast<double>(n);
  result.rmse = std::sqrt(result.sse / static_cast<double>(n));
  double variance = 0;
  for (double e : result.errors) variance += (e - result.mean) * (e - result.mean);
  result.std = std::sqrt(variance / static_cast<double>(n));
  std::vector<double> sorted = result.errors;
  std::sort(sorted.begin(), sorted.end());
  result.min = sorted.front();
  result.max = sorted.back();
  result.median = n % 2 == 1 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
  return result;
}

absl::StatusOr<AteResult> ComputePlanarAte(const std::vector<Pose2D>& gt, const std::vector<Pose2D>& est,
                                           Alignment alignment) {
  auto to_trajectory = [](const std::vector<Pose2D>& poses) {
    dataset::Trajectory t;
    for (const Pose2D& p : poses) {
      t.positions.emplace_back(p.x, p.y, 0.0);
      t.orientations.emplace_back(Eigen::AngleAxisd(p.theta, Eigen::Vector3d::UnitZ()));
    }
    return t;
  };
  AteOptions options;
  options.alignment = alignment;
  options.by_time = false;
  return ComputeAte(to_trajectory(gt), to_trajectory(est), options);
}

}  // namespace ratslam::eval
