#include "server/registry.h"

#include "gtest/gtest.h"
#include "storage/sqlite_map_store.h"
#include "tests/storage/store_test_util.h"

namespace ratslam::server {
namespace {

class RegistryTest : public storage::testing::TempDirTest {};

TEST_F(RegistryTest, LoadsOnDemandAndUnloadsOnlyIdleMaps) {
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), {}));
  ASSERT_TRUE(store->CreateMap("m", storage::testing::LoopOptions()).ok());
  MapRegistry registry(*store, WorkerOptions{}, std::chrono::seconds(0));
  EXPECT_EQ(registry.Find("m"), nullptr);
  EXPECT_EQ(registry.Acquire("missing").status().code(), absl::StatusCode::kNotFound);

  absl::StatusOr<std::shared_ptr<MapWorker>> worker = registry.Acquire("m");
  ASSERT_TRUE(worker.ok()) << worker.status();
  EXPECT_EQ(registry.Find("m"), *worker);
  EXPECT_EQ(registry.users("m"), 1);
  ASSERT_TRUE(registry.Acquire("m").ok());  // the same worker, a second user
  EXPECT_EQ(registry.users("m"), 2);
  worker->reset();

  // In use: neither the idle sweep nor an explicit unload takes it.
  registry.UnloadIdle();
  EXPECT_NE(registry.Find("m"), nullptr);
  EXPECT_EQ(registry.Unload("m").code(), absl::StatusCode::kFailedPrecondition);
  // Loaded, it holds the map's writer: no second one.
  auto map = std::move(*store->LoadMap("m"));
  EXPECT_EQ(store->OpenWriter("m", *map).status().code(), absl::StatusCode::kFailedPrecondition);

  registry.Release("m");
  registry.Release("m");
  EXPECT_EQ(registry.users("m"), 0);
  registry.UnloadIdle();  // idle for 0 s: gone, and its writer with it
  EXPECT_EQ(registry.Find("m"), nullptr);
  EXPECT_TRUE(store->OpenWriter("m", *map).ok());
}

TEST_F(RegistryTest, KeepsAnIdleMapUntilItsTimeIsUp) {
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), {}));
  ASSERT_TRUE(store->CreateMap("m", storage::testing::LoopOptions()).ok());
  MapRegistry registry(*store, WorkerOptions{}, std::chrono::seconds(3600));
  ASSERT_TRUE(registry.Acquire("m").ok());
  registry.Release("m");
  registry.UnloadIdle();
  EXPECT_NE(registry.Find("m"), nullptr);  // idle, but not for an hour
  EXPECT_TRUE(registry.Unload("m").ok());
  EXPECT_EQ(registry.Find("m"), nullptr);
}

}  // namespace
}  // namespace ratslam::server
