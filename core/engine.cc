#include "core/engine.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "core/angles.h"
#include "core/experience_cursor.h"

namespace ratslam {
namespace {

// Whether experiences a and b are one, linked, or linked to a common one: next to each
// other along the map, whichever runs of places or drives laid them.
bool NearAlongTheMap(const ExperienceGraph& graph, uint32_t a, uint32_t b) {
  if (a >= graph.size() || b >= graph.size()) return false;
  if (a == b || graph.Linked(a, b)) return true;
  for (const std::vector<uint32_t>* links : {&graph.experience(a).links_from, &graph.experience(a).links_to}) {
    for (uint32_t l : *links) {
      const Link& link = graph.links()[l];
      if (graph.Linked(link.from == a ? link.to : link.from, b)) return true;
    }
  }
  return false;
}

}  // namespace

const char* ExperienceActionName(ExperienceAction action) {
  switch (action) {
    case ExperienceAction::kStayed:
      return "stayed";
    case ExperienceAction::kCreated:
      return "created";
    case ExperienceAction::kLinked:
      return "linked";
  }
  return "?";
}

absl::StatusOr<std::unique_ptr<Engine>> Engine::Create(const RatSlamOptions& options) {
  RATSLAM_RETURN_IF_ERROR(ValidateOptions(options));
  try {
    return std::unique_ptr<Engine>(new Engine(options));
  } catch (const std::system_error& e) {
    return absl::ResourceExhaustedError(absl::StrCat("the system refused the ", options.local_view().vt_scan_threads(),
                                                     " threads of local_view.vt_scan_threads: ", e.what()));
  }
}

Engine::Engine(const RatSlamOptions& options)
    : options_(options),
      preprocessor_(options.local_view()),
      matcher_(options.local_view()),
      pose_cells_(options.pose_cells()),
      visual_odometry_(options.visual_odometry()),
      view_(static_cast<size_t>(matcher_.cell_count())),
      describer_(options.local_view().template_x_size(), options.local_view().template_y_size(),
                 options.place_recognition().patch_size()),
      place_matcher_(options.place_recognition()),
      descriptor_(view_.size()),
      scan_pool_(options.local_view().vt_scan_threads() > 1
                     ? std::make_unique<ScanPool>(options.local_view().vt_scan_threads())
                     : nullptr) {}

Agent Engine::NewAgent() const {
  Agent agent;
  agent.pose_cells = pose_cells_.InitialState();
  agent.cursor.accum_facing = WrapToPi(options_.experience_map().exp_initial_em_deg() * kPi / 180.0);
  return agent;
}

absl::Status Engine::Step(Map& map, Agent& agent, const Frame& frame, FrameResult* result) {
  return Run(map, &map, agent, frame, result);
}

absl::Status Engine::Localize(const Map& map, Agent& agent, const Frame& frame, FrameResult* result) {
  return Run(map, nullptr, agent, frame, result);
}

const char* RecognitionStatusName(RecognitionStatus status) {
  switch (status) {
    case RecognitionStatus::kFound:
      return "found";
    case RecognitionStatus::kAmbiguous:
      return "ambiguous";
    case RecognitionStatus::kNotFound:
      return "not found";
  }
  return "?";
}

absl::Status Engine::Recognize(const Map& map, const ImageView& image, const RecognitionOptions& options,
                               Recognition* recognition) {
  if (map.templates().cell_count() != matcher_.cell_count()) {
    return absl::FailedPreconditionError("the map's templates do not have this engine's size");
  }
  RATSLAM_RETURN_IF_ERROR(preprocessor_.CheckImage(image));
  RATSLAM_RETURN_IF_ERROR(preprocessor_.Process(image, view_));
  RecognizeView(map, view_, options, recognition);
  return absl::OkStatus();
}

void Engine::RecognizeView(const Map& map, std::span<const uint8_t> view, const RecognitionOptions& options,
                           Recognition* recognition) {
  *recognition = Recognition{};
  const MatchRule rule = matcher_.Rule(map.thresholds());
  recognition->landmark = matcher_.Decide(matcher_.FindBest(map.templates(), view, rule, scan_pool_.get()), rule,
                                          map.templates().size(), /*may_create=*/false);
  const uint32_t nearest = recognition->landmark.id;
  if (nearest == kNoId) return;
  // The nearest landmark's place: its own experiences, and those one link away.
  std::vector<uint32_t> place = {nearest};
  const ExperienceGraph& graph = map.graph();
  for (uint32_t e : map.template_experiences(nearest)) {
    for (const std::vector<uint32_t>* links : {&graph.experience(e).links_from, &graph.experience(e).links_to}) {
      for (uint32_t link : *links) {
        const Link& l = graph.links()[link];
        place.push_back(graph.experience(l.from == e ? l.to : l.from).template_id);
      }
    }
  }
  std::sort(place.begin(), place.end());
  place.erase(std::unique(place.begin(), place.end()), place.end());
  const BestMatch rival = matcher_.FindBestExcept(map.templates(), view, rule, place);
  if (rival.found) {
    recognition->rival = rival.id;
    recognition->rival_distance = matcher_.Distance(rival.sad);
  }
  const bool rivalled =
      rival.found && recognition->landmark.distance > options.rival_ratio * recognition->rival_distance;
  recognition->status = rivalled ? RecognitionStatus::kAmbiguous : RecognitionStatus::kFound;
}

absl::Status Engine::Validate(const Map& map, const Agent& agent, const Frame& frame) const {
  if (map.templates().cell_count() != matcher_.cell_count()) {
    return absl::FailedPreconditionError(absl::StrCat("the map's templates have ", map.templates().cell_count(),
                                                      " cells but this engine's have ", matcher_.cell_count(),
                                                      "; build the engine from the map's options"));
  }
  const PoseCellState& pc = agent.pose_cells;
  if (pc.dim_xy != pose_cells_.dim_xy() || pc.dim_th != pose_cells_.dim_th() ||
      pc.activity.size() != pose_cells_.cell_count()) {
    return absl::FailedPreconditionError(absl::StrCat("the agent's pose cells are ", pc.dim_xy, "x", pc.dim_xy, "x",
                                                      pc.dim_th, " but this engine's are ", pose_cells_.dim_xy(), "x",
                                                      pose_cells_.dim_xy(), "x", pose_cells_.dim_th()));
  }
  if ((agent.cursor.current && *agent.cursor.current >= map.graph().size()) ||
      (pc.current_template && *pc.current_template >= map.templates().size())) {
    return absl::FailedPreconditionError("the agent refers to experiences or templates this map does not have");
  }
  if (!std::isfinite(frame.timestamp)) {
    return FieldError("timestamp", absl::StrCat("frame timestamp must be finite, got ", frame.timestamp));
  }
  if (agent.last_timestamp && !(frame.timestamp > *agent.last_timestamp)) {
    return FieldError("timestamp",
                      absl::StrCat("frame timestamp ", frame.timestamp, " is not after the previous frame's ",
                                   *agent.last_timestamp, "; timestamps must increase"));
  }
  if (!frame.image && !frame.odometry) {
    return FieldError("image", frame.view ? "a frame carrying a view needs odometry (visual odometry needs the image)"
                                          : "a frame needs an image, odometry, or both");
  }
  if (frame.view) {
    if (frame.image) return FieldError("image", "a frame carries an image or a view, not both");
    if (frame.view->size() != view_.size()) {
      return FieldError("image", absl::StrCat("the frame's view has ", frame.view->size(), " cells, the template has ",
                                              view_.size()));
    }
  }
  if (frame.odometry && (!std::isfinite(frame.odometry->v_trans) || !std::isfinite(frame.odometry->v_rot))) {
    return FieldError("odometry", absl::StrCat("odometry must be finite, got v_trans = ", frame.odometry->v_trans,
                                               ", v_rot = ", frame.odometry->v_rot));
  }
  // Finite numbers can still multiply to infinity (found by fuzz_stream), and no robot moves
  // a thousand kilometres or turns a million radians between two frames.
  constexpr double kMaxMotion = 1e6;
  const double dt = agent.last_timestamp ? frame.timestamp - *agent.last_timestamp : 0.0;
  if (!(dt <= kMaxMotion)) {
    return FieldError("timestamp", absl::StrCat("frame timestamp ", frame.timestamp, " is ", dt,
                                                " s after the previous frame's; at most ", kMaxMotion, " s"));
  }
  if (frame.odometry &&
      !(std::abs(frame.odometry->v_trans * dt) <= kMaxMotion && std::abs(frame.odometry->v_rot * dt) <= kMaxMotion)) {
    return FieldError("odometry",
                      absl::StrCat("odometry v_trans = ", frame.odometry->v_trans, ", v_rot = ", frame.odometry->v_rot,
                                   " over ", dt, " s moves more than ", kMaxMotion, " m or rad in one frame"));
  }
  if (frame.image) {
    RATSLAM_RETURN_IF_ERROR(preprocessor_.CheckImage(*frame.image));
    if (!frame.odometry) {
      RATSLAM_RETURN_IF_ERROR(visual_odometry_.CheckImage(*frame.image));
    }
  }
  return absl::OkStatus();
}

absl::Status Engine::Run(const Map& map, Map* mutable_map, Agent& agent, const Frame& frame, FrameResult* result) {
  RATSLAM_RETURN_IF_ERROR(Validate(map, agent, frame));
  // Validation passed, and it checked the image as Process does: nothing below fails
  // (Process's status is only passed on), so a frame is applied entirely or not at all.
  *result = FrameResult{};
  const double dt = agent.last_timestamp ? frame.timestamp - *agent.last_timestamp : 0.0;
  PoseCellState& pc = agent.pose_cells;

  if (frame.image) {
    RATSLAM_RETURN_IF_ERROR(preprocessor_.Process(*frame.image, view_));
  } else if (frame.view) {
    std::copy(frame.view->begin(), frame.view->end(), view_.begin());
  }
  if (frame.odometry) {
    result->odometry = *frame.odometry;
    agent.visual_odometry.has_previous = false;  // its history no longer ends at the last frame
  } else {
    result->odometry = visual_odometry_.Process(*frame.image, dt, agent.visual_odometry);
    result->visual_odometry = true;
  }

  LandmarkEvent& landmark = result->landmark;
  result->thresholds = map.thresholds();
  if (frame.image || frame.view) {
    const MatchRule rule = matcher_.Rule(result->thresholds);
    const BestMatch best = matcher_.FindBest(map.templates(), view_, rule, scan_pool_.get());
    landmark = matcher_.Decide(best, rule, map.templates().size(), mutable_map != nullptr);
    if (mutable_map != nullptr) mutable_map->ObserveView(view_);
    if (landmark.kind == LandmarkKind::kCreated && mutable_map != nullptr) {
      result->new_template = mutable_map->AddTemplate(view_, pc.best_x, pc.best_y, pc.best_th);
    }
  }
  const bool has_landmark = landmark.kind != LandmarkKind::kNone;
  if (has_landmark) {
    const TemplateInfo& info = map.template_info(landmark.id);
    pose_cells_.OnLandmark(pc, landmark.id, landmark.kind == LandmarkKind::kCreated, info.pc_x, info.pc_y, info.pc_th,
                           map.templates().size(), landmark.relative_rad);
  }
  pose_cells_.Step(pc, result->odometry.v_trans * dt, result->odometry.v_rot * dt);
  agent.cursor.Integrate(result->odometry, dt);

  const bool has_view = frame.image || frame.view;
  const double moved = std::abs(result->odometry.v_trans * dt);
  const bool places = options_.place_recognition().enabled();
  // Mapping describes every view for its place index, localisation for a map that has one.
  if (has_view && (mutable_map != nullptr ? places : !map.places().empty())) describer_.Describe(view_, descriptor_);
  if (has_landmark) result->action = SelectExperience(map, mutable_map, agent, result);
  if (mutable_map != nullptr && places) RecognizeRevisit(*mutable_map, agent, has_view, moved, result);
  if (mutable_map != nullptr && result->action != ExperienceAction::kStayed) {
    const ExperienceMapOptions& em = options_.experience_map();
    if (em.exp_solver() == ExperienceMapOptions::SOLVER_LEAST_SQUARES) {
      // Only a link between experiences that were already there can disagree with the
      // others; a new experience sits where its link says.
      if (result->action == ExperienceAction::kLinked && result->new_link) {
        mutable_map->mutable_graph().SolveLeastSquares();
        result->relaxed = true;
      }
    } else if (em.exp_relax_experiences() > 0) {
      // An action always leaves the agent at an experience.
      result->relaxed = agent.cursor.current &&
                        mutable_map->mutable_graph().RelaxAround(*agent.cursor.current,
                                                                 static_cast<uint32_t>(em.exp_relax_experiences()),
                                                                 em.exp_loops(), em.exp_correction());
    } else {
      mutable_map->mutable_graph().Relax(em.exp_loops(), em.exp_correction());
      result->relaxed = em.exp_loops() > 0 && !map.graph().links().empty();
    }
  }
  if (mutable_map != nullptr) {
    if (places) LayPlace(*mutable_map, agent, has_view, moved, result);
  } else {
    RecognizeSequence(map, agent, has_view, moved, result);
  }
  result->loop_closure = result->action == ExperienceAction::kLinked;
  result->experience_id = agent.cursor.current;
  result->pose = CurrentPose(map.graph(), agent.cursor);
  agent.last_timestamp = frame.timestamp;
  ++agent.frames;
  return absl::OkStatus();
}

void Engine::LayPlace(Map& map, Agent& agent, bool has_view, double moved, FrameResult* result) {
  agent.place_distance += moved;
  if (agent.since_place) *agent.since_place += moved;
  if (!has_view || !agent.cursor.current) return;
  // A run the map cannot continue (restored without its places, or with fewer) gives way
  // to a new one, and the runs before it are not this session's either, then.
  const PlaceIndex& places = map.places();
  if (agent.place_run && (*agent.place_run >= places.run_count() ||
                          places.place(places.run(*agent.place_run).back()).distance > agent.place_distance)) {
    agent.place_run.reset();
    agent.earlier_place_runs.clear();
  }
  const PlaceRecognitionOptions& o = options_.place_recognition();
  // The index holds this route already, and the map has the session where the sequence
  // says it is: the run pauses, and the next place begins a new one, so that a run's
  // places follow its drive without a gap. A recognition the map disagrees with (a
  // closure the drift guard refused, or one not made yet) pauses nothing: those places
  // are what a later closure needs.
  if (!o.places_where_recognised() && result->revisit && result->revisit->status == PlaceStatus::kLocalised &&
      agent.place_history.route_streak >= static_cast<uint32_t>(o.loop_closure_frames()) &&
      result->revisit->place < places.size() &&
      NearAlongTheMap(map.graph(), *agent.cursor.current, places.place(result->revisit->place).experience)) {
    agent.since_place.reset();
    return;
  }
  const double spacing = o.place_spacing_m();
  if (agent.since_place && !(spacing > 0 ? *agent.since_place >= spacing : *agent.since_place > 0)) return;
  // The run is taken when its first place is added, in the same call: two sessions that
  // begin together never share one. A run that paused gives way to a new one, and stays
  // the session's own (RecognizeRevisit).
  if (agent.place_run && !agent.since_place) {
    agent.earlier_place_runs.push_back(*agent.place_run);
    agent.place_run.reset();
  }
  if (!agent.place_run) agent.place_run = places.run_count();
  result->new_place = map.AddPlace(descriptor_, Place{*agent.cursor.current, *agent.place_run, agent.place_distance});
  agent.since_place = 0.0;
}

void Engine::RecognizeRevisit(Map& map, Agent& agent, bool has_view, double moved, FrameResult* result) {
  const PlaceRecognitionOptions& o = options_.place_recognition();
  if (!o.close_loops()) return;
  if (!has_view) {
    agent.place_history.travelled += moved;
    return;
  }
  const PlaceIndex& places = map.places();
  place_matcher_.Observe(places, descriptor_, moved, agent.place_history);
  if (places.empty()) return;
  PlaceExclusion own;
  if (agent.place_run) {
    own.run = *agent.place_run;
    own.earlier_runs = agent.earlier_place_runs;
    own.after_distance = agent.place_distance + moved -
                         agent.place_history.Span(static_cast<size_t>(o.sequence_length())) - o.loop_min_travel_m();
  }
  PlaceMatch& match = result->revisit.emplace();
  place_matcher_.Match(places, map.graph(), agent.place_history, &match, own);
  PlaceHistory& history = agent.place_history;
  if (match.status != PlaceStatus::kLocalised || match.confidence < o.loop_closure_confidence()) {
    history.recognised = kNoId;
    history.streak = 0;
    history.route_streak = 0;
    return;
  }
  const Place& place = places.place(match.place);
  const int64_t rank = places.rank(match.place);
  const bool follows = history.recognised < places.size() && places.place(history.recognised).run == place.run &&
                       rank >= places.rank(history.recognised) &&
                       rank - places.rank(history.recognised) <= o.neighbourhood();
  // A robot standing still sees one view again and again: only frames that moved count
  // towards the streak, or one view stared at long enough would close a loop.
  if (!follows) {
    history.streak = 1;
  } else if (moved > 0) {
    ++history.streak;
  }
  // Where several runs hold one stretch (each pause of a session leaves one behind), the
  // best match may move between them from frame to frame; along the map it stays put.
  if (!follows && !(history.recognised < places.size() &&
                    NearAlongTheMap(map.graph(), places.place(history.recognised).experience, place.experience))) {
    history.route_streak = 1;
  } else if (moved > 0) {
    ++history.route_streak;
  }
  history.recognised = match.place;
  if (history.streak < static_cast<uint32_t>(o.loop_closure_frames()) || !agent.cursor.current) return;
  // The landmarks moved the session this frame (a new experience, or a closure of their
  // own): a second closure on top would join two places on one frame's word, and leave
  // what the landmarks made behind as a dead end.
  if (result->action != ExperienceAction::kStayed) return;
  // A place's experience is where its drive was when it laid the place, but the drive
  // may have been metres past it: only the first place laid at an experience says where
  // the experience itself is. The sequence reaches one within a few frames.
  if (rank > 0 && places.place(places.run(place.run)[rank - 1]).experience == place.experience) return;
  const uint32_t target = place.experience;
  ExperienceGraph& graph = map.mutable_graph();
  const uint32_t current = *agent.cursor.current;
  if (current == target || graph.Linked(current, target)) return;
  const bool own_run = agent.place_run == place.run ||
                       std::binary_search(agent.earlier_place_runs.begin(), agent.earlier_place_runs.end(), place.run);
  if (own_run && o.loop_closure_max_drift() > 0) {
    const Pose2D at = CurrentPose(graph, agent.cursor);
    const Experience& e = graph.experience(target);
    const double since = agent.place_distance + moved - place.distance;
    if (std::hypot(at.x - e.x, at.y - e.y) > o.loop_closure_max_drift() * since) return;
  }
  // Two links apart (nearer returned above): the session is driving the earlier route
  // again and its cursor only needs to follow, as it would in localisation.
  if (NearAlongTheMap(graph, current, target)) {
    MoveCursorTo(graph, agent.cursor, target, 0);
    return;
  }
  result->new_link = LinkCursorTo(graph, agent.cursor, target, 0);
  const Experience& e = graph.experience(target);
  pose_cells_.MoveTo(agent.pose_cells, e.pc_x, e.pc_y, e.pc_th);
  result->action = ExperienceAction::kLinked;
  result->place_closure = true;
}

void Engine::RecognizeSequence(const Map& map, Agent& agent, bool has_view, double moved, FrameResult* result) {
  if (map.places().empty()) return;
  if (!has_view) {
    agent.place_history.travelled += moved;
    return;
  }
  place_matcher_.Observe(map.places(), descriptor_, moved, agent.place_history);
  PlaceMatch& match = result->place.emplace();
  place_matcher_.Match(map.places(), map.graph(), agent.place_history, &match);
  if (match.status != PlaceStatus::kLocalised) return;
  // Places are laid every frame and experiences far fewer: the place's experience is
  // usually the one the session is at or the one it just left. Moving there would undo the
  // dead-reckoning since; only a place the session is not next to moves it.
  const uint32_t target = map.places().place(match.place).experience;
  if (agent.cursor.current && (*agent.cursor.current == target || map.graph().Linked(*agent.cursor.current, target))) {
    return;
  }
  const Experience& e = map.graph().experience(target);
  MoveCursorTo(map.graph(), agent.cursor, target, 0);
  pose_cells_.MoveTo(agent.pose_cells, e.pc_x, e.pc_y, e.pc_th);
  result->relocalised = true;
}

absl::Status Engine::Preprocess(const ImageView& image, std::span<uint8_t> view) {
  if (view.size() != view_.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("a view has ", view_.size(), " cells (the template size), got a buffer of ", view.size()));
  }
  RATSLAM_RETURN_IF_ERROR(preprocessor_.CheckImage(image));
  return preprocessor_.Process(image, view);
}

absl::Status Engine::RecognizePlace(const Map& map, std::span<const std::span<const uint8_t>> views,
                                    std::span<const double> moved, PlaceMatch* match) {
  if (map.places().empty()) {
    return absl::FailedPreconditionError(
        "the map has no place index (it has no experiences yet, was mapped before places existed, or with "
        "place_recognition.enabled false)");
  }
  if (map.places().descriptor_size() != descriptor_.size()) {
    return absl::FailedPreconditionError("the map's places do not have this engine's template size");
  }
  if (views.empty()) return FieldError("images", "a place is recognised from at least one view");
  if (moved.size() != views.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat(views.size(), " views but ", moved.size(), " odometry distances; give one per view"));
  }
  for (size_t i = 0; i < views.size(); ++i) {
    if (views[i].size() != view_.size()) {
      return FieldError("images", absl::StrCat("view ", i, " has ", views[i].size(),
                                               " cells, the map's templates have ", view_.size()));
    }
    if (i > 0 && !(std::isfinite(moved[i]) && moved[i] >= 0 && moved[i] <= 1e6)) {
      return FieldError("odometry",
                        absl::StrCat("the distance before view ", i, " must be finite, in [0, 1e6] m, got ", moved[i]));
    }
  }
  scratch_history_.Clear();
  for (size_t i = 0; i < views.size(); ++i) {
    describer_.Describe(views[i], descriptor_);
    place_matcher_.Observe(map.places(), descriptor_, i == 0 ? 0.0 : moved[i], scratch_history_);
  }
  place_matcher_.Match(map.places(), map.graph(), scratch_history_, match);
  return absl::OkStatus();
}

ExperienceAction Engine::SelectExperience(const Map& map, Map* mutable_map, Agent& agent, FrameResult* result) const {
  const PoseCellState& pc = agent.pose_cells;
  ExperienceCursor& cursor = agent.cursor;
  const ExperienceGraph& graph = map.graph();
  const uint32_t view = *pc.current_template;
  const std::span<const uint32_t> candidates = map.template_experiences(view);
  const double threshold = options_.pose_cells().exp_delta_pc_threshold();

  // The experience of this view nearest in pose-cell space, if nearer than the threshold.
  auto nearest = [&](std::optional<uint32_t> excluded) -> std::optional<uint32_t> {
    std::optional<uint32_t> found;
    double min_distance = std::numeric_limits<double>::infinity();
    for (uint32_t id : candidates) {
      if (id == excluded) continue;
      const Experience& e = graph.experience(id);
      const double d = pose_cells_.DistanceTo(pc, e.pc_x, e.pc_y, e.pc_th);
      if (d < min_distance) {
        min_distance = d;
        found = id;
      }
    }
    return min_distance < threshold ? found : std::nullopt;
  };
  auto create = [&] {
    if (mutable_map == nullptr) return ExperienceAction::kStayed;
    const uint32_t id = CreateExperienceAtCursor(mutable_map->mutable_graph(), cursor, view, pc.best_x, pc.best_y,
                                                 pc.best_th, &result->new_link);
    mutable_map->AttachExperience(view, id);
    result->new_experience = id;
    return ExperienceAction::kCreated;
  };
  auto close_loop = [&](uint32_t target) {
    const double relative_rad = pose_cells_.RelativeRad(pc);
    if (mutable_map == nullptr) {
      MoveCursorTo(graph, cursor, target, relative_rad);
    } else {
      result->new_link = LinkCursorTo(mutable_map->mutable_graph(), cursor, target, relative_rad);
    }
    return ExperienceAction::kLinked;
  };

  if (!cursor.current) {
    // A new agent (or an empty map): join an experience of this view that the pose cells
    // agree with, or start a new one.
    if (std::optional<uint32_t> target = nearest(std::nullopt)) return close_loop(*target);
    return create();
  }
  if (candidates.empty()) return create();
  const Experience& current = graph.experience(*cursor.current);
  if (pose_cells_.DistanceTo(pc, current.pc_x, current.pc_y, current.pc_th) > threshold ||
      pc.current_template != pc.previous_template) {
    if (std::optional<uint32_t> target = nearest(cursor.current)) return close_loop(*target);
    return create();
  }
  return ExperienceAction::kStayed;
}

}  // namespace ratslam
