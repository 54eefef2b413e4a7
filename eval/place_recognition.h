// Place recognition as the field reports it: a route is mapped, then a second drive is
// localised against it frame by frame (a localisation session, as the server runs one),
// and each frame's answer is scored against ground truth. Precision-recall curves over
// the answers' confidence, for each sequence length asked for: recall@1, recall at 99%
// and 100% precision, the area under the curve; and the stream as a session reports it
// (the frames it called localised, and how many of those were right).
#ifndef RATSLAM_EVAL_PLACE_RECOGNITION_H_
#define RATSLAM_EVAL_PLACE_RECOGNITION_H_

#include <cstddef>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "core/options.h"
#include "dataset/dataset.h"

namespace ratslam::eval {

// One scored query frame.
struct PlaceAnswer {
  size_t frame = 0;  // of the queries
  uint32_t place = 0;
  double confidence = 0, score = 0, rival_score = 0, typical_score = 0, ideal_score = 0, score_deviation = 0;
  bool localised = false, right = false;
};

struct PlaceCurve {
  int sequence_length = 0;
  // Frames scored: every query frame from the one that completes the first sequence on.
  size_t queries = 0;
  size_t right = 0;  // best place right, whatever its confidence (recall@1 = right / queries)
  double recall_at_1 = 0;
  double recall_at_99 = 0;       // the most recall any confidence threshold gives at >= 99% precision
  double recall_at_100 = 0;      // ... at 100%
  double average_precision = 0;  // the area under the precision-recall curve
  // The session's own verdicts: frames it reported localised, and the right ones.
  size_t localised = 0, localised_right = 0;
  // The curve itself, (recall, precision), at most a few hundred points.
  std::vector<std::pair<double, double>> curve;
  std::vector<PlaceAnswer> answers;
};

struct PlaceRecognitionReport {
  size_t landmarks = 0, experiences = 0, places = 0;
  size_t place_bytes = 0;  // the place index in memory
  double tolerance = 0;
  std::vector<PlaceCurve> curves;
};

struct PlaceMeasureOptions {
  std::vector<int> lengths = {1, 5, 10, 20};  // sequence lengths to measure
  // Metres (frames for Nordland, whose truth is the frame number) within which the place
  // named is right.
  double tolerance = 3;
  // Localise on the places Map::RebuildPlaces lays from the mapped graph (what
  // `ratslam-map rebuild-places` gives a map mapped before places existed) instead of the
  // places the mapping run laid.
  bool rebuilt_places = false;
  bool progress = false;  // on stderr
};

// Maps `route` with `options`, then localises `queries` once per sequence length
// (place_recognition.sequence_length overridden). A query frame's answer is right when the
// mapping frame that laid the place it names (a rebuilt place: that created its
// experience) was within the tolerance of it by ground truth. Both datasets need ground
// truth.
absl::StatusOr<PlaceRecognitionReport> MeasurePlaceRecognition(const RatSlamOptions& options, dataset::Dataset& route,
                                                               dataset::Dataset& queries,
                                                               const PlaceMeasureOptions& measure);

std::string PlaceRecognitionJson(const PlaceRecognitionReport& report);
// Every scored frame of every curve: sequence_length,frame,place,confidence,score,
// rival_score,typical_score,ideal_score,score_deviation,localised,right.
absl::Status WritePlaceAnswersCsv(const PlaceRecognitionReport& report, const std::string& path);

// The curve's numbers from per-frame (confidence, right) answers over `queries` frames.
void SummariseCurve(std::vector<std::pair<double, bool>> answers, size_t queries, PlaceCurve* curve);

}  // namespace ratslam::eval

#endif  // RATSLAM_EVAL_PLACE_RECOGNITION_H_
