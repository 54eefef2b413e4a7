// The one thread that changes a map: every session's frames on that map are applied here,
// in arrival order, and committed in groups before their replies are released.
#ifndef RATSLAM_SERVER_MAP_WORKER_H_
#define RATSLAM_SERVER_MAP_WORKER_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "common/mutex.h"
#include "core/engine.h"
#include "ratslam/v1/slam.pb.h"
#include "server/metrics.h"
#include "server/watch_hub.h"
#include "storage/live_map.h"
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

// A session as the worker keeps it.
struct WorkerSession {
  // As the store opened it (its id, mode, client name, and the state to resume from).
  storage::OpenedSession opened;
  std::shared_ptr<SessionSink> sink;
  // The worker thread's: the session on the map, from Attach until it ends.
  storage::LiveSession* live = nullptr;
  bool ended = false;
  // Set by the stream when its client went away (any thread): the session is then never
  // marked closed cleanly, whichever way its end was asked for.
  std::atomic<bool> abandoned{false};

  uint32_t id() const { return opened.session.id; }
  storage::SessionMode mode() const { return opened.session.mode; }
};

struct WorkerOptions {
  uint32_t max_frames_per_commit = 64;
  uint32_t checkpoint_every_frames = 200;             // for the map's LiveMap (MapRegistry opens it)
  std::chrono::milliseconds save_states_every{1000};  // the same
  uint32_t max_image_pixels = 16777216;               // what a decoded image may hold (limits.max_image_pixels)
  Metrics* metrics = nullptr;                         // commits and store errors are counted here when set
};

class MapWorker {
 public:
  // Takes over `live` (a map open in the store) and starts the worker's thread;
  // ResourceExhausted when the system refuses it.
  // The map's changes go to `watchers` (its own, unwatched, when null).
  static absl::StatusOr<std::shared_ptr<MapWorker>> Start(std::unique_ptr<storage::LiveMap> live,
                                                          const WorkerOptions& options,
                                                          std::shared_ptr<MapWatchers> watchers = nullptr);
  // Start's work; throws std::system_error when the thread cannot start.
  MapWorker(std::unique_ptr<storage::LiveMap> live, const WorkerOptions& options,
            std::shared_ptr<MapWatchers> watchers);
  // Ends any session still attached (not cleanly), checkpoints, joins.
  ~MapWorker();
  MapWorker(const MapWorker&) = delete;
  MapWorker& operator=(const MapWorker&) = delete;

  const std::string& name() const { return name_; }
  // True once a commit was refused because another process took the map over (a shared
  // store's lease passed): nothing more of it may be written here, and the registry
  // drops it instead of handing it out.
  bool lost() const { return lost_.load(); }
  const RatSlamOptions& options() const { return options_; }

  // Starts a session: attaches it to the map (its agent new, or from its resume state), then sends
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

  // For tasks run on the worker thread: the map, its engine, checkpoints.
  storage::LiveMap& live() { return *live_; }
  // How many frames changed the map (MapWatchers::version). Tasks on the worker thread
  // see the map as committed, at this version.
  uint64_t version() const { return watchers_->version(); }
  uint64_t incarnation() const { return watchers_->incarnation(); }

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
  // Sends the watchers what changed since the last time (worker thread, after a commit).
  void Publish();
  void NoteSessionChange(const WorkerSession& session, bool opened);

  const std::string name_;
  std::atomic<bool> lost_{false};
  const RatSlamOptions options_;
  const WorkerOptions worker_options_;
  std::unique_ptr<storage::LiveMap> live_;

  // Worker thread only.
  std::vector<std::shared_ptr<WorkerSession>> attached_;
  std::vector<Reply> pending_;
  cv::Mat decoded_;
  FrameResult result_;
  // What the watchers were told: the map's sizes, and (while watched) every experience's
  // pose; the changes not yet published.
  const std::shared_ptr<MapWatchers> watchers_;
  bool watching_ = false;
  uint32_t told_experiences_ = 0, told_links_ = 0, told_landmarks_ = 0;
  std::vector<Pose2D> told_poses_;
  v1::MapEvent event_;

  std::atomic<int> sessions_{0};
  mutable Mutex thresholds_mu_;
  ThresholdsNow thresholds_ ABSL_GUARDED_BY(thresholds_mu_);  // written by the worker thread
  Mutex mu_;
  CondVar cv_;
  std::deque<Task> tasks_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::thread thread_;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_MAP_WORKER_H_
