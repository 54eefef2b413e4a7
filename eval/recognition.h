// How well a map tells a robot where it is: the frames of the route it was built from,
// recognised one image at a time (Engine::Recognize, the server's Localize), and a revisit
// of the same places, one image at a time and as a mapping stream. Frame i of the revisit
// must show the place of frame i of the route, as Nordland's seasons do.
#ifndef RATSLAM_EVAL_RECOGNITION_H_
#define RATSLAM_EVAL_RECOGNITION_H_

#include <cstddef>
#include <string>

#include "absl/status/statusor.h"
#include "core/engine.h"
#include "dataset/dataset.h"

namespace ratslam::eval {

// One image at a time: how many frames got each answer, and how many of the found ones
// named a landmark the route had at that place (a landmark of one of its frames within
// `tolerance` frames).
struct RecognitionShares {
  size_t frames = 0;
  size_t found = 0, ambiguous = 0, not_found = 0;
  size_t found_right = 0;
  size_t ambiguous_right = 0;  // ambiguous, though the nearest landmark was a right one
};

struct RecognitionReport {
  size_t landmarks = 0;   // of the route's map
  Thresholds thresholds;  // the route's map's at its end
  bool adaptive_thresholds = false;
  RecognitionShares own_route;  // the route's frames against its final map
  bool has_revisit = false;
  RecognitionShares revisit;  // the revisit's frames against the route's map
  // The revisit mapped on as a second session: its frames matched (eq. 5) to a landmark
  // of the route, and how many of those to a right one.
  size_t revisit_frames = 0, revisit_matched_to_route = 0, revisit_matched_right = 0;
};

// Maps `route` with `options` (its own odometry, as CacheFrames gives it), then measures.
// `revisit` may be null.
absl::StatusOr<RecognitionReport> MeasureRecognition(const RatSlamOptions& options, dataset::Dataset& route,
                                                     dataset::Dataset* revisit, const RecognitionOptions& recognition,
                                                     int tolerance, bool progress);

// The report as one JSON object.
std::string RecognitionJson(const RecognitionReport& report);

}  // namespace ratslam::eval

#endif  // RATSLAM_EVAL_RECOGNITION_H_
