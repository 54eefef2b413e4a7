// The fixture of the server tests: a real server on 127.0.0.1 (port 0) over a SQLite file
// in a temp folder, driven through the MapClient library, and the demo loop's frames.
#ifndef RATSLAM_TESTS_SERVER_SERVER_FIXTURE_H_
#define RATSLAM_TESTS_SERVER_SERVER_FIXTURE_H_

#include <cstring>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "client/map_client.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/server.h"
#include "storage/sqlite_map_store.h"
#include "tests/server/wire_frames.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::server::testing {

using ::ratslam::server::testing::WireFrame;
using storage::testing::AdaptiveLoopOptions;
using storage::testing::LoopFrames;
using storage::testing::LoopOptions;
using storage::testing::StoredFrame;

inline storage::OpenOptions ReadOnlyStore() {
  storage::OpenOptions options;
  options.read_only = true;
  return options;
}

inline bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// The demo loop's config with fixed thresholds, or with adaptive ones.
inline RatSlamOptions RuleOptions(bool adaptive) { return adaptive ? AdaptiveLoopOptions() : LoopOptions(); }

// What the engine gives offline for the loop's frames.
inline const std::vector<FrameResult>& OfflineResults(bool adaptive = false) {
  static const std::vector<FrameResult>* results[2] = {nullptr, nullptr};
  if (results[adaptive] == nullptr) {
    auto* out = new std::vector<FrameResult>();
    auto engine = std::move(*Engine::Create(RuleOptions(adaptive)));
    auto map = engine->NewMap();
    Agent agent = engine->NewAgent();
    FrameResult r;
    for (const StoredFrame& f : LoopFrames()) {
      EXPECT_TRUE(engine->Step(*map, agent, f.frame(), &r).ok());
      out->push_back(r);
    }
    results[adaptive] = out;
  }
  return *results[adaptive];
}

inline void ExpectSameAsOffline(const v1::PoseUpdate& got, size_t i, bool adaptive = false) {
  const FrameResult& want = OfflineResults(adaptive)[i];
  ASSERT_TRUE(SameBits(got.pose().x(), want.pose.x) && SameBits(got.pose().y(), want.pose.y) &&
              SameBits(got.pose().theta(), want.pose.theta))
      << "frame " << i << ": (" << got.pose().x() << ", " << got.pose().y() << ") offline (" << want.pose.x << ", "
      << want.pose.y << ")";
  ASSERT_EQ(got.has_experience_id(), want.experience_id.has_value()) << i;
  if (want.experience_id) {
    ASSERT_EQ(got.experience_id(), *want.experience_id) << i;
  }
  ASSERT_EQ(got.loop_closure(), want.loop_closure) << i;
  if (want.landmark.id != kNoId) {
    ASSERT_EQ(got.landmark().id(), want.landmark.id) << i;
  }
}

class ServerTest : public storage::testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    config_.set_listen("127.0.0.1:0");
    config_.set_db(Path("maps.db"));
    *config_.mutable_default_options() = LoopOptions();
  }

  // The server stops before its folder goes: it may still be removing a finished call's
  // scratch file when the test's last reply arrives.
  void TearDown() override {
    client_.reset();
    server_.reset();
    TempDirTest::TearDown();
  }

  void StartServer() {
    absl::StatusOr<std::unique_ptr<Server>> server = Server::Start(config_);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    client_ = Connect({});
  }

  // Starts the server with a read-write and a read-only token; a client with each.
  std::pair<std::unique_ptr<client::MapClient>, std::unique_ptr<client::MapClient>> StartServerWithTwoTokens() {
    std::ofstream(Path("token")) << "read-write-token\n";
    std::ofstream(Path("ro-token")) << "read-only-token\n";
    config_.set_access_token_file(Path("token"));
    config_.set_read_only_token_file(Path("ro-token"));
    StartServer();
    client::ClientOptions rw, ro;
    rw.access_token = "read-write-token";
    ro.access_token = "read-only-token";
    return {Connect(rw), Connect(ro)};
  }

  std::unique_ptr<client::MapClient> Connect(const client::ClientOptions& options) {
    auto connected = client::MapClient::Connect(server_->address(), options);
    EXPECT_TRUE(connected.ok()) << connected.status();
    return std::move(*connected);
  }

  // On a database that takes no writes (full, or read-only): statistics and Localize
  // answer; a localisation stream is answered if it can open (recording its session is
  // itself a write, and then it is refused with `refused`), and saving its state at the
  // end may fail the same way.
  void ExpectReadsWhileUnwritable(const std::string& map,
                                  absl::StatusCode refused = absl::StatusCode::kResourceExhausted) {
    EXPECT_TRUE(client_->GetMapStats(map).ok());
    absl::StatusOr<v1::LocalizeResponse> found = client_->Localize(map, WireFrame(60, LoopFrames()[60]).image());
    ASSERT_TRUE(found.ok()) << found.status();
    EXPECT_EQ(found->status(), v1::LocalizeResponse::STATUS_FOUND);
    auto viewer = client_->OpenSession(Open(map, "viewer", v1::OpenSession::MODE_LOCALIZATION));
    if (!viewer.ok()) {
      EXPECT_EQ(viewer.status().code(), refused) << viewer.status();
      return;
    }
    absl::Status finished;
    EXPECT_EQ(StreamFrames(**viewer, 0, 20, &finished).size(), 20u);
    if (!finished.ok()) {
      EXPECT_EQ(finished.code(), refused) << finished;
      EXPECT_THAT(finished.message(), ::testing::HasSubstr("closing the session"));
    }
  }

  // Maps noise frames (every one a new landmark) onto `map` until the stream ends, which a
  // full disk makes it do; returns how it ended and the largest landmark id reported.
  std::pair<absl::Status, int64_t> FillWithNoise(const std::string& map, uint64_t seed) {
    const std::vector<StoredFrame> noise = storage::testing::NoiseFrames(4000, 160, 60, seed);
    auto filler = client_->OpenSession(Open(map, "filler"));
    if (!filler.ok()) return {filler.status(), -1};
    std::thread sender([&] {
      for (size_t i = 0; i < noise.size(); ++i) {
        if (!(*filler)->Send(WireFrame(i, noise[i]))) break;
      }
      (*filler)->CloseSend();
    });
    int64_t max_reported = -1;
    v1::PoseUpdate update;
    while ((*filler)->Receive(&update)) {
      if (update.landmark().kind() == v1::LandmarkEvent::KIND_CREATED) {
        max_reported = std::max(max_reported, static_cast<int64_t>(update.landmark().id()));
      }
    }
    sender.join();
    return {(*filler)->Finish(), max_reported};
  }

  // Maps frames [begin, end) of the loop onto map "loop" as client "mapper" (resuming
  // after the first run); how the stream ended, or INTERNAL if replies went missing.
  absl::Status MapLoop(size_t begin, size_t end) {
    auto mapper = client_->OpenSession(Open("loop", "mapper", v1::OpenSession::MODE_MAPPING, /*resume=*/begin > 0));
    if (!mapper.ok()) return mapper.status();
    absl::Status finished;
    const size_t replies = StreamFrames(**mapper, begin, end, &finished).size();
    if (finished.ok() && replies != end - begin) return absl::InternalError("replies missing");
    return finished;
  }

  // The database at `path` passes SQLite's and our own checks.
  static void ExpectTheFileChecks(const std::string& path) {
    auto store = std::move(*storage::OpenSqliteMapStore(path, ReadOnlyStore()));
    absl::StatusOr<storage::CheckReport> report = store->Check();
    ASSERT_TRUE(report.ok()) << report.status();
    EXPECT_TRUE(report->ok()) << report->problems.front();
  }

  static v1::OpenSession Open(const std::string& map, const std::string& client,
                              v1::OpenSession::Mode mode = v1::OpenSession::MODE_MAPPING, bool resume = false) {
    v1::OpenSession open;
    open.set_map(map);
    open.set_client_name(client);
    open.set_mode(mode);
    open.set_resume(resume);
    return open;
  }

  // Streams frames [begin, end) of the loop, pipelined (a sender thread), and returns the
  // replies in order; `finish` receives how the stream ended.
  std::vector<v1::PoseUpdate> StreamFrames(client::Session& session, size_t begin, size_t end,
                                           absl::Status* finish = nullptr, bool close = true) {
    std::thread sender([&] {
      // Alternately copied and lent (Send(const Frame&), Send(Frame*)): both must arrive
      // whole, and a lent frame comes back as it was.
      for (size_t i = begin; i < end; ++i) {
        v1::Frame frame = WireFrame(i, LoopFrames()[i]);
        if (i % 2 == 0) {
          if (!session.Send(frame)) break;
        } else {
          const size_t bytes = frame.image().data().size();
          if (!session.Send(&frame)) break;
          EXPECT_EQ(frame.image().data().size(), bytes);
          EXPECT_EQ(frame.seq(), i);
        }
      }
      if (close) session.CloseSend();
    });
    std::vector<v1::PoseUpdate> replies;
    v1::PoseUpdate update;
    while (replies.size() < end - begin && session.Receive(&update)) replies.push_back(update);
    sender.join();
    if (close) {
      while (session.Receive(&update)) replies.push_back(update);
      absl::Status s = session.Finish();
      if (finish != nullptr) {
        *finish = s;
      } else {
        EXPECT_TRUE(s.ok()) << s;
      }
    }
    return replies;
  }

  v1::ServerConfig config_;
  std::unique_ptr<Server> server_;
  std::unique_ptr<client::MapClient> client_;
};

}  // namespace ratslam::server::testing

#endif  // RATSLAM_TESTS_SERVER_SERVER_FIXTURE_H_
