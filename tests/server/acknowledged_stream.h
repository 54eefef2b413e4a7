// A mapping client as the crash and failover tests drive one: it streams laps of the loop
// until the stream breaks, and remembers what it was told was created.
#ifndef RATSLAM_TESTS_SERVER_ACKNOWLEDGED_STREAM_H_
#define RATSLAM_TESTS_SERVER_ACKNOWLEDGED_STREAM_H_

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <thread>

#include "absl/status/status.h"
#include "client/map_client.h"
#include "tests/server/wire_frames.h"
#include "tests/storage/store_test_util.h"

namespace ratslam::server::testing {

// What one client was told: the largest landmark and experience ids reported as created,
// and how its stream ended.
struct Acknowledged {
  int64_t max_template = -1;
  int64_t max_experience = -1;
  size_t replies = 0;
  bool opened = false;
  std::optional<uint32_t> resumed_from;
  absl::Status finished;
};

// Streams `laps` laps of the loop from frame `first` until the stream breaks (a kill) or
// the laps end; with `resume`, the session continues the client's last saved state.
// `on_reply`, when given, sees the number of replies so far after each; `pace`, when not
// zero, is the time between frames, as a camera sends them.
inline Acknowledged Stream(const std::string& address, const std::string& map, const std::string& client_name,
                           size_t first, int laps, bool resume = false,
                           const std::function<void(size_t)>& on_reply = nullptr,
                           std::chrono::milliseconds pace = std::chrono::milliseconds(0)) {
  const auto& frames = storage::testing::LoopFrames();
  Acknowledged acked;
  auto client = client::MapClient::Connect(address, {});
  if (!client.ok()) {
    acked.finished = client.status();
    return acked;
  }
  v1::OpenSession open;
  open.set_map(map);
  open.set_mode(v1::OpenSession::MODE_MAPPING);
  open.set_client_name(client_name);
  open.set_resume(resume);
  auto session = (*client)->OpenSession(open);
  if (!session.ok()) {
    acked.finished = session.status();
    return acked;
  }
  acked.opened = true;
  if ((*session)->opened().resumed_from() != 0) acked.resumed_from = (*session)->opened().resumed_from();
  std::thread sender([&] {
    const double lap_time = frames.back().timestamp + 0.2;
    uint64_t seq = 1;
    for (int lap = 0; lap < laps; ++lap) {
      for (size_t i = lap == 0 ? first : 0; i < frames.size(); ++i, ++seq) {
        v1::Frame frame = WireFrame(seq, frames[i]);
        frame.set_timestamp(frame.timestamp() + lap * lap_time);
        if (!(*session)->Send(frame)) {
          lap = laps;
          break;
        }
        if (pace.count() > 0) std::this_thread::sleep_for(pace);
      }
    }
    (*session)->CloseSend();
  });
  v1::PoseUpdate update;
  while ((*session)->Receive(&update)) {
    ++acked.replies;
    if (on_reply) on_reply(acked.replies);
    if (update.landmark().kind() == v1::LandmarkEvent::KIND_CREATED) {
      acked.max_template = std::max(acked.max_template, static_cast<int64_t>(update.landmark().id()));
    }
    if (update.new_experience()) {
      acked.max_experience = std::max(acked.max_experience, static_cast<int64_t>(update.experience_id()));
    }
  }
  sender.join();
  acked.finished = (*session)->Finish();  // UNAVAILABLE once the server is killed
  return acked;
}

}  // namespace ratslam::server::testing

#endif  // RATSLAM_TESTS_SERVER_ACKNOWLEDGED_STREAM_H_
