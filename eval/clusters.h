// The clustering view of the local view cells (Malichev, Lobov and Yakhno 2026, sec. 2.1):
// every landmark is a cluster whose centre is its template and whose objects are the
// frames recognised as it, the frame that created it included; frames with no landmark
// belong to no cluster. Distances are the landmark module's own d (eq. 1, the mean
// absolute difference, minimised over the same shifts), point against template.
#ifndef RATSLAM_EVAL_CLUSTERS_H_
#define RATSLAM_EVAL_CLUSTERS_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/local_view.h"

namespace ratslam::eval {

struct ClusterStats {
  uint32_t id = 0;
  size_t objects = 0;        // frames in the cluster
  double radius = 0;         // eq. 8: the largest distance from the centre to an object
  double mean_distance = 0;  // compactness: the mean distance from the centre to its objects
  // The smallest distance from the centre to an object of another cluster (infinity when
  // there is no other cluster).
  double nearest_other = 0;
  // nearest_other / radius; infinity for single-object clusters (radius 0).
  double dunn = 0;
};

struct ClusterReport {
  std::vector<ClusterStats> clusters;
  size_t objects = 0;   // frames in some cluster
  size_t outliers = 0;  // frames with no landmark
  // Means over clusters, as in Table 2 (the Dunn mean over clusters with a finite index).
  double mean_objects = 0;
  double mean_radius = 0;
  double mean_distance = 0;
  double mean_nearest_other = 0;
  double mean_dunn = 0;
  size_t infinite_dunn = 0;  // single-object clusters left out of mean_dunn
  // eq. 10 over the whole map: the smallest distance between objects of different
  // clusters (eq. 6) over the largest radius (eq. 8).
  double min_separation = 0;
  double dunn_index = 0;
};

// `views` holds one view per frame (matcher.cell_count() levels each, concatenated);
// `cluster[i]` is the landmark frame i was recognised as or created, or nullopt.
ClusterReport ComputeClusters(const LocalViewMatcher& matcher, const TemplateStore& templates,
                              const std::vector<uint8_t>& views, const std::vector<std::optional<uint32_t>>& cluster);

// JSON for summary.json (the means and eq. 10), and a CSV of every cluster.
std::string ClusterSummaryJson(const ClusterReport& report);
absl::Status WriteClusterCsv(const ClusterReport& report, const std::string& path);

}  // namespace ratslam::eval

#endif  // RATSLAM_EVAL_CLUSTERS_H_
