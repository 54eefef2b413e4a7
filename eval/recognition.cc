#include "eval/recognition.h"

#include <algorithm>
#include <vector>

#include "absl/strings/str_cat.h"
#include "eval/sweep.h"
#include "nlohmann/json.hpp"

namespace ratslam::eval {
namespace {

// Maps every frame; the landmark each had (matched or created, kNoId for none) and, when
// asked, its whole event.
absl::StatusOr<std::vector<uint32_t>> StepAll(Engine& engine, Map& map, Agent& agent, const CachedFrames& frames,
                                              std::vector<LandmarkEvent>* events) {
  std::vector<uint32_t> landmarks;
  FrameResult result;
  for (size_t i = 0; i < frames.stamps.size(); ++i) {
    Frame frame;
    frame.timestamp = frames.stamps[i];
    frame.view = std::span<const uint8_t>(frames.views.data() + i * frames.cells, frames.cells);
    frame.odometry = frames.odometry[i];
    if (absl::Status s = engine.Step(map, agent, frame, &result); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat("frame ", i, ": ", s.message()));
    }
    landmarks.push_back(result.landmark.kind == LandmarkKind::kNone ? kNoId : result.landmark.id);
    if (events != nullptr) events->push_back(result.landmark);
  }
  return landmarks;
}

// Whether `id` is a landmark the route had within `tolerance` frames of frame `i`.
bool Right(const std::vector<uint32_t>& route, size_t i, int tolerance, uint32_t id) {
  if (id == kNoId || i >= route.size()) return false;
  const size_t lo = i >= static_cast<size_t>(tolerance) ? i - tolerance : 0;
  const size_t hi = std::min(route.size() - 1, i + static_cast<size_t>(tolerance));
  for (size_t k = lo; k <= hi; ++k) {
    if (route[k] == id) return true;
  }
  return false;
}

void Count(Engine& engine, const Map& map, const CachedFrames& frames, const std::vector<uint32_t>& route,
           const RecognitionOptions& options, int tolerance, RecognitionShares& shares) {
  Recognition r;
  for (size_t i = 0; i < frames.stamps.size() && i < route.size(); ++i) {
    engine.RecognizeView(map, std::span<const uint8_t>(frames.views.data() + i * frames.cells, frames.cells), options,
                         &r);
    ++shares.frames;
    switch (r.status) {
      case RecognitionStatus::kFound:
        ++shares.found;
        shares.found_right += Right(route, i, tolerance, r.landmark.id);
        break;
      case RecognitionStatus::kAmbiguous:
        ++shares.ambiguous;
        shares.ambiguous_right += Right(route, i, tolerance, r.landmark.id);
        break;
      case RecognitionStatus::kNotFound:
        ++shares.not_found;
        break;
    }
  }
}

nlohmann::json SharesJson(const RecognitionShares& s) {
  return {{"frames", s.frames},           {"found", s.found},
          {"ambiguous", s.ambiguous},     {"not_found", s.not_found},
          {"found_right", s.found_right}, {"ambiguous_right", s.ambiguous_right}};
}

}  // namespace

absl::StatusOr<RecognitionReport> MeasureRecognition(const RatSlamOptions& options, dataset::Dataset& route,
                                                     dataset::Dataset* revisit, const RecognitionOptions& recognition,
                                                     int tolerance, bool progress) {
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(options);
  if (!engine.ok()) return engine.status();
  absl::StatusOr<CachedFrames> route_frames = CacheFrames(options, route, progress);
  if (!route_frames.ok()) return route_frames.status();
  std::unique_ptr<Map> map = (*engine)->NewMap();
  Agent agent = (*engine)->NewAgent();
  absl::StatusOr<std::vector<uint32_t>> stepped = StepAll(**engine, *map, agent, *route_frames, nullptr);
  if (!stepped.ok()) return stepped.status();
  const std::vector<uint32_t>& route_landmarks = *stepped;

  RecognitionReport report;
  report.landmarks = map->templates().size();
  report.thresholds = map->thresholds();
  report.adaptive_thresholds = map->adaptive_thresholds() != nullptr;
  Count(**engine, *map, *route_frames, route_landmarks, recognition, tolerance, report.own_route);
  if (revisit == nullptr) return report;

  report.has_revisit = true;
  absl::StatusOr<CachedFrames> revisit_frames = CacheFrames(options, *revisit, progress);
  if (!revisit_frames.ok()) return revisit_frames.status();
  Count(**engine, *map, *revisit_frames, route_landmarks, recognition, tolerance, report.revisit);
  // Then mapped on, as a second session on the same map.
  const uint32_t route_templates = map->templates().size();
  Agent second = (*engine)->NewAgent();
  std::vector<LandmarkEvent> events;
  if (absl::Status s = StepAll(**engine, *map, second, *revisit_frames, &events).status(); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat("the revisit, ", s.message()));
  }
  for (size_t j = 0; j < events.size(); ++j) {
    ++report.revisit_frames;
    if (events[j].kind != LandmarkKind::kMatched || events[j].id >= route_templates) continue;
    ++report.revisit_matched_to_route;
    report.revisit_matched_right += Right(route_landmarks, j, tolerance, events[j].id);
  }
  return report;
}

std::string RecognitionJson(const RecognitionReport& r) {
  nlohmann::json j = {
      {"landmarks", r.landmarks},
      {"thresholds",
       {{"adaptive", r.adaptive_thresholds}, {"s_c", r.thresholds.create}, {"s_m", r.thresholds.recognize}}},
      {"own_route", SharesJson(r.own_route)}};
  if (r.has_revisit) {
    j["revisit"] = SharesJson(r.revisit);
    j["revisit_stream"] = {{"frames", r.revisit_frames},
                           {"matched_to_route", r.revisit_matched_to_route},
                           {"matched_right", r.revisit_matched_right}};
  }
  return j.dump();
}

}  // namespace ratslam::eval
