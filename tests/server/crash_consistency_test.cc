// Crash consistency of the real server: ratslam-server runs as its own process on one
// database while several clients stream the simulated loop, and is killed with SIGKILL at
// a random moment (seeded). After each kill the database must pass SQLite's integrity
// check and our invariants, hold every landmark and experience that a client was told
// about, and take the next trial's mapping; sessions the kill left open must be ended as
// not closed cleanly by the next server.
//
// RATSLAM_CRASH_TRIALS (default 20) and RATSLAM_CRASH_SEED (default 2026) choose the
// trials; a failure names its trial and seed so that it can be replayed alone.
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/map_client.h"
#include "gtest/gtest.h"
#include "storage/sqlite_map_store.h"
#include "tests/server/acknowledged_stream.h"
#include "tests/server/server_process.h"
#include "tests/server/wire_frames.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using storage::testing::LoopFrames;
using storage::testing::LoopOptions;

uint64_t EnvOr(const char* name, uint64_t fallback) {
  const char* value = std::getenv(name);
  return value != nullptr && *value != '\0' ? std::strtoull(value, nullptr, 10) : fallback;
}

using testing::Acknowledged;
using testing::ServerProcess;
using testing::Stream;

class CrashConsistencyTest : public storage::testing::TempDirTest {};

// Each trial maps new ground on a map of its own with two clients (a known map would be
// recognised, creating nothing to lose) while a third continues the previous trial's map,
// which its crash left behind.
TEST_F(CrashConsistencyTest, KilledServersLoseNothingTheyReported) {
  const uint64_t trials = EnvOr("RATSLAM_CRASH_TRIALS", 20);
  const uint64_t seed = EnvOr("RATSLAM_CRASH_SEED", 2026);
  const std::string db = Path("maps.db");
  const std::string log = Path("server.log");
  auto map_name = [](uint64_t trial) { return absl::StrCat("trial", trial); };
  storage::OpenOptions read_only;
  read_only.read_only = true;
  constexpr int kClients = 3;
  size_t total_replies = 0, total_created = 0;
  for (uint64_t trial = 0; trial < trials; ++trial) {
    SCOPED_TRACE(absl::StrCat("trial ", trial, " (RATSLAM_CRASH_SEED=", seed, ")"));
    std::mt19937_64 rng(seed + trial);
    // From 20 ms (sessions barely open) to 1.2 s (hundreds of frames committed).
    const auto kill_after = std::chrono::milliseconds(std::uniform_int_distribution<int>(20, 1200)(rng));
    const size_t first = std::uniform_int_distribution<size_t>(0, 100)(rng);
    {
      auto store = storage::OpenSqliteMapStore(db, {});
      ASSERT_THAT(store, IsOk());
      ASSERT_TRUE((*store)->CreateMap(map_name(trial), LoopOptions()).ok());
    }
    const std::string maps[kClients] = {map_name(trial), map_name(trial), map_name(trial == 0 ? 0 : trial - 1)};

    std::optional<ServerProcess> server = ServerProcess::Start(db, log);
    ASSERT_TRUE(server.has_value()) << "ratslam-server did not start; see " << log;
    std::vector<Acknowledged> acked(kClients);
    std::vector<std::thread> clients;
    for (int c = 0; c < kClients; ++c) {
      clients.emplace_back([&, c] {
        // More laps than a client gets through before the kill: every session is open then.
        acked[c] =
            Stream(server->address(), maps[c], absl::StrCat("robot", c), first + 150 * static_cast<size_t>(c), 20);
      });
    }
    std::this_thread::sleep_for(kill_after);
    server->Kill();
    for (std::thread& t : clients) t.join();

    // What the killed server left behind, read as a separate reader would.
    auto store = storage::OpenSqliteMapStore(db, read_only);
    ASSERT_THAT(store, IsOk());
    absl::StatusOr<storage::CheckReport> report = (*store)->Check();
    ASSERT_THAT(report, IsOk());
    ASSERT_TRUE(report->ok()) << report->problems.front();
    for (int c = 0; c < kClients; ++c) {
      total_replies += acked[c].replies;
      total_created += static_cast<size_t>(acked[c].max_template + 1);
      absl::StatusOr<std::unique_ptr<Map>> map = (*store)->LoadMap(maps[c]);
      ASSERT_THAT(map, IsOk());
      EXPECT_GT(static_cast<int64_t>((*map)->templates().size()), acked[c].max_template)
          << "landmark " << acked[c].max_template << " was reported to robot" << c << " and is missing";
      EXPECT_GT(static_cast<int64_t>((*map)->graph().size()), acked[c].max_experience)
          << "experience " << acked[c].max_experience << " was reported to robot" << c << " and is missing";
    }
    // The previous trial's sessions were ended, not cleanly, when this trial's server
    // started; this trial's are still open.
    if (trial > 0) {
      absl::StatusOr<std::vector<storage::SessionInfo>> sessions = (*store)->ListSessions(map_name(trial - 1));
      ASSERT_TRUE(sessions.ok());
      for (const storage::SessionInfo& s : *sessions) {
        if (s.client_name != "robot2") {
          EXPECT_TRUE(s.ended_at.has_value()) << "session " << s.id << " still open";
          EXPECT_FALSE(s.closed_cleanly) << "session " << s.id << " of a killed server closed cleanly";
        }
      }
    }
    absl::StatusOr<std::vector<storage::SessionInfo>> sessions = (*store)->ListSessions(map_name(trial));
    ASSERT_TRUE(sessions.ok());
    for (const storage::SessionInfo& s : *sessions) {
      EXPECT_FALSE(s.closed_cleanly) << "session " << s.id << " of a killed server closed cleanly";
    }
    if (HasFatalFailure()) return;
  }
  EXPECT_GT(total_created, trials) << "too few landmarks created for the trials to test anything";

  // Mapping goes on after the last kill, and a clean stop ends its session cleanly.
  std::optional<ServerProcess> server = ServerProcess::Start(db, log);
  ASSERT_TRUE(server.has_value());
  const std::string last_map = map_name(trials - 1);
  const Acknowledged last = Stream(server->address(), last_map, "robot0", 0, 1);
  EXPECT_EQ(last.replies, LoopFrames().size());
  EXPECT_EQ(server->Stop(), 0);
  auto store = storage::OpenSqliteMapStore(db, read_only);
  ASSERT_TRUE(store.ok());
  absl::StatusOr<std::vector<storage::SessionInfo>> sessions = (*store)->ListSessions(last_map);
  ASSERT_TRUE(sessions.ok());
  ASSERT_FALSE(sessions->empty());
  EXPECT_TRUE(sessions->back().closed_cleanly);
  for (size_t i = 0; i + 1 < sessions->size(); ++i) {
    EXPECT_FALSE((*sessions)[i].closed_cleanly) << (*sessions)[i].id;
    EXPECT_TRUE((*sessions)[i].ended_at.has_value()) << (*sessions)[i].id;
  }
  std::printf("crash consistency: %llu trials survived (seed %llu), %zu replies and %zu created landmarks checked\n",
              static_cast<unsigned long long>(trials), static_cast<unsigned long long>(seed), total_replies,
              total_created);
}

}  // namespace
}  // namespace ratslam::server
