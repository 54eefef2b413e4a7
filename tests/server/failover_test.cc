// Several ratslam-server processes on one PostgreSQL database (docs/scale-out.md), each
// its own process, against a real PostgreSQL: the server writing a map is killed
// (SIGKILL) or paused (SIGSTOP) mid-stream, and the map must pass to another server with
// nothing a client was told lost, and nothing written by the paused one after the
// takeover.
//
// RATSLAM_FAILOVER_TRIALS (default 10) and RATSLAM_FAILOVER_SEED (default 2026) choose the
// kill trials; a failure names its trial and seed.
#include <signal.h>
#include <sys/wait.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <iterator>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/postgres_map_store.h"
#include "tests/postgres_server.h"
#include "tests/server/acknowledged_stream.h"
#include "tests/server/cluster_key.h"
#include "tests/server/server_process.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using storage::testing::LoopOptions;
using testing::Acknowledged;
using testing::ServerProcess;
using testing::Stream;

constexpr uint32_t kLeaseMs = 1000;

uint64_t EnvOr(const char* name, uint64_t fallback) {
  const char* value = std::getenv(name);
  return value != nullptr && *value != '\0' ? std::strtoull(value, nullptr, 10) : fallback;
}

class FailoverTest : public storage::testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (!ratslam::testing::RequirePostgres()) GTEST_SKIP() << "PostgreSQL is not installed";
  }

  // A new database with the maps named (by default "loop"), and a server config on it.
  std::string NewDatabase(const std::string& config_name, uint32_t lease_ms = kLeaseMs,
                          const std::vector<std::string>& maps = {"loop"}, uint32_t checkpoint_every_frames = 50) {
    postgresql_ = storage::testing::NewPostgresDatabase();
    postgresql_.set_writer_lease_ms(lease_ms);
    auto store = storage::OpenPostgresMapStore(postgresql_);
    EXPECT_THAT(store, IsOk());
    if (store.ok()) {
      for (const std::string& map : maps) EXPECT_THAT((*store)->CreateMap(map, LoopOptions()), IsOk());
    }
    const std::string config = Path(config_name);
    std::ofstream(config) << "cluster_key_file: \"" << testing::WriteClusterKey(Path("cluster.key")) << "\"\n"
                          << "store { checkpoint_every_frames: " << checkpoint_every_frames
                          << " postgresql { uri: \"" << postgresql_.uri()
                          << "\" writer_lease_ms: " << lease_ms << " } }\n";
    return config;
  }

  std::optional<ServerProcess> StartServer(const std::string& config, const std::string& name) {
    return ServerProcess::Start(Path(name + ".db"), Path(name + ".log"), {"--config", config});
  }

  std::unique_ptr<storage::MapStore> Store() {
    auto store = storage::OpenPostgresMapStore(postgresql_, "", /*read_only=*/true);
    EXPECT_THAT(store, IsOk());
    return store.ok() ? std::move(*store) : nullptr;
  }

  std::string Snapshot() {
    auto store = Store();
    absl::StatusOr<std::unique_ptr<Map>> map = store->LoadMap("loop");
    EXPECT_THAT(map, IsOk());
    return map.ok() ? (*map)->ToSnapshot().SerializeAsString() : "";
  }

  // The database passes the checks, and `map` holds every landmark and experience up to
  // the largest ids a client was told of (-1: none).
  void ExpectChecksAndKeeps(const std::string& map, int64_t max_template, int64_t max_experience = -1) {
    auto store = Store();
    ASSERT_NE(store, nullptr);
    absl::StatusOr<storage::CheckReport> report = store->Check();
    ASSERT_THAT(report, IsOk());
    EXPECT_TRUE(report->ok()) << report->problems.front();
    absl::StatusOr<std::unique_ptr<Map>> loaded = store->LoadMap(map);
    ASSERT_THAT(loaded, IsOk());
    EXPECT_GT(static_cast<int64_t>((*loaded)->templates().size()), max_template)
        << map << ": landmark " << max_template << " was reported and is missing";
    EXPECT_GT(static_cast<int64_t>((*loaded)->graph().size()), max_experience)
        << map << ": experience " << max_experience << " was reported and is missing";
  }

  v1::PostgresqlOptions postgresql_;
};

// Resumes "robot" on `address` from frame 650 to the lap's end, retrying while the map is
// still held by a server that is gone (its lease has not passed yet).
Acknowledged ResumeWhenTheMapIsFree(const std::string& address, const std::string& client, bool resume) {
  Acknowledged on_other;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  do {
    on_other = Stream(address, "loop", client, 650, 1, resume);
    if (on_other.opened && on_other.finished.ok()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  } while (std::chrono::steady_clock::now() < deadline);
  return on_other;
}

TEST_F(FailoverTest, AKilledWritersMapPassesToAnotherServerWithNothingReportedLost) {
  const uint64_t trials = EnvOr("RATSLAM_FAILOVER_TRIALS", 10);
  const uint64_t seed = EnvOr("RATSLAM_FAILOVER_SEED", 2026);
  for (uint64_t trial = 0; trial < trials; ++trial) {
    SCOPED_TRACE(absl::StrCat("trial ", trial, " (RATSLAM_FAILOVER_SEED=", seed, ")"));
    std::mt19937_64 rng(seed + trial);
    // After the first checkpoint (50 frames), before the frames the resume sends.
    const size_t kill_at = std::uniform_int_distribution<size_t>(60, 600)(rng);
    const std::string config = NewDatabase(absl::StrCat("trial", trial, ".pbtxt"));
    std::optional<ServerProcess> a = StartServer(config, absl::StrCat("a", trial));
    std::optional<ServerProcess> b = StartServer(config, absl::StrCat("b", trial));
    ASSERT_TRUE(a.has_value() && b.has_value()) << "ratslam-server did not start; see " << Path("a0.log");

    const std::string a_address = a->address();
    const Acknowledged on_a = Stream(a_address, "loop", "robot", 0, 1, false, [&](size_t replies) {
      if (replies == kill_at) a->Kill();
    });
    EXPECT_GE(on_a.replies, kill_at);
    EXPECT_FALSE(on_a.finished.ok()) << "the stream outlived its server";

    // The robot, given every server (gRPC's address list, the dead one first), reconnects
    // and continues its session on the one that answers.
    const Acknowledged on_b =
        ResumeWhenTheMapIsFree(absl::StrCat("ipv4:", a_address, ",", b->address()), "robot", true);
    ASSERT_TRUE(on_b.opened) << on_b.finished;
    EXPECT_THAT(on_b.finished, IsOk());
    EXPECT_EQ(on_b.replies, storage::testing::LoopFrames().size() - 650);
    EXPECT_TRUE(on_b.resumed_from.has_value()) << "the session did not resume the killed server's";

    ExpectChecksAndKeeps("loop", on_a.max_template, on_a.max_experience);
    auto store = Store();
    // The killed server's session is ended for it, not cleanly, once its registration
    // expired (within a lease and a renewal); the resumed one closed cleanly.
    absl::StatusOr<std::vector<storage::SessionInfo>> sessions;
    for (int wait = 0; wait < 50; ++wait) {
      sessions = store->ListSessions("loop");
      ASSERT_THAT(sessions, IsOk());
      if (!sessions->empty() && (*sessions)[0].ended_at.has_value()) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    ASSERT_EQ(sessions->size(), 2u);
    EXPECT_FALSE((*sessions)[0].closed_cleanly);
    EXPECT_TRUE((*sessions)[0].ended_at.has_value());
    EXPECT_TRUE((*sessions)[1].closed_cleanly);
    b->Kill();
    if (HasFatalFailure()) return;
  }
}

// In 4 of 5 trials the writer died before its robot's first checkpoint (every 200 frames),
// and the robot resumed elsewhere as a fresh agent at the origin; and between the dead
// writer's registration expiring and its lease running out, a resume was answered
// FAILED_PRECONDITION, which a client that retries UNAVAILABLE (as docs/scale-out.md says)
// gave up on. The agent state is saved every second now (store.state_save_interval_ms),
// and the wait is UNAVAILABLE throughout.
TEST_F(FailoverTest, AResumedRobotContinuesFromASecondAgoAndTheWaitIsUnavailable) {
  constexpr auto kPace = std::chrono::milliseconds(50);  // a camera at 20 frames a second
  for (size_t trial = 0; trial < 3; ++trial) {
    SCOPED_TRACE(absl::StrCat("trial ", trial));
    const size_t kill_at = 40 + 15 * trial;  // 2 to 3.5 s in: long before the first checkpoint
    const std::string config = NewDatabase(absl::StrCat("fresh", trial, ".pbtxt"), kLeaseMs, {"loop"}, 200);
    std::optional<ServerProcess> a = StartServer(config, absl::StrCat("fa", trial));
    std::optional<ServerProcess> b = StartServer(config, absl::StrCat("fb", trial));
    ASSERT_TRUE(a.has_value() && b.has_value());
    const Acknowledged on_a = Stream(
        a->address(), "loop", "robot", 0, 1, false, [&](size_t replies) {
          if (replies == kill_at) a->Kill();
        },
        kPace);
    ASSERT_GE(on_a.replies, kill_at);

    // What the dead server left to resume from: at most about a second (20 frames) old.
    absl::StatusOr<std::vector<storage::SessionInfo>> sessions = Store()->ListSessions("loop");
    ASSERT_THAT(sessions, IsOk());
    ASSERT_EQ(sessions->size(), 1u);
    EXPECT_TRUE((*sessions)[0].has_agent_state) << "nothing saved to resume from";
    EXPECT_GE((*sessions)[0].frames + 30, kill_at) << "the saved state is " << kill_at - (*sessions)[0].frames
                                                   << " frames old";

    // Until the lease passes, every try is UNAVAILABLE; then the session resumes.
    Acknowledged on_b;
    int refusals = 0;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < deadline) {
      on_b = Stream(b->address(), "loop", "robot", kill_at, 1, true);
      if (on_b.opened) break;
      ++refusals;
      EXPECT_EQ(on_b.finished.code(), absl::StatusCode::kUnavailable) << on_b.finished;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    std::printf("trial %zu: killed at frame %zu, state saved at frame %llu, %d tries refused UNAVAILABLE\n", trial,
                kill_at, static_cast<unsigned long long>((*sessions)[0].frames), refusals);
    ASSERT_TRUE(on_b.opened) << on_b.finished;
    EXPECT_THAT(on_b.finished, IsOk());
    EXPECT_EQ(on_b.resumed_from, std::optional<uint32_t>(1));
    b->Kill();
    if (HasFatalFailure()) return;
  }
}

// A writer paused (SIGSTOP) past its lease: another server takes the map over and maps on
// it; when the paused one wakes up, its commits are refused, its client's stream ends,
// and the map holds nothing it wrote after the takeover.
TEST_F(FailoverTest, APausedWriterWritesNothingAfterTheTakeover) {
  const std::string config = NewDatabase("fencing.pbtxt");
  std::optional<ServerProcess> a = StartServer(config, "a");
  std::optional<ServerProcess> b = StartServer(config, "b");
  ASSERT_TRUE(a.has_value() && b.has_value());
  std::atomic<bool> stopped{false};
  Acknowledged on_a;
  std::thread paused([&] {
    on_a = Stream(a->address(), "loop", "paused", 0, 1, false, [&](size_t replies) {
      if (replies == 100) {
        ASSERT_EQ(kill(a->pid(), SIGSTOP), 0);
        stopped = true;
      }
    });
  });
  while (!stopped) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  std::this_thread::sleep_for(std::chrono::milliseconds(3 * kLeaseMs));

  const Acknowledged on_b = ResumeWhenTheMapIsFree(b->address(), "taker", false);
  ASSERT_TRUE(on_b.opened) << on_b.finished;
  EXPECT_THAT(on_b.finished, IsOk());
  const std::string taken_over = Snapshot();

  ASSERT_EQ(kill(a->pid(), SIGCONT), 0);
  paused.join();
  EXPECT_FALSE(on_a.finished.ok()) << "the paused server's stream went on after the takeover";
  std::this_thread::sleep_for(std::chrono::milliseconds(kLeaseMs));
  EXPECT_EQ(Snapshot(), taken_over) << "the paused server wrote to the map after another took it over";
  // And it was one of the two guards that stopped it: its commit refused for the lease
  // (fencing), or, when the pause caught it inside a commit's transaction, PostgreSQL
  // ending that connection once it sat idle in the transaction past the lease.
  std::ifstream log_file(Path("a.log"));
  const std::string log((std::istreambuf_iterator<char>(log_file)), std::istreambuf_iterator<char>());
  EXPECT_THAT(log, ::testing::ContainsRegex("lost its lease on map|storing the map: .*server closed the connection"))
      << log;
  auto store = Store();
  absl::StatusOr<storage::CheckReport> report = store->Check();
  ASSERT_THAT(report, IsOk());
  EXPECT_TRUE(report->ok()) << report->problems.front();
}

// A robot of the placement test: it maps `map` at 20 frames a second through `address`
// until told to stop, and whenever its stream ends it reconnects and resumes its session,
// sending again from the frame after the last one answered.
class Robot {
 public:
  Robot(std::string address, std::string map) : address_(std::move(address)), map_(std::move(map)) {}

  void Run(const std::atomic<bool>& stop) {
    const auto& frames = storage::testing::LoopFrames();
    const double lap_time = frames.back().timestamp + 0.2;
    uint64_t next = 0;  // the frame to send next, counted over laps
    while (!stop) {
      auto client = client::MapClient::Connect(address_, {});
      v1::OpenSession open;
      open.set_map(map_);
      open.set_mode(v1::OpenSession::MODE_MAPPING);
      open.set_client_name("robot-" + map_);
      open.set_resume(streams_ > 0);
      absl::StatusOr<std::unique_ptr<client::Session>> session =
          client.ok() ? (*client)->OpenSession(open) : absl::StatusOr<std::unique_ptr<client::Session>>(client.status());
      if (!session.ok()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        continue;
      }
      ++streams_;
      if ((*session)->opened().resumed_from() != 0) ++resumed_;
      std::atomic<bool> ended{false};
      std::thread sender([&, first = next] {
        for (uint64_t n = first; !stop && !ended; ++n) {
          v1::Frame frame = testing::WireFrame(n + 1, frames[n % frames.size()]);
          frame.set_timestamp(frame.timestamp() + static_cast<double>(n / frames.size()) * lap_time);
          if (!(*session)->Send(frame)) break;
          std::this_thread::sleep_for(std::chrono::milliseconds(50));
        }
        (*session)->CloseSend();
      });
      v1::PoseUpdate update;
      while ((*session)->Receive(&update)) {
        next = update.seq();  // seq is the frame's count plus one
        ++replies_;
        if (update.landmark().kind() == v1::LandmarkEvent::KIND_CREATED) {
          max_template_ = std::max(max_template_.load(), static_cast<int64_t>(update.landmark().id()));
        }
      }
      ended = true;
      sender.join();
      if (absl::IsUnavailable((*session)->Finish())) ++unavailable_;
    }
  }

  size_t replies() const { return replies_; }
  int streams() const { return streams_; }
  int resumed() const { return resumed_; }
  int unavailable() const { return unavailable_; }  // streams that ended UNAVAILABLE
  int64_t max_template() const { return max_template_; }
  const std::string& map() const { return map_; }

 private:
  const std::string address_, map_;
  std::atomic<size_t> replies_{0};
  std::atomic<int> streams_{0}, resumed_{0}, unavailable_{0};
  std::atomic<int64_t> max_template_{-1};
};

// How many maps each server writes, by its address, as any server's ListMaps says.
std::map<std::string, int> Writers(const std::string& address, std::map<std::string, std::string>* by_map = nullptr) {
  std::map<std::string, int> writers;
  auto client = client::MapClient::Connect(address, {});
  if (!client.ok()) return writers;
  absl::StatusOr<std::vector<v1::MapInfo>> maps = (*client)->ListMaps();
  if (!maps.ok()) return writers;
  for (const v1::MapInfo& map : *maps) {
    if (map.writer_address().empty()) continue;
    ++writers[map.writer_address()];
    if (by_map != nullptr) (*by_map)[map.name()] = map.writer_address();
  }
  return writers;
}

// Twelve robots reach one server, one after another: each server comes to write four of
// their maps. Then one server is stopped with SIGTERM: its maps pass to the other two as
// its sessions end (long before its 30 s leases would have passed), its robots resume
// there, and every session ended cleanly.
TEST_F(FailoverTest, TwelveMapsSpreadOverThreeServersAndPassOnAtSigterm) {
  std::vector<std::string> names;
  for (int i = 0; i < 12; ++i) names.push_back(absl::StrCat("m", i));
  const std::string config = NewDatabase("placement.pbtxt", /*lease_ms=*/30000, names);
  std::optional<ServerProcess> a = StartServer(config, "a");
  std::optional<ServerProcess> b = StartServer(config, "b");
  std::optional<ServerProcess> c = StartServer(config, "c");
  ASSERT_TRUE(a.has_value() && b.has_value() && c.has_value()) << "see " << Path("a.log");

  std::atomic<bool> stop{false};
  std::vector<std::unique_ptr<Robot>> robots;
  std::vector<std::thread> threads;
  struct Join {
    std::atomic<bool>& stop;
    std::vector<std::thread>& threads;
    ~Join() {
      stop = true;
      for (std::thread& t : threads) t.join();
    }
  } join{stop, threads};
  for (const std::string& name : names) {
    robots.push_back(std::make_unique<Robot>(a->address(), name));
    threads.emplace_back([&robot = *robots.back(), &stop] { robot.Run(stop); });
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (robots.back()->replies() == 0 && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_GT(robots.back()->replies(), 0u) << name << " got no reply; see " << Path("a.log");
  }
  std::map<std::string, std::string> placed;
  const std::map<std::string, int> before = Writers(c->address(), &placed);
  EXPECT_EQ(before, (std::map<std::string, int>{{a->address(), 4}, {b->address(), 4}, {c->address(), 4}}));

  // Past a checkpoint (50 frames) on every map before the stop.
  auto wait_for_replies = [&](const std::vector<size_t>& at_least) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    for (size_t i = 0; i < robots.size(); ++i) {
      while (robots[i]->replies() < at_least[i] && std::chrono::steady_clock::now() < deadline) {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
      EXPECT_GE(robots[i]->replies(), at_least[i]) << robots[i]->map() << " stopped mapping";
    }
  };
  wait_for_replies(std::vector<size_t>(robots.size(), 60));

  const std::string b_address = b->address();
  const auto sigterm = std::chrono::steady_clock::now();
  std::thread stopping([&] { EXPECT_EQ(b->Stop(), 0) << "see " << Path("b.log"); });
  std::map<std::string, int> after;
  std::chrono::steady_clock::duration took{};
  for (const auto deadline = sigterm + std::chrono::seconds(20); std::chrono::steady_clock::now() < deadline;) {
    after = Writers(c->address());
    took = std::chrono::steady_clock::now() - sigterm;
    if (after[a->address()] + after[c->address()] == 12) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  stopping.join();
  RecordProperty("handoff_ms", static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(took).count()));
  EXPECT_EQ(after[a->address()] + after[c->address()], 12) << "not every map passed on from the stopped server";
  EXPECT_LT(took, std::chrono::seconds(15)) << "the maps passed on no sooner than a lease would have expired";
  // Both took some: placement, not whoever the robots reached.
  EXPECT_GE(after[a->address()], 5);
  EXPECT_GE(after[c->address()], 5);
  // The robots of the stopped server go on mapping, resumed where they were.
  std::vector<size_t> more;
  for (const auto& robot : robots) more.push_back(robot->replies() + 20);
  wait_for_replies(more);
  for (size_t i = 0; i < robots.size(); ++i) {
    if (placed[robots[i]->map()] == b_address) {
      EXPECT_GE(robots[i]->resumed(), 1) << robots[i]->map() << " did not resume its session";
    } else {
      EXPECT_EQ(robots[i]->streams(), 1) << robots[i]->map() << " was not on the stopped server, yet reconnected";
    }
  }
  stop = true;
  for (std::thread& t : threads) t.join();
  threads.clear();

  auto store = Store();
  for (const auto& robot : robots) {
    ExpectChecksAndKeeps(robot->map(), robot->max_template());
    absl::StatusOr<std::vector<storage::SessionInfo>> sessions = store->ListSessions(robot->map());
    ASSERT_THAT(sessions, IsOk());
    for (const storage::SessionInfo& session : *sessions) {
      EXPECT_TRUE(session.ended_at.has_value() && session.closed_cleanly)
          << robot->map() << ": session " << session.id << " did not end cleanly";
    }
  }
}

// PostgreSQL restarted under two servers while a robot maps: its stream ends UNAVAILABLE
// (nothing unstored is reported), the servers stay up, and once the database is back the
// robot resumes its session and maps on, with every landmark it was told of kept.
TEST_F(FailoverTest, APostgresqlRestartEndsStreamsAndMappingResumesWhenItIsBack) {
  const std::string config = NewDatabase("restart.pbtxt");
  std::optional<ServerProcess> a = StartServer(config, "a");
  std::optional<ServerProcess> b = StartServer(config, "b");
  ASSERT_TRUE(a.has_value() && b.has_value()) << "see " << Path("a.log");
  ratslam::testing::PostgresServer* postgres = ratslam::testing::SharedPostgres();
  ASSERT_NE(postgres, nullptr);

  std::atomic<bool> stop{false};
  Robot robot(absl::StrCat("ipv4:", a->address(), ",", b->address()), "loop");
  std::thread driving([&] { robot.Run(stop); });
  struct Join {
    std::atomic<bool>& stop;
    std::thread& thread;
    ~Join() {
      stop = true;
      if (thread.joinable()) thread.join();
    }
  } join{stop, driving};
  auto wait_for = [](const std::function<bool()>& done, std::chrono::seconds within) {
    for (const auto deadline = std::chrono::steady_clock::now() + within;
         !done() && std::chrono::steady_clock::now() < deadline;) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return done();
  };
  ASSERT_TRUE(wait_for([&] { return robot.replies() >= 60; }, std::chrono::seconds(20))) << "see " << Path("a.log");

  ASSERT_THAT(postgres->Stop(), IsOk());
  EXPECT_TRUE(wait_for([&] { return robot.unavailable() >= 1; }, std::chrono::seconds(15)))
      << "the robot's stream did not end UNAVAILABLE while PostgreSQL was down";
  const size_t while_down = robot.replies();
  std::this_thread::sleep_for(std::chrono::milliseconds(2 * kLeaseMs));  // past the leases
  EXPECT_LE(robot.replies(), while_down + 1) << "frames were answered while PostgreSQL was down";
  ASSERT_THAT(postgres->StartAgain(), IsOk());

  const size_t back = robot.replies();
  EXPECT_TRUE(wait_for([&] { return robot.replies() >= back + 40; }, std::chrono::seconds(30)))
      << "mapping did not resume after PostgreSQL came back; see " << Path("a.log");
  EXPECT_GE(robot.resumed(), 1) << "the robot's session did not resume";
  stop = true;
  driving.join();
  EXPECT_EQ(waitpid(a->pid(), nullptr, WNOHANG), 0) << "server a exited; see " << Path("a.log");
  EXPECT_EQ(waitpid(b->pid(), nullptr, WNOHANG), 0) << "server b exited; see " << Path("b.log");

  ExpectChecksAndKeeps("loop", robot.max_template());
}

}  // namespace
}  // namespace ratslam::server
