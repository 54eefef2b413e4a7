// Sequence recognition over the place index: a session's last frames, matched as one
// sequence against every run of places, SeqSLAM's way (Milford and Wyeth 2012), with what
// RatSLAM adds: odometry says how far back along a run each earlier frame should have
// been, so speed changes and stops need no search over velocities.
//
// Per frame: the frame's distances to every place, contrast-enhanced along each run
// (standardised against the places within contrast_radius) plus global_weight times the
// same standardised over the whole map. Per end place: the
// mean over the history of each frame's value at the places its odometry puts it between
// (the nearer two when it falls between places; the one when it falls on one). The best
// end place is compared with the best outside its neighbourhood along the map (the places
// of its run within `neighbourhood`, and the places of experiences linked to theirs):
// confidence = (rival - best) / (rival - ideal + 0.25), the ideal being what a sequence
// would score that met every frame's best place.
#ifndef RATSLAM_CORE_PLACE_SEQUENCE_H_
#define RATSLAM_CORE_PLACE_SEQUENCE_H_

#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <span>
#include <vector>

#include "core/experience_map.h"
#include "core/options.h"
#include "core/place_index.h"

namespace ratslam {

// A session's recent frames, as the matcher needs them: each frame's enhanced distances
// to the places the map had then, and the odometry the session had travelled. A ring of
// sequence_length frames; its buffers are reused, so a running session allocates only
// when the map grows.
struct PlaceHistory {
  struct Frame {
    std::vector<float> values;  // by place id, for places [0, values.size())
    float missing = 0;          // what a place added since counts as (the frame's mean)
    float lowest = 0;           // the frame's best value
    double travelled = 0;
  };
  std::vector<Frame> frames;  // ring
  size_t newest = 0;          // index of the newest frame in `frames`
  size_t count = 0;           // frames held, at most frames.size()
  double travelled = 0;       // odometry since the session began, metres
  // Mapping: the place the last frame recognised, on how many frames in a row the
  // recognised places followed each other along one run (what a closure needs), and on how
  // many they stayed next to each other along the map, in whichever runs (what a session
  // needs to know it drives a route the index holds: places_where_recognised).
  uint32_t recognised = kNoId;
  uint32_t streak = 0;
  uint32_t route_streak = 0;

  void Clear() {
    count = 0;
    travelled = 0;
    recognised = kNoId;
    streak = 0;
    route_streak = 0;
  }
  // Metres of odometry from the oldest of the last `length` frames held to the newest.
  double Span(size_t length) const;
};

// Places a match may not end at: those of `run` and of `earlier_runs` (ascending) laid
// beyond `after_distance` along them (a mapping session's own recent places, which its
// history would recognise trivially; a session's runs share its odometer, so only its
// last few runs can hold places that recent).
struct PlaceExclusion {
  uint32_t run = kNoId;
  std::span<const uint32_t> earlier_runs;
  double after_distance = std::numeric_limits<double>::infinity();
};

enum class PlaceStatus {
  kLost,       // no place stands out
  kTentative,  // one does, not yet enough to move the session there
  kLocalised,  // the session is at `place`
};

const char* PlaceStatusName(PlaceStatus status);

struct PlaceMatch {
  PlaceStatus status = PlaceStatus::kLost;
  uint32_t place = kNoId;  // the best sequence's end; kNoId with an empty index
  double confidence = 0;   // in [0, 1]
  double score = std::numeric_limits<double>::infinity();
  double rival_score = std::numeric_limits<double>::infinity();
  uint32_t rival = kNoId;
  double typical_score = 0;    // the mean over every end place
  double score_deviation = 0;  // and their standard deviation
  double ideal_score = 0;      // what a sequence scores that meets every frame's best place
  uint32_t frames = 0;         // of history in the sequence
};

// Thread safety: not thread-safe (scratch buffers); one per engine.
class PlaceSequenceMatcher {
 public:
  // `options` must be valid (ValidateOptions).
  explicit PlaceSequenceMatcher(const PlaceRecognitionOptions& options);

  const PlaceRecognitionOptions& options() const { return options_; }

  // Appends a frame whose descriptor is `descriptor` to `history`, after `moved` metres of
  // odometry since the previous one.
  void Observe(const PlaceIndex& index, std::span<const uint8_t> descriptor, double moved, PlaceHistory& history);

  // The best sequence of the history's last frames (at most sequence_length) against the
  // index. kLocalised at localised_confidence with localised_frames of history or more,
  // kTentative at half of it (or with less history), else kLost.
  // Places `exclusion` names are neither the best nor its rival, and have no score.
  void Match(const PlaceIndex& index, const ExperienceGraph& graph, const PlaceHistory& history, PlaceMatch* match,
             const PlaceExclusion& exclusion = {});

  // The score of every place as the last Match left it (infinity where no sequence ends),
  // for evaluation.
  std::span<const float> scores() const { return scores_; }

 private:
  PlaceRecognitionOptions options_;
  std::vector<float> raw_, scores_;
  std::vector<double> prefix_, prefix2_;
  std::vector<uint8_t> excluded_experiences_;
};

// The best `count` places by `scores` (lower first; PlaceSequenceMatcher::scores), each
// outside the neighbourhood along its run (`neighbourhood` places either side) of every
// one before it: distinct answers, not one place counted again and again.
std::vector<uint32_t> RankPlaces(const PlaceIndex& index, std::span<const float> scores, int neighbourhood,
                                 size_t count);

}  // namespace ratslam

#endif  // RATSLAM_CORE_PLACE_SEQUENCE_H_
