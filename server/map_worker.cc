#include "server/map_worker.h"

#include <algorithm>
#include <system_error>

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

absl::StatusOr<std::shared_ptr<MapWorker>> MapWorker::Start(std::string name, std::unique_ptr<Map> map,
                                                             std::unique_ptr<storage::MapWriter> writer,
                                                             storage::MapStore& store, const WorkerOptions& options) {
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(map->options());
  if (!engine.ok()) return engine.status();
  try {
    return std::make_shared<MapWorker>(std::move(name), std::move(map), std::move(*engine), std::move(writer), store,
                                       options);
  } catch (const std::system_error& e) {
    return absl::ResourceExhaustedError(
        absl::StrCat("the system refused the map's worker thread (", e.what(),
                     "; a task limit such as docker --pids-limit or TasksMax?); try again when other maps unload"));
  }
}

MapWorker::MapWorker(std::string name, std::unique_ptr<Map> map, std::unique_ptr<Engine> engine,
                     std::unique_ptr<storage::MapWriter> writer, storage::MapStore& store,
                     const WorkerOptions& options)
    : name_(std::move(name)),
      options_(map->options()),
      worker_options_(options),
      store_(store),
      map_(std::move(map)),
      engine_(std::move(engine)),
      writer_(std::move(writer)),
      thresholds_(ThresholdsOf(*map_)),
      thread_([this] { Loop(); }) {}

MapWorker::ThresholdsNow MapWorker::thresholds() const {
  std::lock_guard lock(thresholds_mu_);
  return thresholds_;
}

MapWorker::~MapWorker() {
  {
    std::lock_guard lock(mu_);
    stopping_ = true;
  }
  cv_.notify_one();
  thread_.join();
}

void MapWorker::Enqueue(Task task) {
  {
    std::lock_guard lock(mu_);
    tasks_.push_back(std::move(task));
  }
  cv_.notify_one();
}

void MapWorker::Attach(std::shared_ptr<WorkerSession> session, v1::StreamResponse opened) {
  ++sessions_;
  Post([session = std::move(session), opened = std::move(opened)](MapWorker& w) mutable {
    w.attached_.push_back(session);
    if (session->resume_state) {
      absl::StatusOr<Agent> agent = AgentFromState(*session->resume_state, w.options_, w.map_->templates().size(),
                                                   w.map_->graph().size());
      session->resume_state.reset();
      if (!agent.ok()) {
        w.End(session, absl::FailedPreconditionError(absl::StrCat("the saved state to resume does not fit the map: ",
                                                                  agent.status().message())),
              false);
        return;
      }
      session->agent = std::move(*agent);
    } else {
      session->agent = w.engine_->NewAgent();
    }
    opened.mutable_opened()->set_landmarks(w.map_->templates().size());
    opened.mutable_opened()->set_experiences(w.map_->graph().size());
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
      std::unique_lock lock(mu_);
      cv_.wait(lock, [&] { return stopping_ || !tasks_.empty(); });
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
    if (frames_since_checkpoint_ >= worker_options_.checkpoint_every_frames) {
      if (absl::Status s = Checkpoint(); !s.ok()) {
        // The frames are committed; only moved poses and agent states wait for the next try.
        frames_since_checkpoint_ = worker_options_.checkpoint_every_frames / 2;
      }
    }
  }
  // Shutting down: nothing may be left attached.
  for (const auto& session : std::vector(attached_)) {
    End(session, absl::UnavailableError("the server is shutting down"), false);
  }
  (void)Checkpoint();
}

void MapWorker::Apply(FrameTask& task) {
  WorkerSession& session = *task.session;
  if (session.ended) return;
  absl::StatusOr<Frame> frame = ToEngineFrame(task.frame, worker_options_.max_image_pixels, decoded_);
  absl::Status status = frame.status();
  const bool mapping = session.mode == storage::SessionMode::kMapping;
  if (status.ok()) {
    const uint64_t number = session.agent.frames;
    status = mapping ? engine_->Step(*map_, session.agent, *frame, &result_)
                     : engine_->Localize(*map_, session.agent, *frame, &result_);
    if (status.ok() && mapping) writer_->Record(session.id, number, result_);
  }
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
  v1::StreamResponse response;
  *response.mutable_pose() = ToPoseUpdate(task.frame.seq(), result_);
  pending_.push_back(Reply{task.session, std::move(response)});
  if (mapping) ++frames_since_checkpoint_;
}

void MapWorker::Flush() {
  if (pending_.empty()) return;
  absl::Status committed = writer_->Commit(*map_);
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
  if (map_->adaptive_thresholds() != nullptr) {
    std::lock_guard lock(thresholds_mu_);
    thresholds_ = ThresholdsOf(*map_);
  }
  for (Reply& reply : pending_) {
    if (!reply.session->ended) reply.session->sink->OnResponse(std::move(reply.response));
  }
  pending_.clear();
}

absl::Status MapWorker::Checkpoint() {
  std::vector<v1::AgentState> states;
  std::vector<storage::SessionCheckpoint> checkpoints;
  states.reserve(attached_.size());
  for (const auto& session : attached_) states.push_back(AgentToState(session->agent));
  for (size_t i = 0; i < attached_.size(); ++i) checkpoints.push_back({attached_[i]->id, &states[i]});
  absl::Status s = writer_->Checkpoint(*map_, checkpoints);
  if (s.ok()) frames_since_checkpoint_ = 0;
  return s;
}

absl::Status MapWorker::SolveAndCheckpoint() {
  map_->SolveKeptPoses();
  return Checkpoint();
}

void MapWorker::End(const std::shared_ptr<WorkerSession>& session, const absl::Status& status, bool cleanly) {
  if (session->ended) return;
  session->ended = true;
  Flush();
  // The map as kept gets the least-squares poses of everything mapped so far.
  if (session->mode == storage::SessionMode::kMapping) map_->SolveKeptPoses();
  const v1::AgentState state = AgentToState(session->agent);
  const storage::SessionCheckpoint checkpoint{session->id, &state};
  absl::Status saved = writer_->Checkpoint(*map_, {&checkpoint, 1});
  if (saved.ok()) saved = store_.CloseSession(name_, session->id, &state, cleanly && !session->abandoned);
  attached_.erase(std::remove(attached_.begin(), attached_.end(), session), attached_.end());
  --sessions_;
  absl::Status final_status = status;
  if (final_status.ok() && !saved.ok()) {
    final_status = absl::Status(saved.code(), absl::StrCat("closing the session: ", saved.message()));
  }
  if (final_status.ok()) {
    spdlog::info("map '{}': session {} ({}, {}) ended after {} frames; map has {} landmarks, {} experiences", name_,
                 session->id, ForLog(session->client_name), storage::SessionModeName(session->mode), session->agent.frames,
                 map_->templates().size(), map_->graph().size());
  } else {
    spdlog::warn("map '{}': session {} ({}) ended after {} frames: {}", name_, session->id,
                 ForLog(session->client_name), session->agent.frames, ForLog(final_status));
  }
  session->sink->OnEnded(final_status);
}

}  // namespace ratslam::server
