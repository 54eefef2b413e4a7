// Local view cells: the store of visual landmark templates and the one- and two-threshold
// matching rules (eqs. 1-5 of Malichev, Lobov and Yakhno 2026).
#ifndef RATSLAM_CORE_LOCAL_VIEW_H_
#define RATSLAM_CORE_LOCAL_VIEW_H_

#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "core/options.h"

namespace ratslam {

inline constexpr uint32_t kNoId = std::numeric_limits<uint32_t>::max();

class ScanPool;

// The sum of a template's compared cells ranges over [lo, hi] across the shifts tried.
// Kept with every template: |view sum - template sum| is an exact lower bound of the sum of
// absolute differences, so templates can be skipped without changing any decision.
struct RegionSumBounds {
  uint32_t lo = 0;
  uint32_t hi = 0;
};

// Templates of one map, stored flat: template i's cells are cells()[i * cell_count() ...].
//
// Thread safety: const methods may run concurrently; Add must not overlap any other call.
class TemplateStore {
 public:
  explicit TemplateStore(int cell_count);

  int cell_count() const { return cell_count_; }
  uint32_t size() const { return static_cast<uint32_t>(bounds_.size()); }

  std::span<const uint8_t> cells(uint32_t id) const {
    return {cells_.data() + static_cast<size_t>(id) * cell_count_, static_cast<size_t>(cell_count_)};
  }
  // All templates, back to back, followed by at least kScanPadding readable bytes.
  const uint8_t* data() const { return cells_.data(); }
  const RegionSumBounds* bounds_data() const { return bounds_.data(); }
  const RegionSumBounds& bounds(uint32_t id) const { return bounds_[id]; }

  // Appends a template (cells.size() must be cell_count()) and returns its id.
  uint32_t Add(std::span<const uint8_t> cells, RegionSumBounds bounds);

  // Makes room for `count` templates in all (loading a map of known size).
  void Reserve(uint32_t count);

  // Bytes held by template cells and their bounds.
  size_t bytes() const { return cells_.size() + bounds_.size() * sizeof(RegionSumBounds); }

 private:
  int cell_count_;
  std::vector<uint8_t> cells_;
  std::vector<RegionSumBounds> bounds_;
};

enum class LandmarkKind {
  kNone,     // no landmark is active for this frame (two-threshold gap, or no image)
  kMatched,  // an existing template was recognised
  kCreated,  // a new template was stored
};

const char* LandmarkKindName(LandmarkKind kind);

// What the local view cells made of one frame.
struct LandmarkEvent {
  LandmarkKind kind = LandmarkKind::kNone;
  // The matched or created template. For kNone: the nearest template when one lies below
  // the creation threshold (two-threshold gap), else kNoId.
  uint32_t id = kNoId;
  // d(b), the mean absolute difference to the nearest template (eq. 1), whenever it lies
  // below the creation threshold; +infinity when no template is that close (the search
  // stops counting a template once it is certainly beyond the threshold).
  double distance = std::numeric_limits<double>::infinity();
  // Panoramic views: heading of the view relative to the matched template, radians in
  // (-pi, pi]. Zero otherwise (a forward camera has no calibrated angle per column).
  double relative_rad = 0;
  // The best horizontal offset in template columns (non-panoramic: -shift..+shift;
  // panoramic: 0..template_x_size-1). Zero for created templates.
  int shift = 0;
};

// The thresholds in force for a decision (eq. 5): d <= recognize matches, d >= create
// creates a template, nothing happens in between. recognize == create is exactly eq. 3
// with s_th = recognize.
struct Thresholds {
  double recognize = 0;  // s_m (s_th)
  double create = 0;     // s_c (s_th)
};

// What `options` fix: s_th twice (eq. 3), or s_m and s_c (eq. 5); with adaptive
// thresholds, where a new map starts. `options` must be valid.
Thresholds ConfiguredThresholds(const LocalViewOptions& options);

// Thresholds with what they mean for one matcher's search (LocalViewMatcher::Rule).
struct MatchRule {
  Thresholds thresholds;
  // The largest SAD whose distance is relevant: matched (d <= s_m) or in the gap
  // (d < s_c). -1 when no distance is.
  int64_t limit_sad = -1;
};

// The nearest template found by a search, if any lies below the creation threshold.
struct BestMatch {
  bool found = false;
  uint32_t id = kNoId;
  uint32_t sad = 0;      // sum of absolute level differences over the compared cells
  int offset_index = 0;  // index into LocalViewMatcher::offsets()
};

// Compares views with templates and applies the threshold rules, under the thresholds the
// options fix or under thresholds given with each call (adaptive maps).
//
// The distance of a view p to template j is d = SAD / (255 s), the mean absolute
// difference of intensities over the s compared cells, minimised over the horizontal
// offsets tried. Non-panoramic: the view's central template_x_size - 2 * vt_shift_match
// columns against template columns [o, o + that width) for o = 0, step, ... <= 2 shift.
// Panoramic: all columns, the template rotated by o = 0, step, ... < template_x_size.
// Ties go to the lower template id (the chronologically first cluster, as the paper
// describes), then the lower offset.
//
// Thread safety: immutable after construction; const methods may run concurrently.
class LocalViewMatcher {
 public:
  // `options` must be valid (ValidateOptions).
  explicit LocalViewMatcher(const LocalViewOptions& options);

  int cell_count() const { return x_size_ * y_size_; }
  // s in eq. 1: the number of cells compared at every offset.
  int compared_cells() const { return compared_columns_ * y_size_; }
  const std::vector<int>& offsets() const { return offsets_; }

  // d for a given sum of absolute differences.
  double Distance(uint32_t sad) const { return static_cast<double>(sad) / denominator_; }

  // Bounds kept with a template (see RegionSumBounds).
  RegionSumBounds Bounds(std::span<const uint8_t> cells) const;

  // The thresholds the options fix (ConfiguredThresholds: for adaptive options, only where a
  // map starts), with their search limit. The overloads of FindBest and Decide without a
  // rule use it; a map's own thresholds are Map::thresholds().
  const MatchRule& configured_rule() const { return configured_rule_; }
  // `thresholds` (s_m <= s_c, both in [0, 1]) with their search limit.
  MatchRule Rule(const Thresholds& thresholds) const;

  // The nearest template among those whose distance could change the decision under
  // `rule`. Exhaustive over `store` but exact-pruned: the region-sum bound and an early
  // exit once a partial sum exceeds the best so far or the creation threshold.
  // With `pool`, the templates are searched by its threads (the same result).
  BestMatch FindBest(const TemplateStore& store, std::span<const uint8_t> view, const MatchRule& rule,
                     ScanPool* pool = nullptr) const;
  BestMatch FindBest(const TemplateStore& store, std::span<const uint8_t> view, ScanPool* pool = nullptr) const {
    return FindBest(store, view, configured_rule_, pool);
  }

  // The same, over every template but those in `excluded` (ids ascending), on the calling
  // thread (one-image recognition, not the per-frame search).
  BestMatch FindBestExcept(const TemplateStore& store, std::span<const uint8_t> view, const MatchRule& rule,
                           std::span<const uint32_t> excluded) const;

  // The distance of `view` to template `id` of `store`, exactly (no pruning).
  double DistanceTo(const TemplateStore& store, uint32_t id, std::span<const uint8_t> view) const;

  // The SAD of `view` against one template, minimised over the offsets tried: exact when
  // it is at most `cutoff`, otherwise some value above `cutoff` (the search stopped).
  int64_t MinSad(std::span<const uint8_t> view, std::span<const uint8_t> tmpl, int64_t cutoff) const;

  // Sum of a view's compared cells: |this - a template's bound| is a lower bound of their
  // SAD (see RegionSumBounds).
  int64_t ViewRegionSum(std::span<const uint8_t> view) const;

  // Applies eq. 3 or eq. 5 to a search made under the same rule. `next_id` is the id a
  // created template would get; with `may_create` false (localisation) a frame that would
  // create a template yields kNone instead.
  LandmarkEvent Decide(const BestMatch& best, const MatchRule& rule, uint32_t next_id, bool may_create) const;
  LandmarkEvent Decide(const BestMatch& best, uint32_t next_id, bool may_create) const {
    return Decide(best, configured_rule_, next_id, may_create);
  }

 private:
  // Sum of absolute differences at one offset; stops early and returns a value above
  // `cutoff` once the partial sum exceeds it.
  int64_t SadAt(const uint8_t* view, const uint8_t* tmpl, int offset, int64_t cutoff) const;

  int x_size_;
  int y_size_;
  bool panoramic_;
  int shift_;
  int compared_columns_;
  std::vector<int> offsets_;
  double denominator_;  // 255 * compared cells
  MatchRule configured_rule_;
};

}  // namespace ratslam

#endif  // RATSLAM_CORE_LOCAL_VIEW_H_
