#include "server/registry.h"

#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/sqlite_map_store.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;

class RegistryTest : public storage::testing::TempDirTest {};

TEST_F(RegistryTest, LoadsOnDemandAndUnloadsOnlyIdleMaps) {
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), {}));
  ASSERT_TRUE(store->CreateMap("m", storage::testing::LoopOptions()).ok());
  MapRegistry registry(*store, WorkerOptions{}, std::chrono::seconds(0), v1::ServerConfig::Limits());
  EXPECT_EQ(registry.Find("m"), nullptr);
  EXPECT_THAT(registry.Acquire("missing"), StatusIs(absl::StatusCode::kNotFound));

  absl::StatusOr<std::shared_ptr<MapWorker>> worker = registry.Acquire("m");
  ASSERT_THAT(worker, IsOk());
  EXPECT_EQ(registry.Find("m"), *worker);
  absl::StatusOr<std::shared_ptr<MapWorker>> again = registry.Acquire("m");  // a second user
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(*again, *worker) << "the same worker";
  again->reset();
  worker->reset();

  // In use: neither the idle sweep nor an explicit unload takes it.
  registry.UnloadIdle();
  EXPECT_NE(registry.Find("m"), nullptr);
  EXPECT_THAT(registry.Unload("m"), StatusIs(absl::StatusCode::kFailedPrecondition));
  // Loaded, it holds the map's writer: no second one.
  auto map = std::move(*store->LoadMap("m"));
  EXPECT_THAT(store->OpenWriter("m", *map), StatusIs(absl::StatusCode::kFailedPrecondition));

  registry.Release("m");
  EXPECT_THAT(registry.Unload("m"), StatusIs(absl::StatusCode::kFailedPrecondition)) << "one user is left";
  registry.Release("m");
  registry.UnloadIdle();  // idle for 0 s: gone, and its writer with it
  EXPECT_EQ(registry.Find("m"), nullptr);
  EXPECT_TRUE(store->OpenWriter("m", *map).ok());
}

TEST_F(RegistryTest, KeepsAnIdleMapUntilItsTimeIsUp) {
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), {}));
  ASSERT_TRUE(store->CreateMap("m", storage::testing::LoopOptions()).ok());
  MapRegistry registry(*store, WorkerOptions{}, std::chrono::seconds(3600), v1::ServerConfig::Limits());
  ASSERT_TRUE(registry.Acquire("m").ok());
  registry.Release("m");
  registry.UnloadIdle();
  EXPECT_NE(registry.Find("m"), nullptr);  // idle, but not for an hour
  EXPECT_TRUE(registry.Unload("m").ok());
  EXPECT_EQ(registry.Find("m"), nullptr);
}

// A server that is stopping lets each map go as soon as its last user is gone, so that
// another server sharing the store can take it over at once, and loads no map.
TEST_F(RegistryTest, WhileDrainingUnloadsMapsAsTheirUsersGoAndLoadsNone) {
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), {}));
  ASSERT_TRUE(store->CreateMap("idle", storage::testing::LoopOptions()).ok());
  ASSERT_TRUE(store->CreateMap("busy", storage::testing::LoopOptions()).ok());
  ASSERT_TRUE(store->CreateMap("other", storage::testing::LoopOptions()).ok());
  MapRegistry registry(*store, WorkerOptions{}, std::chrono::seconds(3600), v1::ServerConfig::Limits());
  ASSERT_TRUE(registry.Acquire("idle").ok());
  registry.Release("idle");
  ASSERT_TRUE(registry.Acquire("busy").ok());

  registry.BeginDrain();
  registry.UnloadIdle();
  EXPECT_EQ(registry.Find("idle"), nullptr) << "an unused map waited for its idle time";
  EXPECT_NE(registry.Find("busy"), nullptr) << "a map in use was unloaded";
  EXPECT_THAT(registry.Acquire("other"), StatusIs(absl::StatusCode::kUnavailable));
  absl::StatusOr<std::shared_ptr<MapWorker>> busy = registry.Acquire("busy");  // loaded: still served
  ASSERT_THAT(busy, IsOk());
  busy->reset();
  registry.Release("busy");
  registry.Release("busy");
  registry.UnloadIdle();
  EXPECT_EQ(registry.Find("busy"), nullptr);
  auto map = std::move(*store->LoadMap("busy"));
  EXPECT_THAT(store->OpenWriter("busy", *map), IsOk()) << "its writer was not let go";
}

// An import that replaces a map runs off the control thread: while it does, the map is
// not loaded (its worker would run on rows being replaced), and a map in use is not
// replaced.
TEST_F(RegistryTest, AMapBeingReplacedIsNotLoadedAndOneInUseIsNotReplaced) {
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), {}));
  ASSERT_TRUE(store->CreateMap("m", storage::testing::LoopOptions()).ok());
  MapRegistry registry(*store, WorkerOptions{}, std::chrono::seconds(3600), v1::ServerConfig::Limits());
  ASSERT_TRUE(registry.Acquire("m").ok());
  EXPECT_THAT(registry.BeginReplace("m"), StatusIs(absl::StatusCode::kFailedPrecondition));  // in use
  registry.Release("m");
  ASSERT_TRUE(registry.BeginReplace("m").ok());  // unloads the idle map
  EXPECT_EQ(registry.Find("m"), nullptr);
  EXPECT_THAT(registry.Acquire("m"), StatusIs(absl::StatusCode::kUnavailable));
  EXPECT_THAT(registry.BeginReplace("m"), StatusIs(absl::StatusCode::kFailedPrecondition));  // one at a time
  registry.EndReplace("m");
  EXPECT_TRUE(registry.Acquire("m").ok());
}

RatSlamOptions WithScanThreads(int threads) {
  RatSlamOptions o = storage::testing::LoopOptions();
  o.mutable_local_view()->set_vt_scan_threads(threads);
  return o;
}

// Every loaded map's threads count against limits.max_map_threads; a map over the limits'
// option caps (say, one imported from elsewhere) is not loaded at all.
TEST_F(RegistryTest, LoadsKeepTheServersThreadAndCostLimits) {
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), {}));
  ASSERT_TRUE(store->CreateMap("four", WithScanThreads(4)).ok());
  ASSERT_TRUE(store->CreateMap("two", WithScanThreads(2)).ok());
  RatSlamOptions costly = storage::testing::LoopOptions();
  costly.mutable_experience_map()->set_exp_loops(100000);
  ASSERT_TRUE(store->CreateMap("costly", costly).ok());
  v1::ServerConfig::Limits limits;
  limits.set_max_map_threads(5);
  MapRegistry registry(*store, WorkerOptions{}, std::chrono::seconds(0), limits);
  ASSERT_TRUE(registry.Acquire("four").ok());
  absl::Status refused = registry.Acquire("two").status();
  EXPECT_THAT(refused, StatusIs(absl::StatusCode::kResourceExhausted)) << refused;
  EXPECT_THAT(std::string(refused.message()), ::testing::HasSubstr("limits.max_map_threads"));
  registry.Release("four");
  registry.UnloadIdle();
  EXPECT_TRUE(registry.Acquire("two").ok());  // the threads came back with the unload
  refused = registry.Acquire("costly").status();
  EXPECT_THAT(refused, StatusIs(absl::StatusCode::kResourceExhausted)) << refused;
  EXPECT_THAT(std::string(refused.message()), ::testing::HasSubstr("limits.max_exp_loops"));
}

// Under a task limit (docker --pids-limit, TasksMax) the system refuses threads, and the
// server aborted. A child under RLIMIT_NPROC = 1 (as an unprivileged user: root's is not
// enforced) loads a map of 8 scan threads: RESOURCE_EXHAUSTED, no abort.
TEST_F(RegistryTest, AMapWhoseThreadsTheSystemRefusesIsNotLoaded) {
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), {}));
  ASSERT_TRUE(store->CreateMap("m", WithScanThreads(8)).ok());
  ASSERT_TRUE(store->ListMaps().ok());  // the files are open before the child gives up root
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    const rlimit one{1, 1};
    if (setrlimit(RLIMIT_NPROC, &one) != 0) _exit(3);
    if (geteuid() == 0 && (setgid(65534) != 0 || setuid(65534) != 0)) _exit(4);
    MapRegistry registry(*store, WorkerOptions{}, std::chrono::seconds(0), v1::ServerConfig::Limits());
    const absl::Status s = registry.Acquire("m").status();
    _exit(s.code() == absl::StatusCode::kResourceExhausted ? 0 : 1);
  }
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status)) << "the child died of signal " << WTERMSIG(status);
  if (WEXITSTATUS(status) == 4) GTEST_SKIP() << "cannot drop root here";
  EXPECT_EQ(WEXITSTATUS(status), 0) << "the load was not refused with RESOURCE_EXHAUSTED";
}

}  // namespace
}  // namespace ratslam::server
