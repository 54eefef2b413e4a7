#include "eval/trajectory_error.h"

#include <algorithm>
#include <cassert>
#include <cmath>

namespace ratslam::eval {

ErrorStats AlignedPositionError(const std::vector<Pose2D>& estimate, const std::vector<Pose2D>& truth) {
  assert(estimate.size() == truth.size());
  ErrorStats stats;
  const size_t n = std::min(estimate.size(), truth.size());
  if (n == 0) return stats;
  double ex = 0, ey = 0, tx = 0, ty = 0;
  for (size_t i = 0; i < n; ++i) {
    ex += estimate[i].x;
    ey += estimate[i].y;
    tx += truth[i].x;
    ty += truth[i].y;
  }
  ex /= static_cast<double>(n);
  ey /= static_cast<double>(n);
  tx /= static_cast<double>(n);
  ty /= static_cast<double>(n);
  // The rotation maximising the correlation of the centred point sets.
  double dot = 0, cross = 0;
  for (size_t i = 0; i < n; ++i) {
    const double ax = estimate[i].x - ex, ay = estimate[i].y - ey;
    const double bx = truth[i].x - tx, by = truth[i].y - ty;
    dot += ax * bx + ay * by;
    cross += ax * by - ay * bx;
  }
  const double angle = std::atan2(cross, dot), c = std::cos(angle), s = std::sin(angle);
  std::vector<double> errors(n);
  double squares = 0, sum = 0;
  for (size_t i = 0; i < n; ++i) {
    const double ax = estimate[i].x - ex, ay = estimate[i].y - ey;
    errors[i] = std::hypot(tx + c * ax - s * ay - truth[i].x, ty + s * ax + c * ay - truth[i].y);
    squares += errors[i] * errors[i];
    sum += errors[i];
  }
  stats.n = n;
  stats.rmse = std::sqrt(squares / static_cast<double>(n));
  stats.mean = sum / static_cast<double>(n);
  stats.max = *std::max_element(errors.begin(), errors.end());
  std::sort(errors.begin(), errors.end());
  stats.median = n % 2 == 1 ? errors[n / 2] : 0.5 * (errors[n / 2 - 1] + errors[n / 2]);
  return stats;
}

}  // namespace ratslam::eval
