// The RatSLAM engine: the loop that ties view preprocessing, local view cells, pose cells,
// the experience map and visual odometry together, one frame at a time.
#ifndef RATSLAM_CORE_ENGINE_H_
#define RATSLAM_CORE_ENGINE_H_

#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/agent.h"
#include "core/local_view.h"
#include "core/map.h"
#include "core/options.h"
#include "core/place_index.h"
#include "core/place_sequence.h"
#include "core/pose_cells.h"
#include "core/scan_pool.h"
#include "core/types.h"
#include "core/view_preprocessor.h"
#include "core/visual_odometry.h"

namespace ratslam {

enum class ExperienceAction {
  kStayed,   // no change of experience
  kCreated,  // a new experience was created and became current
  kLinked,   // an existing experience became current: a loop closure
};

const char* ExperienceActionName(ExperienceAction action);

// What one frame did.
struct FrameResult {
  LandmarkEvent landmark;
  // The thresholds the landmark was decided under (the map's, before this frame's view
  // was sampled by adaptive thresholds).
  Thresholds thresholds;
  ExperienceAction action = ExperienceAction::kStayed;
  bool loop_closure = false;  // action == kLinked
  // The current experience after this frame, if the agent has one yet.
  std::optional<uint32_t> experience_id;
  // The agent's pose in the experience-map frame (CurrentPose).
  Pose2D pose;
  // The velocities integrated: the frame's odometry, or visual odometry's estimate.
  Odometry odometry;
  bool visual_odometry = false;

  // What the frame added to the map (always empty in localisation). A store keeps which
  // session and frame made each new template and experience (MapWriter::Record); the wire
  // reports new_experience (PoseUpdate). Links and moved poses are found by the store
  // itself, from the map, at commit and checkpoint, so that nothing a caller forgets to
  // pass on is lost: new_link and relaxed describe the frame, for tests and tools.
  std::optional<uint32_t> new_template;
  std::optional<uint32_t> new_experience;
  std::optional<uint32_t> new_link;
  bool relaxed = false;               // the graph was relaxed: experience poses may have moved
  std::optional<uint32_t> new_place;  // mapping: the place this frame added to the index

  // Localisation on a map with places, for a frame with a view: where the session's last
  // frames say it is (core/place_sequence.h). When localised, the session was moved there
  // (relocalised: the experience cursor and the pose cells) unless it was there already.
  std::optional<PlaceMatch> place;
  bool relocalised = false;
  // Mapping with place_recognition.close_loops, for a frame with a view: the earlier place
  // (not one of the session's own last) its last frames recognise; place_closure when
  // that closed a loop (action kLinked).
  std::optional<PlaceMatch> revisit;
  bool place_closure = false;
};

// What one image alone says about where it is (the server's Localize).
enum class RecognitionStatus {
  kFound,      // one place: the nearest landmark lies within the creation threshold, and
               // no landmark of another place comes near it (RecognitionOptions)
  kAmbiguous,  // the nearest does, and one of another place is about as near
  kNotFound,   // no landmark lies within the creation threshold
};

struct RecognitionOptions {
  // A landmark of another place at distance d2 makes the answer ambiguous when the
  // nearest's distance d1 exceeds rival_ratio * d2 (the ratio test of place recognition):
  // 0.8 lets the nearest be found when everything else is at least 25% farther; 1 never
  // finds a rival near enough (d1 <= d2 always).
  double rival_ratio = 0.8;
};

const char* RecognitionStatusName(RecognitionStatus status);

struct Recognition {
  RecognitionStatus status = RecognitionStatus::kNotFound;
  // The nearest landmark, as eq. 5 decides it without creating: kMatched within s_m, kNone
  // with its id between the thresholds, kNone with kNoId when none is within s_c.
  LandmarkEvent landmark;
  // The nearest landmark of another place within the creation threshold, if any: one that
  // is neither the nearest nor a landmark of an experience linked to one of the nearest's.
  // It makes the answer kAmbiguous only when about as near (RecognitionOptions).
  uint32_t rival = kNoId;
  double rival_distance = std::numeric_limits<double>::infinity();
};

// Runs frames of agents against maps.
//
// Per frame: (1) the image becomes a view and is matched against every template (eq. 3 or
// eq. 5), possibly creating one; (2) a landmark, if any, injects energy into the pose
// cells; (3) the pose cells iterate once and integrate the odometry (or visual odometry);
// (4) the experience cursor dead-reckons; (5) with a landmark, the experience-selection
// rule creates an experience, closes a loop to an existing one, or stays; after a change
// the graph is relaxed. A frame without an active landmark (two-threshold gap, or no
// image) injects nothing; odometry still integrates. (6) With places: mapping lays the
// frame's place, and its last frames may recognise an earlier place and close a loop
// there even in the gap (place_recognition.close_loops); localisation recognises where
// the session is and may move it there.
//
// A frame that fails validation (InvalidArgument) changes neither the map nor the agent.
//
// Thread safety: not thread-safe (scratch buffers); use one Engine per thread. Maps and
// agents are passed in, so one engine can serve many of them in turn.
class Engine {
 public:
  // InvalidArgument naming the key when `options` are invalid.
  static absl::StatusOr<std::unique_ptr<Engine>> Create(const RatSlamOptions& options);

  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  const RatSlamOptions& options() const { return options_; }

  // A new, empty map under this engine's options.
  std::unique_ptr<Map> NewMap() const { return std::make_unique<Map>(options_); }

  // A new agent: all pose-cell activity in the centre cell, no experience yet, at the
  // origin of the experience-map frame facing exp_initial_em_deg.
  Agent NewAgent() const;

  // Mapping: may add templates, experiences and links to `map`.
  absl::Status Step(Map& map, Agent& agent, const Frame& frame, FrameResult* result);

  // Localisation: reads `map` only; frames that would create a template or an experience
  // yield no landmark / stay instead.
  absl::Status Localize(const Map& map, Agent& agent, const Frame& frame, FrameResult* result);

  // Which place of `map` one image shows, without any agent or history. A landmark within
  // the creation threshold identifies a place the map holds; between the thresholds eq. 5
  // would neither match nor create while mapping (the gap keeps a stream from flipping
  // between landmarks), but for one image the nearest landmark is the answer unless a
  // landmark of another place (not the nearest's, nor one of the experiences linked to its
  // experiences) is about as near. InvalidArgument for an image the preprocessor cannot
  // take.
  absl::Status Recognize(const Map& map, const ImageView& image, const RecognitionOptions& options,
                         Recognition* recognition);
  // The same for a view (template cells, as last_view() gives).
  void RecognizeView(const Map& map, std::span<const uint8_t> view, const RecognitionOptions& options,
                     Recognition* recognition);

  // Which place of `map` a short sequence of views shows (oldest first; `moved[i]` the
  // odometry in metres from view i - 1 to view i, moved[0] unused), as a localisation
  // session would after those frames, without any agent. The views have the map's
  // template size (the caller preprocesses; Preprocess). FailedPrecondition for a map
  // without places.
  absl::Status RecognizePlace(const Map& map, std::span<const std::span<const uint8_t>> views,
                              std::span<const double> moved, PlaceMatch* match);
  // The place scores the last RecognizePlace or localisation frame left (by place id;
  // lower is better, infinity where no sequence ends), for ranked answers.
  std::span<const float> place_scores() const { return place_matcher_.scores(); }
  // An image as the map's templates see it (into `view`, template_x_size *
  // template_y_size cells). InvalidArgument for an image the preprocessor cannot take.
  absl::Status Preprocess(const ImageView& image, std::span<uint8_t> view);

  // The view (template cells) of the last frame that had an image, or of the image the
  // last Recognize took; valid until the next call. For evaluation (the clustering metrics
  // are computed on these views) and for Localize, which reuses its image's view.
  std::span<const uint8_t> last_view() const { return view_; }

 private:
  explicit Engine(const RatSlamOptions& options);

  absl::Status Run(const Map& map, Map* mutable_map, Agent& agent, const Frame& frame, FrameResult* result);
  absl::Status Validate(const Map& map, const Agent& agent, const Frame& frame) const;
  ExperienceAction SelectExperience(const Map& map, Map* mutable_map, Agent& agent, FrameResult* result) const;
  // Mapping: lays the frame's place when it is due (place_recognition).
  void LayPlace(Map& map, Agent& agent, bool has_view, double moved, FrameResult* result);
  // Mapping: recognises a revisit from the agent's last frames and closes the loop there
  // (place_recognition.close_loops).
  void RecognizeRevisit(Map& map, Agent& agent, bool has_view, double moved, FrameResult* result);
  // Localisation: recognises the place of the agent's last frames, and moves it there.
  void RecognizeSequence(const Map& map, Agent& agent, bool has_view, double moved, FrameResult* result);

  RatSlamOptions options_;
  ViewPreprocessor preprocessor_;
  LocalViewMatcher matcher_;
  PoseCellNetwork pose_cells_;
  VisualOdometry visual_odometry_;
  std::vector<uint8_t> view_;
  PlaceDescriber describer_;
  PlaceSequenceMatcher place_matcher_;
  std::vector<uint8_t> descriptor_;
  PlaceHistory scratch_history_;         // RecognizePlace's
  std::unique_ptr<ScanPool> scan_pool_;  // when local_view.vt_scan_threads > 1
};

}  // namespace ratslam

#endif  // RATSLAM_CORE_ENGINE_H_
