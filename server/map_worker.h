// The one thread that changes a map: every session's frames on that map are applied here,
// in arrival order, and committed in groups before their replies are released.
#ifndef RATSLAM_SERVER_MAP_WORKER_H_
#define RATSLAM_SERVER_MAP_WORKER_H_

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "absl/status/status.h"
#include "core/engine.h"
#include "ratslam/v1/slam.pb.h"
#include "storage/map_store.h"

namespace ratslam::server {

// Where a session's replies go (the stream's reactor). Called on the map's worker thread.
class SessionSink {
 public:
  virtual ~SessionSink() = default;
  virtual void OnResponse(v1::StreamResponse response) = 0;
  // The session is over: OK after a requested close, otherwise what ended it. Nothing
  // follows.
  virtual void OnEnded(const absl::Status& status) = 0;
};

// A session as the worker keeps it. Only the worker thread touches `agent`.
struct WorkerSession {
  uint32_t id = 0;
  storage::SessionMode mode = storage::SessionMode::kMapping;
  std::string client_name;
  Agent agent;
  // When resuming: the state the agent starts from (applied on the worker thread).
  std::optional<v1::AgentState> resume_state;
  std::shared_ptr<SessionSink> sink;
  bool ended = false;
  // Set by the stream when its client went away (any thread): the session is then never
  // marked closed cleanly, whichever way its end was asked for.
  std::atomic<bool> abandoned{false};
};

struct WorkerOptions {
  uint32_t max_frames_per_commit = 64;
  uint32_t checkpoint_every_frames = 200;
  uint32_t max_image_pixels = 16777216;  // what a decoded image may hold (limits.max_image_pixels)
};

class MapWorker {
 public:
  // Takes over `map` (as the store holds it) and `writer`, and starts the worker's thread
  // and its engine's scan threads; ResourceExhausted when the system refuses a thread.
  static absl::StatusOr<std::shared_ptr<MapWorker>> Start(std::string name, std::unique_ptr<Map> map,
                                                          std::unique_ptr<storage::MapWriter> writer,
                                                          storage::MapStore& store, const WorkerOptions& options);
  // Start's work, with the engine made; throws std::system_error when a thread cannot start.
  MapWorker(std::string name, std::unique_ptr<Map> map, std::unique_ptr<Engine> engine,
            std::unique_ptr<storage::MapWriter> writer, storage::MapStore& store, const WorkerOptions& options);
  // Ends any session still attached (not cleanly), checkpoints, joins.
  ~MapWorker();
  MapWorker(const MapWorker&) = delete;
  MapWorker& operator=(const MapWorker&) = delete;

  const std::string& name() const { return name_; }
  const RatSlamOptions& options() const { return options_; }

  // Starts a session: builds its agent (new, or from its resume_state), then sends
  // `opened` with the map's size filled in; from then on its frames are applied. A resume
  // state that does not fit the map ends the session instead.
  void Attach(std::shared_ptr<WorkerSession> session, v1::StreamResponse opened);
  // Queues a frame (already checked with CheckFrame). Never blocks; the caller bounds how
  // many it has queued.
  void Submit(std::shared_ptr<WorkerSession> session, v1::Frame frame);
  // Ends a session after the frames it has queued: saves its agent state and closes it in
  // the store; its sink gets OnEnded(`status`).
  void Close(std::shared_ptr<WorkerSession> session, absl::Status status, bool cleanly);
  // Runs `task` on the worker thread, with the map to itself (between frames).
  void Post(std::function<void(MapWorker&)> task);

  // For tasks run on the worker thread.
  const Map& map() const { return *map_; }
  Engine& engine() { return *engine_; }
  // Writes moved poses and every attached session's agent state now.
  absl::Status Checkpoint();
  // Solves the map's kept poses (Map::SolveKeptPoses) and checkpoints: before an export.
  absl::Status SolveAndCheckpoint();

  // Sessions attached or queued to attach (any thread).
  int sessions() const { return sessions_.load(); }

  // The map's landmark thresholds as of the last frames committed and answered, and for
  // adaptive ones the distances sampled (any thread).
  struct ThresholdsNow {
    Thresholds thresholds;
    uint64_t samples = 0;
  };
  ThresholdsNow thresholds() const;

 private:
  struct FrameTask {
    std::shared_ptr<WorkerSession> session;
    v1::Frame frame;
  };
  using Task = std::variant<FrameTask, std::function<void(MapWorker&)>>;
  struct Reply {
    std::shared_ptr<WorkerSession> session;
    v1::StreamResponse response;
  };

  void Loop();
  void Apply(FrameTask& task);
  // Commits what the applied frames created, then releases their replies.
  void Flush();
  void End(const std::shared_ptr<WorkerSession>& session, const absl::Status& status, bool cleanly);
  void Enqueue(Task task);

  const std::string name_;
  const RatSlamOptions options_;
  const WorkerOptions worker_options_;
  storage::MapStore& store_;
  std::unique_ptr<Map> map_;
  std::unique_ptr<Engine> engine_;
  std::unique_ptr<storage::MapWriter> writer_;

  // Worker thread only.
  std::vector<std::shared_ptr<WorkerSession>> attached_;
  std::vector<Reply> pending_;
  uint64_t frames_since_checkpoint_ = 0;
  cv::Mat decoded_;
  FrameResult result_;

  std::atomic<int> sessions_{0};
  mutable std::mutex thresholds_mu_;
  ThresholdsNow thresholds_;  // guarded by thresholds_mu_; written by the worker thread
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Task> tasks_;
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_MAP_WORKER_H_
