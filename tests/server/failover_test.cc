// Several ratslam-server processes on one PostgreSQL database (docs/scale-out.md), each
// its own process, against a real PostgreSQL: the server writing a map is killed
// (SIGKILL) or paused (SIGSTOP) mid-stream, and the map must pass to another server with
// nothing a client was told lost, and nothing written by the paused one after the
// takeover.
//
// RATSLAM_FAILOVER_TRIALS (default 10) and RATSLAM_FAILOVER_SEED (default 2026) choose the
// kill trials; a failure names its trial and seed.
#include <signal.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <optional>
#include <random>
#include <string>
#include <thread>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/postgres_map_store.h"
#include "tests/postgres_server.h"
#include "tests/server/acknowledged_stream.h"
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

  // A new database with the map "loop", and a server config on it.
  std::string NewDatabase(const std::string& config_name) {
    postgresql_ = storage::testing::NewPostgresDatabase();
    postgresql_.set_writer_lease_ms(kLeaseMs);
    auto store = storage::OpenPostgresMapStore(postgresql_);
    EXPECT_THAT(store, IsOk());
    if (store.ok()) {
      EXPECT_THAT((*store)->CreateMap("loop", LoopOptions()), IsOk());
    }
    const std::string config = Path(config_name);
    std::ofstream(config) << "store { checkpoint_every_frames: 50 postgresql { uri: \"" << postgresql_.uri()
                          << "\" writer_lease_ms: " << kLeaseMs << " } }\n";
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

    auto store = Store();
    absl::StatusOr<storage::CheckReport> report = store->Check();
    ASSERT_THAT(report, IsOk());
    EXPECT_TRUE(report->ok()) << report->problems.front();
    absl::StatusOr<std::unique_ptr<Map>> map = store->LoadMap("loop");
    ASSERT_THAT(map, IsOk());
    EXPECT_GT(static_cast<int64_t>((*map)->templates().size()), on_a.max_template)
        << "landmark " << on_a.max_template << " was reported and is missing";
    EXPECT_GT(static_cast<int64_t>((*map)->graph().size()), on_a.max_experience)
        << "experience " << on_a.max_experience << " was reported and is missing";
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
  // And it was the fencing that stopped it: its commit was refused for the lease.
  std::ifstream log_file(Path("a.log"));
  const std::string log((std::istreambuf_iterator<char>(log_file)), std::istreambuf_iterator<char>());
  EXPECT_THAT(log, ::testing::HasSubstr("lost its lease on map")) << log;
  auto store = Store();
  absl::StatusOr<storage::CheckReport> report = store->Check();
  ASSERT_THAT(report, IsOk());
  EXPECT_TRUE(report->ok()) << report->problems.front();
}

}  // namespace
}  // namespace ratslam::server
