#include "ros_bridge/bridge.h"

#include <chrono>
#include <cmath>
#include <deque>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/map_client.h"
#include "common/mutex.h"

namespace ratslam::ros_bridge {
namespace {

using Clock = std::chrono::steady_clock;

// A frame waiting to be sent: its image and the motion since the frame before it.
struct Pending {
  double stamp = 0;
  BridgeImage image;
  double dx = 0, dtheta = 0;
  bool has_odometry = false;
};

v1::Image ToWire(BridgeImage&& image) {
  v1::Image out;
  switch (image.encoding) {
    case BridgeImage::Encoding::kJpegOrPng:
      out.set_encoding(v1::Image::ENCODING_PNG_OR_JPEG);
      break;
    case BridgeImage::Encoding::kGray8:
      out.set_encoding(v1::Image::ENCODING_GRAY8);
      break;
    case BridgeImage::Encoding::kBgr8:
      out.set_encoding(v1::Image::ENCODING_BGR8);
      break;
    case BridgeImage::Encoding::kRgb8:
      out.set_encoding(v1::Image::ENCODING_RGB8);
      break;
  }
  if (image.encoding != BridgeImage::Encoding::kJpegOrPng) {
    out.set_width(image.width);
    out.set_height(image.height);
  }
  *out.mutable_data() = std::move(image.data);
  return out;
}

BridgePose FromWire(const v1::PoseUpdate& u, double stamp) {
  BridgePose p;
  p.stamp = stamp;
  p.seq = u.seq();
  p.x = u.pose().x();
  p.y = u.pose().y();
  p.theta = u.pose().theta();
  if (u.has_experience_id()) p.experience = u.experience_id();
  switch (u.landmark().kind()) {
    case v1::LandmarkEvent::KIND_MATCHED:
      p.landmark = BridgePose::Landmark::kMatched;
      break;
    case v1::LandmarkEvent::KIND_CREATED:
      p.landmark = BridgePose::Landmark::kCreated;
      break;
    default:
      p.landmark = BridgePose::Landmark::kNone;
  }
  p.landmark_id = u.landmark().id();
  p.distance = u.landmark().distance();
  p.loop_closure = u.loop_closure();
  p.new_experience = u.new_experience();
  return p;
}

}  // namespace

struct Bridge::State {
  BridgeOptions options;
  BridgeCallbacks callbacks;

  mutable Mutex mu;
  CondVar wake;
  bool stopping ABSL_GUARDED_BY(mu) = false;
  // OpenRatSLAM's pairing, as messages arrive.
  std::optional<double> last_odometry_stamp ABSL_GUARDED_BY(mu);
  double open_dx ABSL_GUARDED_BY(mu) = 0;  // since the last image
  double open_dtheta ABSL_GUARDED_BY(mu) = 0;
  bool has_odometry ABSL_GUARDED_BY(mu) = false;
  std::optional<double> last_image_stamp ABSL_GUARDED_BY(mu);
  std::deque<Pending> queue ABSL_GUARDED_BY(mu);
  // Motion of frames dropped before they were sent, for the next one sent.
  double carried_dx ABSL_GUARDED_BY(mu) = 0;
  double carried_dtheta ABSL_GUARDED_BY(mu) = 0;
  Counters counters ABSL_GUARDED_BY(mu);

  // The worker thread's own, across sessions.
  std::optional<double> last_sent;  // the stamp of the last frame the server answered
  uint64_t seq = 0;
  Clock::time_point last_graph = Clock::now() - std::chrono::hours(1);
  bool graph_dirty = true;

  std::thread worker;

  void Status(const std::string& text) const {
    if (callbacks.on_status) callbacks.on_status(text);
  }

  // Sleeps `seconds` unless stopped first; false when stopping.
  bool Pause(double seconds) {
    MutexLock lock(&mu);
    const absl::Time until = absl::Now() + absl::Seconds(seconds);
    while (!stopping && wake.WaitWithTimeout(&mu, until - absl::Now())) {
    }
    return !stopping;
  }

  void Run() {
    client::ClientOptions client_options;
    client_options.access_token = options.access_token;
    client_options.tls_ca_file = options.tls_ca_file;
    // gRPC's own wait before it tries a server again after a failed connection grows from
    // 1 s to 2 minutes (measured here: a 1 s outage cost 3-8 s): a robot wants its server
    // back as soon as it is.
    client_options.max_reconnect_backoff_ms = static_cast<int>(std::ceil(options.reconnect_seconds * 1000));
    absl::StatusOr<std::unique_ptr<client::MapClient>> connected =
        client::MapClient::Connect(options.server, client_options);
    if (!connected.ok()) {  // a CA file that cannot be read: no retry helps
      Status(absl::StrCat("cannot connect to ", options.server, ": ", client::StatusText(connected.status())));
      return;
    }
    client::MapClient& client = **connected;
    bool resume = options.resume;
    while (true) {
      {
        MutexLock lock(&mu);
        if (stopping) return;
      }
      v1::OpenSession open;
      open.set_map(options.map);
      open.set_mode(options.localization ? v1::OpenSession::MODE_LOCALIZATION : v1::OpenSession::MODE_MAPPING);
      open.set_client_name(options.client_name);
      open.set_resume(resume);
      open.set_create_if_missing(options.create_if_missing && !options.localization);
      absl::StatusOr<std::unique_ptr<client::Session>> session = client.OpenSession(open);
      if (!session.ok()) {
        Status(absl::StrCat("no session on ", options.server, " (", client::StatusText(session.status()),
                            "); trying again in ", options.reconnect_seconds, " s"));
        if (!Pause(options.reconnect_seconds)) return;
        continue;
      }
      resume = true;  // from now on, every session continues the one before
      {
        MutexLock lock(&mu);
        ++counters.sessions;
      }
      const v1::SessionOpened& opened = (*session)->opened();
      Status(absl::StrFormat(
          "session %d on map '%s'%s (%d landmarks, %d experiences)", opened.session_id(), options.map,
          opened.resumed_from() ? absl::StrFormat(", resuming session %d", opened.resumed_from()) : std::string(),
          opened.landmarks(), opened.experiences()));
      absl::Status ended = Stream(**session, client);
      if (ended.ok()) return;  // stopped, and the session closed cleanly
      Status(absl::StrCat("the session ended: ", client::StatusText(ended), "; reconnecting in ",
                          options.reconnect_seconds, " s"));
      if (!Pause(options.reconnect_seconds)) return;
    }
  }

  // Sends frames until stopped (OK once the session has closed cleanly) or the stream fails.
  absl::Status Stream(client::Session& session, client::MapClient& client) {
    while (true) {
      Pending next;
      bool have = false;
      double carried_dx_now = 0, carried_dtheta_now = 0;
      bool stop = false;
      {
        MutexLock lock(&mu);
        const absl::Time until = absl::Now() + absl::Seconds(options.graph_seconds);
        while (!stopping && queue.empty() && wake.WaitWithTimeout(&mu, until - absl::Now())) {
        }
        stop = stopping;
        if (!stop && !queue.empty()) {
          have = true;
          next = std::move(queue.front());
          queue.pop_front();
          carried_dx_now = std::exchange(carried_dx, 0);
          carried_dtheta_now = std::exchange(carried_dtheta, 0);
        }
      }
      if (stop) {
        session.CloseSend();
        v1::PoseUpdate rest;
        while (session.Receive(&rest)) {
        }
        return session.Finish();
      }
      if (have) {
        v1::Frame frame;
        frame.set_seq(++seq);
        frame.set_timestamp(next.stamp);
        *frame.mutable_image() = ToWire(std::move(next.image));
        if (next.has_odometry) {
          const double dt = last_sent ? next.stamp - *last_sent : 0;
          const double dx = carried_dx_now + next.dx, dtheta = carried_dtheta_now + next.dtheta;
          frame.mutable_odometry()->set_v_trans(dt > 0 ? dx / dt : 0);
          frame.mutable_odometry()->set_v_rot(dt > 0 ? dtheta / dt : 0);
        }
        v1::PoseUpdate update;
        if (!session.Send(&frame) || !session.Receive(&update)) {
          // Not answered: its motion goes into the next frame, which follows the last answered.
          MutexLock lock(&mu);
          carried_dx += carried_dx_now + next.dx;
          carried_dtheta += carried_dtheta_now + next.dtheta;
          const absl::Status ended = session.Finish();
          return ended.ok() ? absl::UnavailableError("the server ended the stream") : ended;
        }
        last_sent = next.stamp;
        {
          MutexLock lock(&mu);
          ++counters.answered;
        }
        if (update.new_experience() || update.loop_closure() ||
            update.landmark().kind() == v1::LandmarkEvent::KIND_CREATED) {
          graph_dirty = true;
        }
        if (callbacks.on_pose) callbacks.on_pose(FromWire(update, next.stamp));
      }
      if (graph_dirty && callbacks.on_graph &&
          Clock::now() - last_graph >= std::chrono::duration<double>(options.graph_seconds)) {
        absl::StatusOr<v1::MapGraph> graph = client.GetMapGraph(options.map);
        last_graph = Clock::now();
        if (graph.ok()) {
          graph_dirty = false;
          BridgeGraph out;
          for (const v1::GraphExperience& e : graph->experiences()) {
            out.experiences.push_back({e.id(), e.pose().x(), e.pose().y(), e.pose().theta()});
          }
          for (const v1::GraphLink& l : graph->links()) out.links.emplace_back(l.from(), l.to());
          callbacks.on_graph(out);
        } else {
          Status(absl::StrCat("no map graph: ", client::StatusText(graph.status())));
        }
      }
    }
  }
};

absl::Status Bridge::Validate(const BridgeOptions& o) {
  if (o.map.empty()) return absl::InvalidArgumentError("the bridge needs a map (~map)");
  if (o.server.empty()) return absl::InvalidArgumentError("the bridge needs a server address (~server)");
  if (!(o.reconnect_seconds > 0) || !(o.graph_seconds > 0)) {
    return absl::InvalidArgumentError("~reconnect_seconds and ~graph_seconds must be positive");
  }
  if (o.max_queued == 0) return absl::InvalidArgumentError("~max_queued must be at least 1");
  return absl::OkStatus();
}

Bridge::Bridge(BridgeOptions options, BridgeCallbacks callbacks) : state_(std::make_unique<State>()) {
  state_->options = std::move(options);
  state_->callbacks = std::move(callbacks);
  state_->worker = std::thread([s = state_.get()] { s->Run(); });
}

Bridge::~Bridge() {
  {
    MutexLock lock(&state_->mu);
    state_->stopping = true;
  }
  state_->wake.SignalAll();
  state_->worker.join();
}

void Bridge::Odometry(double stamp, double v_trans, double v_rot) {
  if (!std::isfinite(stamp) || !std::isfinite(v_trans) || !std::isfinite(v_rot)) return;
  State& s = *state_;
  MutexLock lock(&s.mu);
  if (s.last_odometry_stamp) {
    const double dt = stamp - *s.last_odometry_stamp;
    if (dt > 0) {
      s.open_dx += v_trans * dt;
      s.open_dtheta += v_rot * dt;
    }
  }
  if (!s.last_odometry_stamp || stamp > *s.last_odometry_stamp) s.last_odometry_stamp = stamp;
  s.has_odometry = true;
}

void Bridge::Image(double stamp, BridgeImage image) {
  {
    State& s = *state_;
    MutexLock lock(&s.mu);
    ++s.counters.images;
    if (!std::isfinite(stamp) || (s.last_image_stamp && !(stamp > *s.last_image_stamp))) {
      ++s.counters.dropped;
      return;
    }
    s.last_image_stamp = stamp;
    Pending p;
    p.stamp = stamp;
    p.image = std::move(image);
    p.dx = std::exchange(s.open_dx, 0);
    p.dtheta = std::exchange(s.open_dtheta, 0);
    p.has_odometry = s.has_odometry;
    s.queue.push_back(std::move(p));
    while (s.queue.size() > s.options.max_queued) {
      // The oldest waits longest: its motion goes to the next frame.
      s.carried_dx += s.queue.front().dx;
      s.carried_dtheta += s.queue.front().dtheta;
      s.queue.pop_front();
      ++s.counters.dropped;
    }
  }
  state_->wake.SignalAll();
}

Bridge::Counters Bridge::counters() const {
  MutexLock lock(&state_->mu);
  return state_->counters;
}

}  // namespace ratslam::ros_bridge
