#include "server/map_worker.h"

#include <algorithm>
#include <system_error>
#include <utility>

#include "absl/strings/str_cat.h"
#include "server/frames.h"
#include "server/status.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {

namespace {

MapWorker::ThresholdsNow ThresholdsOf(const Map& map) {
  const AdaptiveThresholds* adaptive = map.adaptive_thresholds();
  return {map.thresholds(), adaptive ? adaptive->samples() : 0};
}

}  // namespace

absl::StatusOr<std::shared_ptr<MapWorker>> MapWorker::Start(std::unique_ptr<storage::LiveMap> live,
                                                            const WorkerOptions& options) {
  try {
    return std::make_shared<MapWorker>(std::move(live), options);
  } catch (const std::system_error& e) {
    return absl::ResourceExhaustedError(
        absl::StrCat("the system refused the map's worker thread (", e.what(),
                     "; a task limit such as docker --pids-limit or TasksMax?); try again when other maps unload"));
  }
}

MapWorker::MapWorker(std::unique_ptr<storage::LiveMap> live, const WorkerOptions& options)
    : name_(live->name()),
      options_(live->map().options()),
      worker_options_(options),
      live_(std::move(live)),
      thresholds_(ThresholdsOf(live_->map())),
      thread_([this] { Loop(); }) {}

MapWorker::ThresholdsNow MapWorker::thresholds() const {
  MutexLock lock(&thresholds_mu_);
  return thresholds_;
}

MapWorker::~MapWorker() {
  {
    MutexLock lock(&mu_);
    stopping_ = true;
    cv_.Signal();
  }
  thread_.join();
}

void MapWorker::Enqueue(Task task) {
  MutexLock lock(&mu_);
  tasks_.push_back(std::move(task));
  cv_.Signal();
}

void MapWorker::Attach(std::shared_ptr<WorkerSession> session, v1::StreamResponse opened) {
  ++sessions_;
  Post([session = std::move(session), opened = std::move(opened)](MapWorker& w) mutable {
    absl::StatusOr<storage::LiveSession*> live = w.live_->Attach(session->opened);
    session->opened.resume_state.reset();
    if (!live.ok()) {
      session->ended = true;
      --w.sessions_;
      spdlog::warn("map '{}': session {} ({}) not started: {}", w.name_, session->id(),
                   ForLog(session->opened.session.client_name), ForLog(live.status()));
      session->sink->OnEnded(live.status());
      return;
    }
    session->live = *live;
    w.attached_.push_back(session);
    opened.mutable_opened()->set_landmarks(w.live_->map().templates().size());
    opened.mutable_opened()->set_experiences(w.live_->map().graph().size());
    session->sink->OnResponse(std::move(opened));
  });
}

void MapWorker::Submit(std::shared_ptr<WorkerSession> session, v1::Frame frame) {
  Enqueue(FrameTask{std::move(session), std::move(frame)});
}

void MapWorker::Close(std::shared_ptr<WorkerSession> session, absl::Status status, bool cleanly) {
  Post([session = std::move(session), status = std::move(status), cleanly](MapWorker& w) {
    w.End(session, status, cleanly);
  });
}

void MapWorker::Post(std::function<void(MapWorker&)> task) { Enqueue(std::move(task)); }

void MapWorker::Loop() {
  std::vector<Task> batch;
  for (;;) {
    batch.clear();
    {
      MutexLock lock(&mu_);
      while (!stopping_ && tasks_.empty()) cv_.Wait(&mu_);
      if (tasks_.empty() && stopping_) break;
      // Frames queued behind one another share a commit; a task ends the batch.
      while (!tasks_.empty() && batch.size() < worker_options_.max_frames_per_commit) {
        const bool is_task = std::holds_alternative<std::function<void(MapWorker&)>>(tasks_.front());
        if (is_task && !batch.empty()) break;
        batch.push_back(std::move(tasks_.front()));
        tasks_.pop_front();
        if (is_task) break;
      }
    }
    for (Task& task : batch) {
      if (auto* frame = std::get_if<FrameTask>(&task)) {
        Apply(*frame);
      } else {
        Flush();
        std::get<std::function<void(MapWorker&)>>(task)(*this);
      }
    }
    Flush();
    // The frames are committed; a failed checkpoint's poses and agent states wait for the
    // next try.
    live_->CheckpointIfDue().IgnoreError();
  }
  // Shutting down: nothing may be left attached.
  for (const auto& session : std::vector(attached_)) {
    End(session, absl::UnavailableError("the server is shutting down"), false);
  }
  live_->Checkpoint().IgnoreError();
}

void MapWorker::Apply(FrameTask& task) {
  WorkerSession& session = *task.session;
  if (session.ended) return;
  absl::StatusOr<Frame> frame = ToEngineFrame(task.frame, worker_options_.max_image_pixels, decoded_);
  absl::Status status = frame.status();
  if (status.ok()) status = live_->Step(*session.live, *frame, &result_);
  // A camera's frames reuse one buffer; an outsized image does not keep its memory.
  static constexpr size_t kKeptDecodeBytes = size_t{8} << 20;
  if (decoded_.total() * decoded_.elemSize() > kKeptDecodeBytes) decoded_.release();
  if (!status.ok()) {
    // Its earlier frames' replies go out first.
    Flush();
    End(task.session, absl::Status(status.code(), absl::StrCat("frame ", task.frame.seq(), ": ", status.message())),
        false);
    return;
  }
  if (result_.new_template || result_.new_experience || result_.new_link || result_.relaxed) ++version_;
  v1::StreamResponse response;
  *response.mutable_pose() = ToPoseUpdate(task.frame.seq(), result_);
  pending_.push_back(Reply{task.session, std::move(response)});
}

void MapWorker::Flush() {
  if (pending_.empty()) return;
  absl::Status committed = live_->Commit();
  if (!committed.ok()) {
    // Nothing of these frames may be reported; their sessions end with the reason. The
    // map keeps the elements and the next commit retries them.
    std::vector<std::shared_ptr<WorkerSession>> failed;
    for (Reply& reply : pending_) {
      if (std::find(failed.begin(), failed.end(), reply.session) == failed.end()) failed.push_back(reply.session);
    }
    pending_.clear();
    for (const auto& session : failed) {
      End(session, absl::Status(committed.code(), absl::StrCat("storing the map: ", committed.message())), false);
    }
    return;
  }
  // What GetMapStats reports goes with what is committed and answered.
  if (live_->map().adaptive_thresholds() != nullptr) {
    MutexLock lock(&thresholds_mu_);
    thresholds_ = ThresholdsOf(live_->map());
  }
  for (Reply& reply : pending_) {
    if (!reply.session->ended) reply.session->sink->OnResponse(std::move(reply.response));
  }
  pending_.clear();
}

void MapWorker::End(const std::shared_ptr<WorkerSession>& session, const absl::Status& status, bool cleanly) {
  if (session->ended) return;
  session->ended = true;
  Flush();
  const uint64_t frames = session->live->agent.frames;
  absl::Status saved = live_->End(std::exchange(session->live, nullptr), cleanly && !session->abandoned);
  attached_.erase(std::remove(attached_.begin(), attached_.end(), session), attached_.end());
  --sessions_;
  absl::Status final_status = status;
  if (final_status.ok() && !saved.ok()) {
    final_status = absl::Status(saved.code(), absl::StrCat("closing the session: ", saved.message()));
  }
  const std::string client = ForLog(session->opened.session.client_name);
  if (final_status.ok()) {
    spdlog::info("map '{}': session {} ({}, {}) ended after {} frames; map has {} landmarks, {} experiences", name_,
                 session->id(), client, storage::SessionModeName(session->mode()), frames,
                 live_->map().templates().size(), live_->map().graph().size());
  } else {
    spdlog::warn("map '{}': session {} ({}) ended after {} frames: {}", name_, session->id(), client, frames,
                 ForLog(final_status));
  }
  session->sink->OnEnded(final_status);
}

}  // namespace ratslam::server
