// The shared map: landmark templates, the experience graph and their id counters, with
// the options snapshot they were built under. Every client on a map shares one Map; each
// client's own state is an Agent (core/agent.h).
#ifndef RATSLAM_CORE_MAP_H_
#define RATSLAM_CORE_MAP_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/statusor.h"
#include "core/adaptive_thresholds.h"
#include "core/experience_map.h"
#include "core/local_view.h"
#include "core/options.h"
#include "core/place_index.h"
#include "core/types.h"
#include "ratslam/v1/state.pb.h"

namespace ratslam {

// Where a template sits in pose-cell space.
struct TemplateInfo {
  double pc_x = 0;
  double pc_y = 0;
  double pc_th = 0;
};

// Thread safety: const methods may run concurrently; mutations (only ever by the map's
// single worker) must not overlap any call.
class Map {
 public:
  // `options` must be valid (ValidateOptions).
  explicit Map(const RatSlamOptions& options);

  Map(const Map&) = delete;
  Map& operator=(const Map&) = delete;

  const RatSlamOptions& options() const { return options_; }
  const TemplateStore& templates() const { return templates_; }
  const TemplateInfo& template_info(uint32_t id) const { return template_infos_[id]; }
  // The experiences created while template `id` was the active landmark, in creation order.
  std::span<const uint32_t> template_experiences(uint32_t id) const;
  const ExperienceGraph& graph() const { return graph_; }
  ExperienceGraph& mutable_graph() { return graph_; }

  // The map as kept: the least-squares poses of the whole graph (SolveLeastSquares), for
  // experiences [0, size()), as of the last SolveKeptPoses (when a mapping session ends,
  // and before an export; a no-op when no experience or link came since). The engine runs
  // on the graph's own poses, which this never changes, so a resumed session continues
  // exactly. Empty until the first solve.
  std::span<const Pose2D> solved_poses() const { return solved_poses_; }
  void SolveKeptPoses();

  // The thresholds in force: the options' own, or the adaptive mode's of this map now.
  Thresholds thresholds() const { return adaptive_ ? adaptive_->thresholds() : fixed_thresholds_; }
  // The adaptive mode's state; null for fixed thresholds.
  const AdaptiveThresholds* adaptive_thresholds() const { return adaptive_ ? &*adaptive_ : nullptr; }
  // Adaptive thresholds: samples the distances of a mapping frame's view (before any
  // template it creates is added) and updates the thresholds. Does nothing for fixed ones.
  void ObserveView(std::span<const uint8_t> view);

  // Stores a template (template_x_size * template_y_size levels) seen with the pose-cell
  // peak at (pc_x, pc_y, pc_th); returns its id.
  uint32_t AddTemplate(std::span<const uint8_t> cells, double pc_x, double pc_y, double pc_th);

  // Records that experience `experience_id` was created with `template_id` active. Called
  // by whoever adds an experience to the graph.
  void AttachExperience(uint32_t template_id, uint32_t experience_id);

  // The place index (core/place_index.h): one place per mapping frame with a view, as
  // place_recognition decides. Its descriptors have the templates' size.
  const PlaceIndex& places() const { return places_; }
  // `descriptor` from PlaceDescriber; `place` as PlaceIndex::Add requires.
  uint32_t AddPlace(std::span<const uint8_t> descriptor, const Place& place) { return places_.Add(descriptor, place); }
  // For a map mapped before places existed: lays what its graph can still say, one place
  // per experience, described from the landmark it was created with, in runs that follow
  // experiences created one after another (each by an odometry link from the one before,
  // whose length is the distance; one at no distance from the last place gets none).
  // Coarser than the places a mapping session lays (one per experience, not per frame; a
  // landmark's view, not the frame's), but it lets sequences localise on the map. Returns
  // how many it laid; FailedPrecondition, saying why, for a map without experiences, one
  // with places, one with place_recognition off, or one whose thresholds leave a gap
  // (two thresholds, adaptive ones): too few experiences to rebuild from.
  absl::StatusOr<uint32_t> RebuildPlaces();

  // Bytes held in memory by templates, by the graph and by the place index.
  size_t template_bytes() const;
  size_t graph_bytes() const { return graph_.bytes(); }
  size_t place_bytes() const { return places_.bytes(); }

  // The whole map, for export; FromSnapshot rebuilds an identical map, checking that the
  // snapshot is consistent (valid options, template and descriptor sizes, dense ids, link
  // ends, template and experience references that exist, runs in order).
  v1::MapSnapshot ToSnapshot() const;
  static absl::StatusOr<std::unique_ptr<Map>> FromSnapshot(const v1::MapSnapshot& snapshot);

 private:
  RatSlamOptions options_;
  LocalViewMatcher matcher_;  // for the pruning bounds of stored templates, and sampling
  Thresholds fixed_thresholds_;
  std::vector<Pose2D> solved_poses_;
  size_t solved_links_ = 0;  // links there at the last solve
  std::optional<AdaptiveThresholds> adaptive_;
  TemplateStore templates_;
  std::vector<TemplateInfo> template_infos_;
  // Most templates have one experience or none, so a list per template would cost more
  // than the rest of its bookkeeping: the first is kept here (kNoExperience for none), and
  // the whole list, first included, only for templates with more than one.
  static constexpr uint32_t kNoExperience = UINT32_MAX;
  std::vector<uint32_t> first_experience_;
  absl::flat_hash_map<uint32_t, std::vector<uint32_t>> more_experiences_;
  ExperienceGraph graph_;
  PlaceIndex places_;
};

// Whether thresholds leave a gap between s_m and s_c whose frames make no experience:
// two of them apart, or adaptive ones (which may part at any time).
inline bool ThresholdsLeaveAGap(const Thresholds& thresholds, bool adaptive) {
  return adaptive || thresholds.create > thresholds.recognize;
}

// Whether a place (the `index`th, for the message) fits `map` before it is added: its
// descriptor's size, an experience that exists, a run that exists or comes next, a
// distance beyond its run's last. InvalidArgument saying which does not.
absl::Status CheckPlace(const Map& map, int64_t index, size_t descriptor_size, uint32_t experience, uint32_t run,
                        double distance);

}  // namespace ratslam

#endif  // RATSLAM_CORE_MAP_H_
