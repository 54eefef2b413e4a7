#include "server/map_worker.h"

#include <algorithm>
#include <cmath>
#include <system_error>
#include <utility>

#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "server/frames.h"
#include "server/map_content.h"
#include "server/status.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {

namespace {

v1::OpenSession::Mode WireMode(storage::SessionMode mode) {
  return mode == storage::SessionMode::kMapping ? v1::OpenSession::MODE_MAPPING : v1::OpenSession::MODE_LOCALIZATION;
}

MapWorker::ThresholdsNow ThresholdsOf(const Map& map) {
  const AdaptiveThresholds* adaptive = map.adaptive_thresholds();
  return {map.thresholds(), adaptive ? adaptive->samples() : 0};
}

}  // namespace

absl::StatusOr<std::shared_ptr<MapWorker>> MapWorker::Start(std::unique_ptr<storage::LiveMap> live,
                                                            const WorkerOptions& options,
                                                            std::shared_ptr<MapWatchers> watchers) {
  if (watchers == nullptr) watchers = std::make_shared<MapWatchers>();
  try {
    return std::make_shared<MapWorker>(std::move(live), options, std::move(watchers));
  } catch (const std::system_error& e) {
    return absl::ResourceExhaustedError(
        absl::StrCat("the system refused the map's worker thread (", e.what(),
                     "; a task limit such as docker --pids-limit or TasksMax?); try again when other maps unload"));
  }
}

MapWorker::MapWorker(std::unique_ptr<storage::LiveMap> live, const WorkerOptions& options,
                     std::shared_ptr<MapWatchers> watchers)
    : name_(live->name()),
      options_(live->map().options()),
      worker_options_(options),
      live_(std::move(live)),
      watchers_(std::move(watchers)),
      told_experiences_(live_->map().graph().size()),
      told_links_(static_cast<uint32_t>(live_->map().graph().links().size())),
      told_landmarks_(live_->map().templates().size()),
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
    w.NoteSessionChange(*session, true);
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
    Publish();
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
    // The engine names the frame's field it refused; whatever names none is the frame's.
    status = WithFieldPrefix(WithMessagePrefix(status, absl::StrCat("frame ", task.frame.seq(), ": ")), "frame.");
    End(task.session, NamingField(status, "frame", "the map's engine refused the frame"), false);
    return;
  }
  if (result_.new_template || result_.new_experience || result_.new_link || result_.relaxed) watchers_->CountChange();
  v1::StreamResponse response;
  *response.mutable_pose() = ToPoseUpdate(task.frame.seq(), result_);
  if (watchers_->watched()) {
    // The session's latest pose replaces an earlier one of the same event.
    const auto sessions = event_.mutable_sessions();
    auto it = std::find_if(sessions->begin(), sessions->end(),
                           [&](const v1::SessionPose& p) { return p.session_id() == session.id(); });
    v1::SessionPose* pose = it != sessions->end() ? &*it : event_.add_sessions();
    const v1::PoseUpdate& update = response.pose();
    pose->set_session_id(session.id());
    pose->set_client_name(session.opened.session.client_name);
    pose->set_mode(WireMode(session.mode()));
    *pose->mutable_pose() = update.pose();
    if (update.has_experience_id()) {
      pose->set_experience_id(update.experience_id());
    } else {
      pose->clear_experience_id();
    }
    *pose->mutable_landmark() = update.landmark();
    pose->set_loop_closure(update.loop_closure());
    pose->set_seq(update.seq());
    pose->set_localisation(update.localisation());
    pose->set_confidence(update.confidence());
  }
  pending_.push_back(Reply{task.session, std::move(response)});
}

void MapWorker::Flush() {
  if (pending_.empty()) return;
  const auto commit_began = std::chrono::steady_clock::now();
  absl::Status committed = live_->Commit();
  if (Metrics* metrics = worker_options_.metrics) {
    metrics->commit_seconds.With({committed.ok() ? "ok" : "failed"})
        .Observe(std::chrono::duration<double>(std::chrono::steady_clock::now() - commit_began).count());
    if (!committed.ok()) {
      metrics->store_errors.With({CodeName(static_cast<grpc::StatusCode>(committed.code()))}).Increment();
    }
    if (absl::IsAborted(committed)) metrics->lease_takeovers.With({}).Increment();
  }
  if (absl::IsAborted(committed)) {
    lost_ = true;
    committed = absl::UnavailableError(absl::StrCat("another server took map '", name_, "' over (", committed.message(),
                                                    "); reconnect and resume, and it serves the map"));
  }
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
  NoteSessionChange(*session, false);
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

void MapWorker::NoteSessionChange(const WorkerSession& session, bool opened) {
  if (!watchers_->watched()) return;
  v1::SessionChange* change = event_.add_session_changes();
  change->set_session_id(session.id());
  change->set_client_name(session.opened.session.client_name);
  change->set_mode(WireMode(session.mode()));
  change->set_opened(opened);
}

void MapWorker::Publish() {
  const Map& map = live_->map();
  const auto experiences = map.graph().experiences();
  const auto links = static_cast<uint32_t>(map.graph().links().size());
  const uint32_t landmarks = map.templates().size();
  if (!watchers_->watched()) {
    // Nobody to tell: what a watcher joining later needs comes from GetMapGraph.
    watching_ = false;
    told_poses_.clear();
    event_.Clear();
    told_experiences_ = static_cast<uint32_t>(experiences.size());
    told_links_ = links;
    told_landmarks_ = landmarks;
    return;
  }
  if (!watching_) {
    watching_ = true;
    told_poses_.clear();
    for (uint32_t id = 0; id < told_experiences_; ++id) {
      told_poses_.push_back({experiences[id].x, experiences[id].y, experiences[id].th});
    }
  }
  // Moves too small to see are not worth a message: a relaxed graph moves every pose a
  // little on every frame.
  static constexpr double kMovedMetres = 1e-3, kMovedRadians = 1e-3;
  for (uint32_t id = 0; id < told_experiences_; ++id) {
    const Experience& e = experiences[id];
    Pose2D& told = told_poses_[id];
    if (std::abs(e.x - told.x) > kMovedMetres || std::abs(e.y - told.y) > kMovedMetres ||
        std::abs(e.th - told.theta) > kMovedRadians) {
      told = {e.x, e.y, e.th};
      event_.add_moved_ids(id);
      event_.add_moved_x(e.x);
      event_.add_moved_y(e.y);
      event_.add_moved_theta(e.th);
    }
  }
  for (; told_experiences_ < experiences.size(); ++told_experiences_) {
    ToGraphExperience(map, told_experiences_, event_.add_new_experiences());
    const Experience& e = experiences[told_experiences_];
    told_poses_.push_back({e.x, e.y, e.th});
  }
  for (; told_links_ < links; ++told_links_) ToGraphLink(map, told_links_, event_.add_new_links());
  for (; told_landmarks_ < landmarks; ++told_landmarks_)
    ToGraphLandmark(map, told_landmarks_, event_.add_new_landmarks());
  if (event_.new_experiences_size() + event_.new_links_size() + event_.new_landmarks_size() + event_.moved_ids_size() +
          event_.sessions_size() + event_.session_changes_size() ==
      0) {
    return;
  }
  event_.set_map_version(watchers_->version());
  v1::MapStats* stats = event_.mutable_stats();
  stats->set_landmarks(landmarks);
  stats->set_experiences(experiences.size());
  stats->set_links(links);
  stats->set_open_sessions(attached_.size());
  const ThresholdsNow now = ThresholdsOf(map);
  stats->set_create_threshold(now.thresholds.create);
  stats->set_recognize_threshold(now.thresholds.recognize);
  stats->set_adaptive_thresholds(map.adaptive_thresholds() != nullptr);
  stats->set_threshold_samples(now.samples);
  stats->set_places(map.places().size());
  // Moved out whole (protobuf's move swaps): the watchers share it as it is.
  watchers_->Publish(std::make_shared<const v1::MapEvent>(std::move(event_)));
  event_.Clear();
}

}  // namespace ratslam::server
