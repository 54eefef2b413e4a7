#include "core/place_sequence.h"

#include <algorithm>
#include <cmath>

namespace ratslam {

const char* PlaceStatusName(PlaceStatus status) {
  switch (status) {
    case PlaceStatus::kLost:
      return "lost";
    case PlaceStatus::kTentative:
      return "tentative";
    case PlaceStatus::kLocalised:
      return "localised";
  }
  return "?";
}

namespace {

// Deviations below this (in the descriptors' 0-255 units) are noise, not contrast.
constexpr double kMinDeviation = 1.0;

}  // namespace

double PlaceHistory::Span(size_t length) const {
  const size_t held = std::min(length, count);
  if (held == 0) return 0;
  const size_t ring = frames.size();
  return frames[newest].travelled - frames[(newest + ring - (held - 1)) % ring].travelled;
}

PlaceSequenceMatcher::PlaceSequenceMatcher(const PlaceRecognitionOptions& options) : options_(options) {}

void PlaceSequenceMatcher::Observe(const PlaceIndex& index, std::span<const uint8_t> descriptor, double moved,
                                   PlaceHistory& history) {
  const size_t length = static_cast<size_t>(options_.sequence_length());
  if (history.frames.size() != length) {
    history.frames.resize(length);
    history.count = 0;
  }
  history.travelled += moved;
  history.newest = history.count == 0 ? 0 : (history.newest + 1) % length;
  history.count = std::min(history.count + 1, length);
  PlaceHistory::Frame& frame = history.frames[history.newest];
  frame.travelled = history.travelled;
  const uint32_t n = index.size();
  frame.values.resize(n);
  frame.missing = frame.lowest = 0;
  if (n == 0) return;
  raw_.resize(n);
  index.Distances(descriptor, raw_);

  double sum = 0, sum2 = 0;
  for (float v : raw_) {
    sum += v;
    sum2 += static_cast<double>(v) * v;
  }
  const double mean = sum / n;
  const double deviation = std::max(std::sqrt(std::max(0.0, sum2 / n - mean * mean)), kMinDeviation);
  const double global_weight = options_.global_weight();
  const int radius = options_.contrast_radius();
  std::span<float> values(frame.values);
  if (radius == 0) {
    for (uint32_t i = 0; i < n; ++i) values[i] = static_cast<float>((1 + global_weight) * (raw_[i] - mean) / deviation);
  } else {
    // Local contrast along each run: prefix sums over the run's order give every window's
    // mean and deviation in one pass.
    for (uint32_t r = 0; r < index.run_count(); ++r) {
      const std::span<const uint32_t> run = index.run(r);
      const size_t m = run.size();
      prefix_.assign(m + 1, 0.0);
      prefix2_.assign(m + 1, 0.0);
      for (size_t j = 0; j < m; ++j) {
        const double v = raw_[run[j]];
        prefix_[j + 1] = prefix_[j] + v;
        prefix2_[j + 1] = prefix2_[j] + v * v;
      }
      for (size_t j = 0; j < m; ++j) {
        const size_t lo = j >= static_cast<size_t>(radius) ? j - radius : 0;
        const size_t hi = std::min(m, j + radius + 1);
        const double k = static_cast<double>(hi - lo);
        const double local_mean = (prefix_[hi] - prefix_[lo]) / k;
        const double local_var = (prefix2_[hi] - prefix2_[lo]) / k - local_mean * local_mean;
        const double local_deviation = std::max(std::sqrt(std::max(0.0, local_var)), kMinDeviation);
        const double v = raw_[run[j]];
        values[run[j]] =
            static_cast<float>((v - local_mean) / local_deviation + global_weight * (v - mean) / deviation);
      }
    }
  }
  double value_sum = 0;
  for (float v : values) value_sum += v;
  frame.missing = static_cast<float>(value_sum / n);
  frame.lowest = *std::min_element(values.begin(), values.end());
}

void PlaceSequenceMatcher::Match(const PlaceIndex& index, const ExperienceGraph& graph, const PlaceHistory& history,
                                 PlaceMatch* match, const PlaceExclusion& exclusion) {
  *match = PlaceMatch{};
  const uint32_t n = index.size();
  scores_.assign(n, std::numeric_limits<float>::infinity());
  if (n == 0 || history.count == 0) return;
  const size_t length = std::min(history.count, static_cast<size_t>(options_.sequence_length()));
  const size_t ring = history.frames.size();
  const PlaceHistory::Frame& newest = history.frames[history.newest];
  std::fill(scores_.begin(), scores_.end(), 0.0f);

  double ideal = 0;
  for (size_t k = 0; k < length; ++k) ideal += history.frames[(history.newest + ring - k) % ring].lowest;
  match->ideal_score = ideal / static_cast<double>(length);
  for (uint32_t r = 0; r < index.run_count(); ++r) {
    const std::span<const uint32_t> run = index.run(r);
    const size_t m = run.size();
    for (size_t k = 0; k < length; ++k) {
      const PlaceHistory::Frame& frame = history.frames[(history.newest + ring - k) % ring];
      const double back = newest.travelled - frame.travelled;
      auto value = [&](uint32_t place) { return place < frame.values.size() ? frame.values[place] : frame.missing; };
      // The frame was `back` metres before the end place: between run places lo and lo + 1.
      size_t lo = 0;
      for (size_t j = 0; j < m; ++j) {
        const double at = index.place(run[j]).distance - back;
        if (index.place(run[0]).distance > at) {
          scores_[run[j]] += frame.missing;  // before the run began
          continue;
        }
        while (lo + 1 < m && index.place(run[lo + 1]).distance <= at) ++lo;
        float v = value(run[lo]);
        // Between two places (unless it falls on one): the better of the two.
        if (lo + 1 < m && at > index.place(run[lo]).distance) v = std::min(v, value(run[lo + 1]));
        scores_[run[j]] += v;
      }
    }
  }
  const float scale = 1.0f / static_cast<float>(length);
  for (float& s : scores_) s *= scale;
  // Returns whether the run's first place is recent too, so that the run before it may be.
  auto exclude_recent = [&](uint32_t excluded) {
    if (excluded >= index.run_count()) return true;
    const std::span<const uint32_t> run = index.run(excluded);
    size_t j = run.size();
    for (; j > 0 && index.place(run[j - 1]).distance > exclusion.after_distance; --j) {
      scores_[run[j - 1]] = std::numeric_limits<float>::infinity();
    }
    return j == 0;
  };
  // Runs the index does not hold (yet) have no places to exclude.
  const std::span<const uint32_t> earlier = exclusion.earlier_runs.first(static_cast<size_t>(
      std::lower_bound(exclusion.earlier_runs.begin(), exclusion.earlier_runs.end(), index.run_count()) -
      exclusion.earlier_runs.begin()));
  bool reaches_back = exclude_recent(exclusion.run);
  for (size_t r = earlier.size(); reaches_back && r > 0; --r) reaches_back = exclude_recent(earlier[r - 1]);

  const uint32_t best = static_cast<uint32_t>(std::min_element(scores_.begin(), scores_.end()) - scores_.begin());
  // The best's neighbourhood along the map: the places of its run near it, and every place
  // of an experience they were at or that is linked to one.
  const Place& at = index.place(best);
  const std::span<const uint32_t> run = index.run(at.run);
  const int64_t nb = options_.neighbourhood();
  const int64_t rank = index.rank(best);
  const size_t first = static_cast<size_t>(std::max<int64_t>(0, rank - nb));
  const size_t last = static_cast<size_t>(std::min<int64_t>(static_cast<int64_t>(run.size()) - 1, rank + nb));
  excluded_experiences_.assign(graph.size(), 0);
  auto exclude = [&](uint32_t e) {
    if (e < excluded_experiences_.size()) excluded_experiences_[e] = 1;
  };
  for (size_t j = first; j <= last; ++j) {
    const uint32_t e = index.place(run[j]).experience;
    if (e >= graph.size()) continue;
    exclude(e);
    for (const std::vector<uint32_t>* links : {&graph.experience(e).links_from, &graph.experience(e).links_to}) {
      for (uint32_t l : *links) {
        const Link& link = graph.links()[l];
        exclude(link.from == e ? link.to : link.from);
      }
    }
  }
  float rival_score = std::numeric_limits<float>::infinity();
  uint32_t rival = kNoId;
  for (uint32_t p = 0; p < n; ++p) {
    const Place& place = index.place(p);
    if (place.run == at.run && static_cast<size_t>(index.rank(p)) >= first && index.rank(p) <= last) continue;
    if (place.experience < excluded_experiences_.size() && excluded_experiences_[place.experience]) continue;
    if (scores_[p] < rival_score) {
      rival_score = scores_[p];
      rival = p;
    }
  }
  match->place = best;
  match->score = scores_[best];
  match->rival = rival;
  match->rival_score = rival_score;
  match->frames = static_cast<uint32_t>(length);
  // How far the rival is behind the best, as a share of how far it is from a sequence that
  // met every frame's best place; the softening (in the values' standardised units) keeps
  // one frame, whose best is always that ideal, from being certain of everything.
  constexpr double kSoftening = 0.25;
  double typical = 0, typical2 = 0;
  uint32_t scored = 0;
  for (float v : scores_) {
    if (!std::isfinite(v)) continue;
    typical += v;
    typical2 += static_cast<double>(v) * v;
    ++scored;
  }
  if (scored == 0) {  // every place excluded: nothing to recognise
    *match = PlaceMatch{};
    match->frames = static_cast<uint32_t>(length);
    return;
  }
  match->typical_score = typical / scored;
  match->score_deviation = std::sqrt(std::max(0.0, typical2 / scored - match->typical_score * match->typical_score));
  // With nothing outside the neighbourhood (a short map, or one whose experiences are all
  // linked to the best's), the map's typical place stands in for the rival, and the answer
  // is at most tentative: being the only candidate is no evidence of being the right one.
  const double against = rival == kNoId ? match->typical_score : rival_score;
  match->confidence = std::clamp((against - match->score) / (against - match->ideal_score + kSoftening), 0.0, 1.0);
  // One image, or the first frames of a session, are never enough to be sure of: they
  // are right far less often than their confidence says (docs/localisation.md).
  const double needed = options_.localised_confidence();
  const bool enough = length >= static_cast<size_t>(options_.localised_frames()) && rival != kNoId;
  match->status = match->confidence >= needed && enough ? PlaceStatus::kLocalised
                  : match->confidence >= needed / 2     ? PlaceStatus::kTentative
                                                        : PlaceStatus::kLost;
}

std::vector<uint32_t> RankPlaces(const PlaceIndex& index, std::span<const float> scores, int neighbourhood,
                                 size_t count) {
  std::vector<uint32_t> ranked;
  if (count == 0) return ranked;
  const uint32_t n = std::min<uint32_t>(index.size(), static_cast<uint32_t>(scores.size()));
  // Best first, then the first `count` that are not near one taken before: one sort and a
  // pass, not a pass over the map per answer.
  std::vector<uint32_t> order;
  order.reserve(n);
  for (uint32_t p = 0; p < n; ++p) {
    if (std::isfinite(scores[p])) order.push_back(p);
  }
  std::sort(order.begin(), order.end(),
            [&](uint32_t a, uint32_t b) { return scores[a] < scores[b] || (scores[a] == scores[b] && a < b); });
  for (uint32_t p : order) {
    const bool near_one = std::any_of(ranked.begin(), ranked.end(), [&](uint32_t r) {
      return index.place(r).run == index.place(p).run &&
             std::abs(static_cast<int64_t>(index.rank(r)) - static_cast<int64_t>(index.rank(p))) <= neighbourhood;
    });
    if (near_one) continue;
    ranked.push_back(p);
    if (ranked.size() == count) break;
  }
  return ranked;
}

}  // namespace ratslam
