// What a store holds of one map, as its writer last wrote it, and what the map in memory
// gained or changed since: shared by the stores' writers, so that each commit writes
// only what is new and a checkpoint only the poses that moved.
#ifndef RATSLAM_STORAGE_MAP_DELTA_H_
#define RATSLAM_STORAGE_MAP_DELTA_H_

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "core/engine.h"
#include "core/map.h"

namespace ratslam::storage {

class MapDelta {
 public:
  // The session and frame that created an element.
  struct Provenance {
    uint32_t session_id;
    uint64_t frame;
  };

  // `map` holds exactly what the store holds.
  explicit MapDelta(const Map& map);

  void Record(uint32_t session_id, uint64_t frame, const FrameResult& result);

  // Works out what writing `map` must write: its new elements; with `poses` (a
  // checkpoint), also the experiences whose pose or solved pose moved and the adaptive
  // thresholds' state when it changed. FailedPrecondition for a map smaller than what was
  // written. Nothing changes until Written().
  absl::Status Plan(const Map& map, bool poses);
  // After Plan: whether the map changes at all, and whether the write should touch the
  // map's updated_at (at checkpoints only, and only after a change).
  bool changes_map() const { return changes_map_; }
  bool touch() const { return touch_; }

  // The new elements: ids [first, end).
  uint32_t first_template() const { return templates_; }
  uint32_t first_experience() const { return experiences_; }
  uint32_t first_link() const { return links_; }
  uint32_t first_place() const { return places_; }
  std::optional<Provenance> template_from(uint32_t id) const;
  std::optional<Provenance> experience_from(uint32_t id) const;
  std::optional<Provenance> place_from(uint32_t id) const;
  std::span<const uint32_t> moved() const { return moved_; }        // pose changed
  std::span<const uint32_t> resolved() const { return resolved_; }  // solved pose changed
  // The adaptive thresholds' state to write (serialized), or null when unchanged.
  const std::string* adaptive() const { return adaptive_changed_ ? &adaptive_buffer_ : nullptr; }

  // The planned write of `map` was committed: the store now holds it.
  void Written(const Map& map);

 private:
  uint32_t templates_ = 0;
  uint32_t experiences_ = 0;
  uint32_t links_ = 0;
  uint32_t places_ = 0;
  std::vector<std::array<double, 3>> poses_;   // every experience's pose as written
  std::vector<std::array<double, 3>> solved_;  // the solved poses as written
  absl::flat_hash_map<uint32_t, Provenance> template_from_;
  absl::flat_hash_map<uint32_t, Provenance> experience_from_;
  absl::flat_hash_map<uint32_t, Provenance> place_from_;
  std::string adaptive_written_;  // the adaptive thresholds' state as written (serialized)
  bool changed_since_checkpoint_ = false;
  // The plan, reused from write to write.
  std::vector<uint32_t> moved_;
  std::vector<uint32_t> resolved_;
  std::string adaptive_buffer_;
  bool adaptive_changed_ = false;
  bool changes_map_ = false;
  bool touch_ = false;
};

// A template's mean intensity in [0, 1], as the stores keep it with its cells.
double TemplateMean(std::span<const uint8_t> cells);

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_MAP_DELTA_H_
