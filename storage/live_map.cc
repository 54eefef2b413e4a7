#include "storage/live_map.h"

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "core/agent.h"

namespace ratslam::storage {

absl::StatusOr<std::unique_ptr<LiveMap>> LiveMap::Open(MapStore& store, std::string name, std::unique_ptr<Map> map,
                                                       const Options& options) {
  if (options.checkpoint_every_frames == 0) {
    return absl::InvalidArgumentError("checkpoint_every_frames must be at least 1");
  }
  RATSLAM_ASSIGN_OR_RETURN(std::unique_ptr<MapWriter> writer, store.OpenWriter(name, *map));
  RATSLAM_ASSIGN_OR_RETURN(std::unique_ptr<Engine> engine, Engine::Create(map->options()));
  return std::unique_ptr<LiveMap>(
      new LiveMap(store, std::move(name), std::move(map), std::move(engine), std::move(writer), options));
}

absl::StatusOr<std::unique_ptr<LiveMap>> LiveMap::Load(MapStore& store, std::string name, const Options& options) {
  RATSLAM_ASSIGN_OR_RETURN(std::unique_ptr<Map> map, store.LoadMap(name));
  return Open(store, std::move(name), std::move(map), options);
}

LiveMap::LiveMap(MapStore& store, std::string name, std::unique_ptr<Map> map, std::unique_ptr<Engine> engine,
                 std::unique_ptr<MapWriter> writer, const Options& options)
    : store_(store),
      name_(std::move(name)),
      options_(options),
      map_(std::move(map)),
      engine_(std::move(engine)),
      writer_(std::move(writer)) {}

absl::StatusOr<LiveSession*> LiveMap::Attach(const OpenedSession& opened) {
  auto session = std::make_unique<LiveSession>();
  session->id = opened.session.id;
  session->mode = opened.session.mode;
  if (opened.resume_state) {
    absl::StatusOr<Agent> agent =
        AgentFromState(*opened.resume_state, map_->options(), map_->templates().size(), map_->graph().size());
    if (!agent.ok()) {
      // Not continued, so not a session anyone may resume from either.
      store_.CloseSession(name_, session->id, nullptr, /*cleanly=*/false).IgnoreError();
      return absl::FailedPreconditionError(
          absl::StrCat("the saved state to resume does not fit the map: ", agent.status().message()));
    }
    session->agent = std::move(*agent);
  } else {
    session->agent = engine_->NewAgent();
  }
  sessions_.push_back(std::move(session));
  return sessions_.back().get();
}

absl::StatusOr<LiveSession*> LiveMap::OpenSession(absl::string_view client_name, SessionMode mode, bool resume,
                                                  std::optional<uint32_t>* resumed_from) {
  RATSLAM_ASSIGN_OR_RETURN(const OpenedSession opened,
                           store_.OpenSession(name_, client_name, mode, resume, /*write_access=*/true));
  if (resumed_from != nullptr) *resumed_from = opened.session.resumed_from;
  return Attach(opened);
}

absl::Status LiveMap::Step(LiveSession& session, const Frame& frame, FrameResult* result) {
  if (session.mode == SessionMode::kLocalization) return engine_->Localize(*map_, session.agent, frame, result);
  const uint64_t number = session.agent.frames;
  RATSLAM_RETURN_IF_ERROR(engine_->Step(*map_, session.agent, frame, result));
  writer_->Record(session.id, number, *result);
  ++frames_since_checkpoint_;
  ++frames_since_states_;
  return absl::OkStatus();
}

absl::Status LiveMap::Commit() { return writer_->Commit(*map_); }

absl::Status LiveMap::CheckpointIfDue() {
  if (frames_since_checkpoint_ >= options_.checkpoint_every_frames) {
    absl::Status s = Checkpoint();
    if (!s.ok()) frames_since_checkpoint_ = options_.checkpoint_every_frames / 2;
    return s;
  }
  if (frames_since_states_ == 0 || options_.save_states_every.count() == 0) return absl::OkStatus();
  const auto now = std::chrono::steady_clock::now();
  if (now - states_saved_ < options_.save_states_every) return absl::OkStatus();
  CollectStates();
  RATSLAM_RETURN_IF_ERROR(writer_->SaveStates(*map_, checkpoints_));
  frames_since_states_ = 0;
  states_saved_ = now;
  return absl::OkStatus();
}

void LiveMap::CollectStates() {
  states_.clear();
  checkpoints_.clear();
  states_.reserve(sessions_.size());
  for (const auto& session : sessions_) states_.push_back(AgentToState(session->agent));
  for (size_t i = 0; i < sessions_.size(); ++i) checkpoints_.push_back({sessions_[i]->id, &states_[i]});
}

absl::Status LiveMap::Checkpoint() {
  CollectStates();
  RATSLAM_RETURN_IF_ERROR(writer_->Checkpoint(*map_, checkpoints_));
  frames_since_checkpoint_ = 0;
  frames_since_states_ = 0;
  states_saved_ = std::chrono::steady_clock::now();
  return absl::OkStatus();
}

absl::Status LiveMap::SolveAndCheckpoint() {
  map_->SolveKeptPoses();
  return Checkpoint();
}

absl::Status LiveMap::End(LiveSession* session, bool cleanly) {
  const auto it = std::find_if(sessions_.begin(), sessions_.end(), [&](const auto& s) { return s.get() == session; });
  if (it == sessions_.end()) return absl::NotFoundError("the session is not attached to this map");
  const std::unique_ptr<LiveSession> ended = std::move(*it);
  sessions_.erase(it);
  // The map as kept gets the least-squares poses of everything mapped so far.
  if (ended->mode == SessionMode::kMapping) map_->SolveKeptPoses();
  const v1::AgentState state = AgentToState(ended->agent);
  const SessionCheckpoint checkpoint{ended->id, &state};
  RATSLAM_RETURN_IF_ERROR(writer_->Checkpoint(*map_, {&checkpoint, 1}));
  return store_.CloseSession(name_, ended->id, &state, cleanly);
}

}  // namespace ratslam::storage
