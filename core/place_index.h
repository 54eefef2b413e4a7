// The place index: one compact appearance descriptor for every place a mapping session
// passed, kept beside the landmark templates and independent of the landmark rule, so
// that a localisation session sees as many places as the robot saw frames, however few
// landmarks the thresholds kept (docs/localisation.md).
#ifndef RATSLAM_CORE_PLACE_INDEX_H_
#define RATSLAM_CORE_PLACE_INDEX_H_

#include <cstddef>
#include <cstdint>
#include <span>
#include <utility>
#include <vector>

#include "core/local_view.h"

namespace ratslam {

// What a place knows besides its look: the experience the mapping session was at when it
// saw it, and where along its run it was. A run is one mapping session's places in the
// order it passed them; `distance` is the odometry travelled along the run, metres, so
// that a localisation session's own odometry says which places of a run its last frames
// should have seen.
struct Place {
  uint32_t experience = kNoId;
  uint32_t run = 0;
  double distance = 0;
};

// Patch normalisation: each patch of a view (template cells) is shifted and scaled to
// zero mean and unit deviation, then quantised to a byte (128 + 32 z, clamped), so that a
// descriptor keeps the view's local structure and loses its brightness and contrast,
// which change with the light and the season.
class PlaceDescriber {
 public:
  // `patch_size` 0: the whole view is one patch.
  PlaceDescriber(int x_size, int y_size, int patch_size);

  size_t size() const { return static_cast<size_t>(x_size_) * static_cast<size_t>(y_size_); }

  // `view` and `descriptor` both size() cells. Allocates nothing.
  void Describe(std::span<const uint8_t> view, std::span<uint8_t> descriptor) const;

 private:
  int x_size_, y_size_, patch_size_;
};

// Thread safety: const methods may run concurrently; Add must not overlap any call (the
// map's single worker, as for templates).
class PlaceIndex {
 public:
  explicit PlaceIndex(size_t descriptor_size);

  size_t descriptor_size() const { return descriptor_size_; }
  uint32_t size() const { return static_cast<uint32_t>(places_.size()); }
  bool empty() const { return places_.empty(); }
  const Place& place(uint32_t id) const { return places_[id]; }
  std::span<const uint8_t> descriptor(uint32_t id) const {
    return {descriptors_.data() + static_cast<size_t>(id) * descriptor_size_, descriptor_size_};
  }

  // Runs are numbered from 0; a new mapping session takes run_count() as its own.
  uint32_t run_count() const { return static_cast<uint32_t>(runs_.size()); }
  // A run's places in the order they were added (so by distance, which never decreases
  // along a run), and a place's position in its run.
  std::span<const uint32_t> run(uint32_t run) const { return runs_[run]; }
  uint32_t rank(uint32_t id) const { return ranks_[id]; }

  // Adds a place. `descriptor` has descriptor_size() cells; `place.run` is at most
  // run_count() (equal: a new run), and its distance is beyond the run's last.
  // The caller checks both (FromSnapshot, the engine).
  uint32_t Add(std::span<const uint8_t> descriptor, const Place& place);
  void Reserve(uint32_t places);

  // The mean absolute difference, in [0, 255], of `descriptor` (descriptor_size() cells)
  // and each place, into out[0, size()). Vectorised; allocates nothing.
  void Distances(std::span<const uint8_t> descriptor, std::span<float> out) const;

  // Bytes held in memory.
  size_t bytes() const;

 private:
  size_t descriptor_size_;
  std::vector<uint8_t> descriptors_;
  std::vector<Place> places_;
  std::vector<uint32_t> ranks_;
  std::vector<std::vector<uint32_t>> runs_;
};

}  // namespace ratslam

#endif  // RATSLAM_CORE_PLACE_INDEX_H_
