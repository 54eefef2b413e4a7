#include "eval/place_recognition.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "core/engine.h"
#include "eval/sweep.h"
#include "nlohmann/json.hpp"

namespace ratslam::eval {
namespace {

Frame CachedFrame(const CachedFrames& frames, size_t i) {
  Frame frame;
  frame.timestamp = frames.stamps[i];
  frame.view = std::span<const uint8_t>(frames.views.data() + i * frames.cells, frames.cells);
  frame.odometry = frames.odometry[i];
  return frame;
}

absl::Status NeedTruth(const CachedFrames& frames, const char* which) {
  for (size_t i = 0; i < frames.truth.size(); ++i) {
    if (!frames.truth[i]) {
      return absl::InvalidArgumentError(absl::StrCat("place recognition is scored by ground truth, and frame ", i,
                                                     " of the ", which,
                                                     " has none; give a dataset with ground truth (KITTI poses, TUM "
                                                     "groundtruth.txt, a simulated route, Nordland)"));
    }
  }
  return absl::OkStatus();
}

}  // namespace

void SummariseCurve(std::vector<std::pair<double, bool>> answers, size_t queries, PlaceCurve* curve) {
  curve->queries = queries;
  curve->right = static_cast<size_t>(std::count_if(answers.begin(), answers.end(), [](auto& a) { return a.second; }));
  curve->recall_at_1 = queries == 0 ? 0 : static_cast<double>(curve->right) / queries;
  curve->recall_at_99 = curve->recall_at_100 = curve->average_precision = 0;
  curve->curve.clear();
  if (queries == 0) return;
  std::stable_sort(answers.begin(), answers.end(), [](auto& a, auto& b) { return a.first > b.first; });
  size_t tp = 0;
  const size_t stride = std::max<size_t>(1, answers.size() / 200);
  for (size_t k = 0; k < answers.size(); ++k) {
    if (answers[k].second) {
      ++tp;
      curve->average_precision += static_cast<double>(tp) / static_cast<double>(k + 1) / static_cast<double>(queries);
    }
    // A threshold can only fall between different confidences.
    if (k + 1 < answers.size() && answers[k + 1].first == answers[k].first) continue;
    const double precision = static_cast<double>(tp) / static_cast<double>(k + 1);
    const double recall = static_cast<double>(tp) / static_cast<double>(queries);
    if (precision >= 0.99) curve->recall_at_99 = std::max(curve->recall_at_99, recall);
    if (precision >= 1.0) curve->recall_at_100 = std::max(curve->recall_at_100, recall);
    if (k % stride == 0 || k + 1 == answers.size()) curve->curve.emplace_back(recall, precision);
  }
}

absl::StatusOr<PlaceRecognitionReport> MeasurePlaceRecognition(const RatSlamOptions& options, dataset::Dataset& route,
                                                               dataset::Dataset& queries,
                                                               const PlaceMeasureOptions& measure) {
  const bool progress = measure.progress;
  const double tolerance = measure.tolerance;
  if (!options.place_recognition().enabled()) {
    return absl::InvalidArgumentError("place_recognition.enabled is false in the config: the map would have no places");
  }
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(options);
  if (!engine.ok()) return engine.status();
  absl::StatusOr<CachedFrames> route_frames = CacheFrames(options, route, progress);
  if (!route_frames.ok()) return route_frames.status();
  RATSLAM_RETURN_IF_ERROR(NeedTruth(*route_frames, "route"));
  absl::StatusOr<CachedFrames> query_frames = CacheFrames(options, queries, progress);
  if (!query_frames.ok()) return query_frames.status();
  RATSLAM_RETURN_IF_ERROR(NeedTruth(*query_frames, "queries"));

  std::unique_ptr<Map> map = (*engine)->NewMap();
  Agent mapper = (*engine)->NewAgent();
  std::vector<size_t> place_frame;       // the route frame that laid each place
  std::vector<size_t> experience_frame;  // ... that created each experience
  FrameResult result;
  for (size_t i = 0; i < route_frames->stamps.size(); ++i) {
    if (absl::Status s = (*engine)->Step(*map, mapper, CachedFrame(*route_frames, i), &result); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("route frame ", i, ": ", s.message()));
    }
    if (result.new_place) place_frame.push_back(i);
    if (result.new_experience) experience_frame.push_back(i);
  }
  map->SolveKeptPoses();
  if (measure.rebuilt_places) {
    v1::MapSnapshot snapshot = map->ToSnapshot();
    snapshot.clear_places();
    RATSLAM_ASSIGN_OR_RETURN(map, Map::FromSnapshot(snapshot));
    if (absl::StatusOr<uint32_t> rebuilt = map->RebuildPlaces(); !rebuilt.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("--rebuilt-places: ", rebuilt.status().message()));
    }
    place_frame.clear();
    for (uint32_t id = 0; id < map->places().size(); ++id) {
      place_frame.push_back(experience_frame[map->places().place(id).experience]);
    }
  }

  PlaceRecognitionReport report;
  report.landmarks = map->templates().size();
  report.experiences = map->graph().size();
  report.places = map->places().size();
  report.place_bytes = map->place_bytes();
  report.tolerance = tolerance;
  for (int length : measure.lengths) {
    RatSlamOptions localising = options;
    localising.mutable_place_recognition()->set_sequence_length(length);
    absl::StatusOr<std::unique_ptr<Engine>> localiser = Engine::Create(localising);
    if (!localiser.ok()) return localiser.status();
    Agent agent = (*localiser)->NewAgent();
    std::vector<std::pair<double, bool>> answers;
    PlaceCurve curve;
    curve.sequence_length = length;
    size_t scored = 0;
    for (size_t i = 0; i < query_frames->stamps.size(); ++i) {
      if (absl::Status s = (*localiser)->Localize(*map, agent, CachedFrame(*query_frames, i), &result); !s.ok()) {
        return absl::Status(s.code(), absl::StrCat("query frame ", i, ": ", s.message()));
      }
      if (!result.place || result.place->frames < static_cast<uint32_t>(length)) continue;
      ++scored;
      const Pose2D& truth = *query_frames->truth[i];
      const Pose2D& laid = *route_frames->truth[place_frame[result.place->place]];
      const bool right = std::hypot(truth.x - laid.x, truth.y - laid.y) <= tolerance;
      answers.emplace_back(result.place->confidence, right);
      const PlaceMatch& m = *result.place;
      curve.answers.push_back(PlaceAnswer{i, m.place, m.confidence, m.score, m.rival_score, m.typical_score,
                                          m.ideal_score, m.score_deviation, m.status == PlaceStatus::kLocalised,
                                          right});
      if (result.place->status == PlaceStatus::kLocalised) {
        ++curve.localised;
        curve.localised_right += right;
      }
    }
    SummariseCurve(std::move(answers), scored, &curve);
    if (progress) {
      std::fprintf(stderr, "  %2d frames: recall@1 %5.1f%%, at 99%% precision %5.1f%%, at 100%% %5.1f%%\n", length,
                   100 * curve.recall_at_1, 100 * curve.recall_at_99, 100 * curve.recall_at_100);
    }
    report.curves.push_back(std::move(curve));
  }
  return report;
}

std::string PlaceRecognitionJson(const PlaceRecognitionReport& r) {
  nlohmann::json curves = nlohmann::json::array();
  for (const PlaceCurve& c : r.curves) {
    nlohmann::json points = nlohmann::json::array();
    for (const auto& [recall, precision] : c.curve) points.push_back({recall, precision});
    curves.push_back({{"sequence_length", c.sequence_length},
                      {"queries", c.queries},
                      {"right", c.right},
                      {"recall_at_1", c.recall_at_1},
                      {"recall_at_99", c.recall_at_99},
                      {"recall_at_100", c.recall_at_100},
                      {"average_precision", c.average_precision},
                      {"localised", c.localised},
                      {"localised_right", c.localised_right},
                      {"curve", points}});
  }
  return nlohmann::json{{"landmarks", r.landmarks},     {"experiences", r.experiences}, {"places", r.places},
                        {"place_bytes", r.place_bytes}, {"tolerance", r.tolerance},     {"curves", curves}}
      .dump();
}

absl::Status WritePlaceAnswersCsv(const PlaceRecognitionReport& report, const std::string& path) {
  std::string csv =
      "sequence_length,frame,place,confidence,score,rival_score,typical_score,ideal_score,score_deviation,localised,"
      "right\n";
  for (const PlaceCurve& c : report.curves) {
    for (const PlaceAnswer& a : c.answers) {
      absl::StrAppend(&csv, c.sequence_length, ",", a.frame, ",", a.place, ",", a.confidence, ",", a.score, ",",
                      a.rival_score, ",", a.typical_score, ",", a.ideal_score, ",", a.score_deviation, ",",
                      a.localised ? 1 : 0, ",", a.right ? 1 : 0, "\n");
    }
  }
  return WriteStringToFile(path, csv);
}

}  // namespace ratslam::eval
