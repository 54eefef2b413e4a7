#include "eval/clusters.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "nlohmann/json.hpp"

namespace ratslam::eval {
namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();

// The smallest SAD of `view` (region sum `view_sum`) against the candidates j < n for
// which `use(j)` holds, below `cutoff`; exact pruning as in FindBest.
int64_t NearestSad(const LocalViewMatcher& matcher, std::span<const uint8_t> view, int64_t view_sum, size_t n,
                   const std::function<std::span<const uint8_t>(size_t)>& cells,
                   const std::vector<RegionSumBounds>& bounds, const std::function<bool(size_t)>& use, int64_t cutoff) {
  int64_t best = cutoff;
  for (size_t j = 0; j < n; ++j) {
    if (!use(j)) continue;
    const RegionSumBounds& b = bounds[j];
    const int64_t lower = std::max<int64_t>({view_sum - b.hi, int64_t{b.lo} - view_sum, 0});
    if (lower >= best) continue;
    best = std::min(best, matcher.MinSad(view, cells(j), best - 1));
  }
  return best;
}

}  // namespace

ClusterReport ComputeClusters(const LocalViewMatcher& matcher, const TemplateStore& templates,
                              const std::vector<uint8_t>& views, const std::vector<std::optional<uint32_t>>& cluster) {
  ClusterReport report;
  const size_t cells = static_cast<size_t>(matcher.cell_count());
  const size_t n = cluster.size();
  auto view = [&](size_t i) { return std::span<const uint8_t>(views.data() + i * cells, cells); };
  const int64_t no_limit = std::numeric_limits<int64_t>::max();

  std::vector<std::vector<size_t>> members(templates.size());
  std::vector<int64_t> view_sums(n);
  std::vector<RegionSumBounds> view_bounds(n);
  for (size_t i = 0; i < n; ++i) {
    if (!cluster[i]) {
      ++report.outliers;
      continue;
    }
    members[*cluster[i]].push_back(i);
    view_sums[i] = matcher.ViewRegionSum(view(i));
    view_bounds[i] = matcher.Bounds(view(i));
    ++report.objects;
  }
  std::vector<RegionSumBounds> template_bounds(templates.size());
  for (uint32_t k = 0; k < templates.size(); ++k) template_bounds[k] = templates.bounds(k);

  for (uint32_t k = 0; k < templates.size(); ++k) {
    if (members[k].empty()) continue;  // a template nobody is recognised as (cannot happen in mapping)
    ClusterStats c;
    c.id = k;
    c.objects = members[k].size();
    double sum = 0;
    for (size_t i : members[k]) {
      const double d = matcher.Distance(static_cast<uint32_t>(matcher.MinSad(view(i), templates.cells(k), no_limit)));
      c.radius = std::max(c.radius, d);
      sum += d;
    }
    c.mean_distance = sum / static_cast<double>(c.objects);
    // The nearest object of another cluster to this centre.
    const std::vector<RegionSumBounds> centre_bounds(1, template_bounds[k]);
    int64_t best = no_limit;
    for (size_t i = 0; i < n; ++i) {
      if (!cluster[i] || *cluster[i] == k) continue;
      best = NearestSad(
          matcher, view(i), view_sums[i], 1, [&](size_t) { return templates.cells(k); }, centre_bounds,
          [](size_t) { return true; }, best);
    }
    c.nearest_other = best == no_limit ? kInfinity : matcher.Distance(static_cast<uint32_t>(best));
    c.dunn = c.radius > 0 ? c.nearest_other / c.radius : kInfinity;
    report.clusters.push_back(c);
  }

  // eq. 6 and 10: the closest pair of objects in different clusters.
  int64_t closest = no_limit;
  for (size_t i = 0; i < n; ++i) {
    if (!cluster[i]) continue;
    closest = NearestSad(
        matcher, view(i), view_sums[i], n, view, view_bounds,
        [&](size_t j) { return j != i && cluster[j] && *cluster[j] != *cluster[i]; }, closest);
  }
  double max_radius = 0;
  size_t finite = 0;
  for (const ClusterStats& c : report.clusters) {
    report.mean_objects += static_cast<double>(c.objects);
    report.mean_radius += c.radius;
    report.mean_distance += c.mean_distance;
    if (std::isfinite(c.nearest_other)) report.mean_nearest_other += c.nearest_other;
    if (std::isfinite(c.dunn)) {
      report.mean_dunn += c.dunn;
      ++finite;
    } else {
      ++report.infinite_dunn;
    }
    max_radius = std::max(max_radius, c.radius);
  }
  const double clusters = static_cast<double>(report.clusters.size());
  if (clusters > 0) {
    report.mean_objects /= clusters;
    report.mean_radius /= clusters;
    report.mean_distance /= clusters;
    report.mean_nearest_other /= clusters;
  }
  if (finite > 0) report.mean_dunn /= static_cast<double>(finite);
  report.min_separation = closest == no_limit ? kInfinity : matcher.Distance(static_cast<uint32_t>(closest));
  report.dunn_index = max_radius > 0 ? report.min_separation / max_radius : kInfinity;
  return report;
}

std::string ClusterSummaryJson(const ClusterReport& r) {
  auto number = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  const nlohmann::json j = {{"clusters", r.clusters.size()},
                            {"objects", r.objects},
                            {"outliers", r.outliers},
                            {"mean_objects", number(r.mean_objects)},
                            {"mean_radius", number(r.mean_radius)},
                            {"mean_distance_to_centre", number(r.mean_distance)},
                            {"mean_nearest_other", number(r.mean_nearest_other)},
                            {"mean_dunn", number(r.mean_dunn)},
                            {"single_object_clusters", r.infinite_dunn},
                            {"min_separation", number(r.min_separation)},
                            {"dunn_index", number(r.dunn_index)}};
  return j.dump();
}

absl::Status WriteClusterCsv(const ClusterReport& report, const std::string& path) {
  std::ofstream out(path);
  if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path));
  out << "cluster,objects,radius,mean_distance,nearest_other,dunn\n";
  auto number = [](double v) { return std::isfinite(v) ? absl::StrFormat("%.6f", v) : std::string("inf"); };
  for (const ClusterStats& c : report.clusters) {
    out << c.id << ',' << c.objects << ',' << number(c.radius) << ',' << number(c.mean_distance) << ','
        << number(c.nearest_other) << ',' << number(c.dunn) << '\n';
  }
  out.flush();
  if (!out) return absl::DataLossError(absl::StrCat("writing ", path, " failed"));
  return absl::OkStatus();
}

}  // namespace ratslam::eval
