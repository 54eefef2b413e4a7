// Runs the engine over a whole dataset offline, collecting what evaluation needs, and
// writes the run's results: trajectory.tum, trajectory.kitti, frames.csv, summary.json.
#ifndef RATSLAM_EVAL_OFFLINE_RUN_H_
#define RATSLAM_EVAL_OFFLINE_RUN_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/engine.h"
#include "dataset/dataset.h"
#include "eval/ate.h"
#include "eval/clusters.h"

namespace ratslam::eval {

// One frame's result with what evaluation keeps of it.
struct FrameRecord {
  size_t index = 0;
  double timestamp = 0;
  FrameResult result;
  std::optional<Pose2D> truth;
};

struct RunResult {
  std::vector<FrameRecord> frames;
  // The view of every frame (template cells, concatenated), when asked for.
  std::vector<uint8_t> views;
  double engine_seconds = 0;  // time spent in Engine::Step
  double wall_seconds = 0;    // including image decoding
  // Ground truth at the frame each experience was created, by experience id.
  std::vector<std::optional<Pose2D>> experience_truth;
  // False where the truth is a frame's place along the route, not a position (Nordland's
  // frame index): it still says which frames revisit a place, but gives no position error.
  bool truth_is_position = true;
  // The map built, when the run made its own (RunCached); RunDataset maps into the caller's.
  std::shared_ptr<Map> map;
};

struct RunOptions {
  bool keep_views = false;
  // Called after every frame's step, before on_frame, outside the engine's time; an error
  // stops the run with it (a map store's commit, say). May be empty.
  std::function<absl::Status(const FrameRecord&)> after_step;
  // Called after every frame (for printing); may be empty.
  std::function<void(const FrameRecord&)> on_frame;
  // Progress on stderr: a bar on a terminal, a line per 10% otherwise; off when false.
  bool progress = true;
};

// Drives `engine` over every frame of `dataset`, mapping into `map` with `agent`; the map's
// kept poses are solved at the end.
absl::StatusOr<RunResult> RunDataset(Engine& engine, Map& map, Agent& agent, dataset::Dataset& dataset,
                                     const RunOptions& options);

// The same with each frame stepped by `step`: a map store's LiveMap, which records what
// each frame creates (an error stops the run with it). `engine` is the one `step` runs, for
// its views. Nothing is solved at the end: ending the session does that.
using StepFunction = std::function<absl::Status(const Frame& frame, FrameResult* result)>;
absl::StatusOr<RunResult> RunDataset(const StepFunction& step, const Engine& engine, dataset::Dataset& dataset,
                                     const RunOptions& options);

// How the local view answered the frames that come back to a place, by ground truth: the
// recall and precision of place recognition along a route, which the ATE folds together
// with everything else. A frame revisits when it lies within kRadiusM and kHeadingRad of a
// frame at least kAfterS earlier, so that a forward camera sees that place again (to 0.5 m
// and 5 degrees: frames that near the last one kept of their 5 m cell stand in for it). A
// landmark is of a frame's place when the frame that made it lay within kSamePlaceM, of
// another place beyond kOtherPlaceM.
struct RevisitRecognition {
  static constexpr double kRadiusM = 3, kHeadingRad = 0.5236 /* 30 degrees */, kAfterS = 30;
  static constexpr double kSamePlaceM = 10, kOtherPlaceM = 20;
  size_t frames = 0;           // revisiting frames, and what they got:
  size_t matched_right = 0;    // a landmark of this place made at least kAfterS before
  size_t matched_other = 0;    // another landmark: of another place, or made since
  size_t matched_unknown = 0;  // a landmark made before the run, or where there was no truth
  size_t in_gap = 0, created = 0;
  // Every frame matched to a landmark of known place made at least kAfterS before it (a
  // place recognised again, or taken for another), and how many of those were of another
  // place.
  size_t recognitions = 0, false_recognitions = 0;
  // The same for the place index's sequences (place_recognition.close_loops): revisiting
  // frames whose last frames localised them (localised_confidence; a closure needs more)
  // at a place laid within kSamePlaceM of them, or at another place; then every frame
  // that closed a loop that way (with ground truth or not), and how many of those were
  // to a place more than kOtherPlaceM away (known only where both have ground truth).
  size_t place_right = 0, place_other = 0;
  // Revisiting frames recognised either way: a landmark of the place or a sequence.
  size_t recognised = 0;
  size_t place_closures = 0, false_place_closures = 0;
};

// Over the frames of `run` with (finite) ground truth, whose timestamps must not decrease,
// as datasets' do; nullopt when no frame has ground truth.
std::optional<RevisitRecognition> MeasureRevisits(const RunResult& run);

struct RunSummary {
  size_t frames = 0;
  size_t landmarks = 0, experiences = 0, links = 0;
  size_t frames_created = 0, frames_matched = 0, frames_without_landmark = 0, loop_closures = 0;
  size_t map_bytes = 0;  // the map exported as a MapSnapshot (protobuf); on disk see MapStats
  // The thresholds at the end of the run (adaptive ones move; fixed ones do not).
  Thresholds final_thresholds;
  bool adaptive_thresholds = false;
  uint64_t threshold_samples = 0;
  size_t template_bytes = 0, graph_bytes = 0;
  double engine_seconds = 0, wall_seconds = 0;
  // The poses reported online, against ground truth; none where the truth is no position.
  std::optional<AteResult> ate;
  // The final map, against the truth where each experience was made: as kept (the
  // least-squares poses solved when the run ended), and the engine's own poses.
  std::optional<AteResult> map_ate;
  std::optional<AteResult> engine_map_ate;
  std::optional<AteResult> odometry_ate;  // the integrated velocities alone (dead reckoning)
  std::optional<RevisitRecognition> revisits;
  Alignment alignment = Alignment::kSe3;  // of the ATE figures
};

// The clusters of a run that kept its views (RunOptions::keep_views).
ClusterReport ClustersOfRun(const Map& map, const RunResult& run);

// The local view cells alone over a dataset (the clusters depend on nothing else): every
// frame's view and landmark, and the templates made.
struct LocalViewRun {
  TemplateStore templates{0};
  std::vector<uint8_t> views;
  std::vector<std::optional<uint32_t>> cluster;
  double seconds = 0;
  // The thresholds at the end (adaptive ones move as the run goes).
  Thresholds thresholds;
  bool adaptive_thresholds = false;
};
absl::StatusOr<LocalViewRun> RunLocalView(const LocalViewOptions& options, dataset::Dataset& dataset, bool progress);

// Statistics of a run; ATE with `alignment` where there is ground truth.
RunSummary Summarise(const Map& map, const RunResult& run, Alignment alignment);

// Writes trajectory.tum, trajectory.kitti, frames.csv, summary.json and (with ground truth)
// aligned.csv, the online poses aligned as for the ATE with each error, into `dir` (made if
// missing). `extra` is merged into summary.json (dataset, config, clusters ...).
absl::Status WriteRun(const std::string& dir, const RunResult& run, const RunSummary& summary,
                      const std::string& extra_json);

// The summary as JSON (the body of summary.json).
std::string SummaryJson(const RunSummary& summary, const std::string& extra_json);

}  // namespace ratslam::eval

#endif  // RATSLAM_EVAL_OFFLINE_RUN_H_
