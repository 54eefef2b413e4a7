// A map being mapped and localised on, written through a MapStore as it grows. It owns the
// sequence that every user of the store follows, so that it is written once:
//
//   Step       a session's frame through the engine; a mapping frame's new landmark and
//              experience are recorded with their session and frame number;
//   Commit     everything the stepped frames created, before any of their results is
//              reported (the durability contract of map_store.h);
//   checkpoint every `checkpoint_every_frames` mapped frames: the poses that moved and
//              every attached session's agent state;
//   End        a session: the map's kept poses solved (after mapping), its agent state
//              saved for a later resume, its row closed.
//
// The server's map workers, ratslam-eval's --db runs, the tests and the benchmarks all map
// through it. Not thread-safe: one thread at a time (a map's worker) uses a LiveMap and its
// sessions.
#ifndef RATSLAM_STORAGE_LIVE_MAP_H_
#define RATSLAM_STORAGE_LIVE_MAP_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/engine.h"
#include "core/map.h"
#include "storage/map_store.h"

namespace ratslam::storage {

// A session attached to a LiveMap: its id in the store, its mode and its agent.
struct LiveSession {
  uint32_t id = 0;
  SessionMode mode = SessionMode::kMapping;
  Agent agent;
};

class LiveMap {
 public:
  struct Options {
    // Mapped frames, all sessions together, between checkpoints (at least 1).
    uint32_t checkpoint_every_frames = 200;
    // The sessions' agent states are saved at least this often while frames are mapped,
    // between checkpoints (SaveStates); zero: at checkpoints only.
    std::chrono::milliseconds save_states_every{1000};
  };

  // Takes over `map`, which must hold what the store holds for map `name` (LoadMap's, or a
  // new Map for a map just created), opens its writer and makes an engine for its options.
  // The store must outlive the LiveMap.
  static absl::StatusOr<std::unique_ptr<LiveMap>> Open(MapStore& store, std::string name, std::unique_ptr<Map> map,
                                                       const Options& options);
  // LoadMap, then Open.
  static absl::StatusOr<std::unique_ptr<LiveMap>> Load(MapStore& store, std::string name, const Options& options);

  // Sessions still attached when it is destroyed stay open in the store, as after a crash
  // (MapStore::EndAbandonedSessions): End them first.
  ~LiveMap() = default;
  LiveMap(const LiveMap&) = delete;
  LiveMap& operator=(const LiveMap&) = delete;

  const std::string& name() const { return name_; }
  const Map& map() const { return *map_; }
  Engine& engine() { return *engine_; }
  size_t sessions() const { return sessions_.size(); }

  // Attaches a session that MapStore::OpenSession opened: its agent continues the resume
  // state, or starts anew. A resume state that does not fit the map is FailedPrecondition,
  // and the session is then ended in the store, not cleanly, with nothing saved.
  absl::StatusOr<LiveSession*> Attach(const OpenedSession& opened);
  // MapStore::OpenSession on this map, then Attach. `resumed_from`, when given, gets the
  // session it continues (unset when there was none to resume).
  absl::StatusOr<LiveSession*> OpenSession(absl::string_view client_name, SessionMode mode, bool resume,
                                           std::optional<uint32_t>* resumed_from = nullptr);

  // One frame of `session`: a mapping session steps the engine and records what the frame
  // created; a localisation session localises. Nothing is written until Commit.
  absl::Status Step(LiveSession& session, const Frame& frame, FrameResult* result);
  // Writes what the stepped frames created, in one transaction. On failure nothing of it is
  // written, and the next Commit retries all of it.
  absl::Status Commit();
  // Checkpoints when `checkpoint_every_frames` mapped frames have passed since the last
  // checkpoint; else, when frames were mapped and `save_states_every` has passed since the
  // agent states were last saved, saves them (with the frames, not the poses). The frames
  // are committed either way; after a failed checkpoint the next try comes after half as
  // many frames.
  absl::Status CheckpointIfDue();
  // Commit, plus the poses that moved and every attached session's agent state.
  absl::Status Checkpoint();
  // Solves the map's kept poses (Map::SolveKeptPoses), then Checkpoint: before an export.
  absl::Status SolveAndCheckpoint();
  // Ends `session`, which is detached (and freed) whatever the outcome: commits, solves the
  // kept poses after mapping, saves its agent state and closes it in the store, `cleanly`
  // or not.
  absl::Status End(LiveSession* session, bool cleanly);

 private:
  LiveMap(MapStore& store, std::string name, std::unique_ptr<Map> map, std::unique_ptr<Engine> engine,
          std::unique_ptr<MapWriter> writer, const Options& options);

  // Every attached session's agent state into states_ and checkpoints_.
  void CollectStates();

  MapStore& store_;
  const std::string name_;
  const Options options_;
  std::unique_ptr<Map> map_;
  std::unique_ptr<Engine> engine_;
  std::unique_ptr<MapWriter> writer_;
  std::vector<std::unique_ptr<LiveSession>> sessions_;
  uint64_t frames_since_checkpoint_ = 0;
  uint64_t frames_since_states_ = 0;  // saved by a checkpoint or SaveStates
  std::chrono::steady_clock::time_point states_saved_ = std::chrono::steady_clock::now();
  // Reused by every checkpoint.
  std::vector<v1::AgentState> states_;
  std::vector<SessionCheckpoint> checkpoints_;
};

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_LIVE_MAP_H_
