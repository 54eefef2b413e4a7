#include "core/local_view.h"

#include <algorithm>
#include <cstdlib>

#include "core/angles.h"
#include "core/sad_scan.h"
#include "core/scan_pool.h"

namespace ratslam {

// The cells are kept followed by kScanPadding zero bytes, so that the vectorised scan may
// load whole vectors at the end of the last template.
TemplateStore::TemplateStore(int cell_count) : cell_count_(cell_count), cells_(kScanPadding, 0) {}

uint32_t TemplateStore::Add(std::span<const uint8_t> cells, RegionSumBounds bounds) {
  cells_.insert(cells_.end() - kScanPadding, cells.begin(), cells.end());
  bounds_.push_back(bounds);
  return size() - 1;
}

void TemplateStore::Reserve(uint32_t count) {
  cells_.reserve(static_cast<size_t>(count) * static_cast<size_t>(cell_count_) + kScanPadding);
  bounds_.reserve(count);
}

const char* LandmarkKindName(LandmarkKind kind) {
  switch (kind) {
    case LandmarkKind::kNone:
      return "none";
    case LandmarkKind::kMatched:
      return "matched";
    case LandmarkKind::kCreated:
      return "created";
  }
  return "?";
}

Thresholds ConfiguredThresholds(const LocalViewOptions& options) {
  if (UsesAdaptiveThresholds(options)) {
    return {.recognize = options.vt_adaptive().initial_recognize_threshold(),
            .create = options.vt_adaptive().initial_create_threshold()};
  }
  if (options.has_vt_create_threshold()) {
    return {.recognize = options.vt_recognize_threshold(), .create = options.vt_create_threshold()};
  }
  return {.recognize = options.vt_match_threshold(), .create = options.vt_match_threshold()};
}

LocalViewMatcher::LocalViewMatcher(const LocalViewOptions& options)
    : x_size_(options.template_x_size()),
      y_size_(options.template_y_size()),
      panoramic_(options.vt_panoramic()),
      shift_(options.vt_panoramic() ? 0 : options.vt_shift_match()),
      compared_columns_(options.vt_panoramic() ? x_size_ : x_size_ - 2 * shift_),
      denominator_(255.0 * compared_columns_ * y_size_) {
  const int last = panoramic_ ? x_size_ - 1 : 2 * shift_;
  for (int o = 0; o <= last; o += options.vt_step_match()) offsets_.push_back(o);
  configured_rule_ = Rule(ConfiguredThresholds(options));
}

MatchRule LocalViewMatcher::Rule(const Thresholds& thresholds) const {
  // A distance is relevant when it matches or lies in the gap. Relevance is monotone in
  // the SAD; find its largest relevant value with the very comparisons Decide uses, so
  // that pruning and deciding can never disagree at a boundary.
  auto relevant = [&](int64_t sad) {
    const double d = Distance(static_cast<uint32_t>(sad));
    return d <= thresholds.recognize || d < thresholds.create;
  };
  const int64_t max_sad = 255 * int64_t{compared_columns_} * y_size_;
  const double threshold = std::max(thresholds.recognize, thresholds.create);
  int64_t s = std::clamp<int64_t>(static_cast<int64_t>(threshold * denominator_), 0, max_sad);
  while (s >= 0 && !relevant(s)) --s;
  while (s < max_sad && relevant(s + 1)) ++s;
  return {thresholds, s};
}

RegionSumBounds LocalViewMatcher::Bounds(std::span<const uint8_t> cells) const {
  if (panoramic_) {
    uint32_t total = 0;
    for (uint8_t c : cells) total += c;
    return {total, total};
  }
  RegionSumBounds bounds{std::numeric_limits<uint32_t>::max(), 0};
  for (int o : offsets_) {
    uint32_t sum = 0;
    for (int y = 0; y < y_size_; ++y) {
      const uint8_t* row = cells.data() + static_cast<size_t>(y) * x_size_ + o;
      for (int x = 0; x < compared_columns_; ++x) sum += row[x];
    }
    bounds.lo = std::min(bounds.lo, sum);
    bounds.hi = std::max(bounds.hi, sum);
  }
  return bounds;
}

int64_t LocalViewMatcher::ViewRegionSum(std::span<const uint8_t> view) const {
  int64_t sum = 0;
  for (int y = 0; y < y_size_; ++y) {
    const uint8_t* row = view.data() + static_cast<size_t>(y) * x_size_ + shift_;
    for (int x = 0; x < compared_columns_; ++x) sum += row[x];
  }
  return sum;
}

int64_t LocalViewMatcher::SadAt(const uint8_t* view, const uint8_t* tmpl, int offset, int64_t cutoff) const {
  int64_t sad = 0;
  for (int y = 0; y < y_size_; ++y) {
    const uint8_t* v = view + static_cast<size_t>(y) * x_size_;
    const uint8_t* t = tmpl + static_cast<size_t>(y) * x_size_;
    int32_t row = 0;
    if (panoramic_) {
      // View column c against template column (c + offset) mod width.
      const int split = x_size_ - offset;
      for (int x = 0; x < split; ++x) row += std::abs(v[x] - t[x + offset]);
      for (int x = split; x < x_size_; ++x) row += std::abs(v[x] - t[x - split]);
    } else {
      v += shift_;
      t += offset;
      for (int x = 0; x < compared_columns_; ++x) row += std::abs(v[x] - t[x]);
    }
    sad += row;
    if (sad > cutoff) return sad;
  }
  return sad;
}

int64_t LocalViewMatcher::MinSad(std::span<const uint8_t> view, std::span<const uint8_t> tmpl, int64_t cutoff) const {
  int64_t best = std::numeric_limits<int64_t>::max();
  for (int offset : offsets_) {
    const int64_t sad = SadAt(view.data(), tmpl.data(), offset, std::min(cutoff, best - 1));
    best = std::min(best, sad);
  }
  return best;
}

double LocalViewMatcher::DistanceTo(const TemplateStore& store, uint32_t id, std::span<const uint8_t> view) const {
  return Distance(static_cast<uint32_t>(MinSad(view, store.cells(id), std::numeric_limits<int64_t>::max())));
}

BestMatch LocalViewMatcher::FindBest(const TemplateStore& store, std::span<const uint8_t> view, const MatchRule& rule,
                                     ScanPool* pool) const {
  // A template becomes the best only with SAD <= cutoff: relevant at all, and strictly
  // better than the best so far (ties keep the earlier template and offset).
  const int64_t cutoff = rule.limit_sad;
  if (cutoff < 0) return BestMatch{};
  const int64_t view_sum = ViewRegionSum(view);
  const uint32_t n = store.size();
  // The vectorised scan loads whole vectors: give the view the padding it may read.
  thread_local std::vector<uint8_t> padded;
  padded.assign(view.begin(), view.end());
  padded.resize(view.size() + kScanPadding, 0);
  const ScanGeometry geometry{x_size_,         y_size_,         shift_,    compared_columns_,
                              offsets_.data(), offsets_.size(), panoramic_};
  if (pool != nullptr)
    return pool->Scan(geometry, store.data(), store.bounds_data(), n, padded.data(), view_sum, cutoff);
  return ScanTemplates(geometry, store.data(), store.bounds_data(), n, padded.data(), view_sum, cutoff);
}

BestMatch LocalViewMatcher::FindBestExcept(const TemplateStore& store, std::span<const uint8_t> view,
                                           const MatchRule& rule, std::span<const uint32_t> excluded) const {
  if (rule.limit_sad < 0) return BestMatch{};
  const int64_t view_sum = ViewRegionSum(view);
  thread_local std::vector<uint8_t> padded;
  padded.assign(view.begin(), view.end());
  padded.resize(view.size() + kScanPadding, 0);
  const ScanGeometry geometry{x_size_,         y_size_,         shift_,    compared_columns_,
                              offsets_.data(), offsets_.size(), panoramic_};
  const size_t cells = static_cast<size_t>(store.cell_count());
  BestMatch best;
  uint32_t begin = 0;
  // The ranges between excluded ids, in id order: a later range wins only by a smaller SAD,
  // so ties still go to the lower id.
  auto scan = [&](uint32_t end) {
    if (end <= begin) return;
    const int64_t cutoff = best.found ? int64_t{best.sad} - 1 : rule.limit_sad;
    if (cutoff < 0) return;
    BestMatch found = ScanTemplates(geometry, store.data() + begin * cells, store.bounds_data() + begin, end - begin,
                                    padded.data(), view_sum, cutoff);
    if (found.found) {
      found.id += begin;
      best = found;
    }
  };
  for (uint32_t id : excluded) {
    if (id >= store.size()) break;
    scan(id);
    begin = std::max(begin, id + 1);
  }
  scan(store.size());
  return best;
}

LandmarkEvent LocalViewMatcher::Decide(const BestMatch& best, const MatchRule& rule, uint32_t next_id,
                                       bool may_create) const {
  LandmarkEvent event;
  if (best.found) {
    const int offset = offsets_[static_cast<size_t>(best.offset_index)];
    event.id = best.id;
    event.distance = Distance(best.sad);
    event.shift = panoramic_ ? offset : offset - shift_;
    event.relative_rad = panoramic_ ? WrapToPi(kTwoPi * offset / x_size_) : 0.0;
    // Found means relevant: either matched, or in the two-threshold gap.
    event.kind = event.distance <= rule.thresholds.recognize ? LandmarkKind::kMatched : LandmarkKind::kNone;
    return event;
  }
  if (may_create) {
    event.kind = LandmarkKind::kCreated;
    event.id = next_id;
  }
  return event;
}

}  // namespace ratslam
