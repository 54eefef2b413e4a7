// Shared by the storage tests: a temporary folder per test, the simulated loop route held
// in memory, and a mapping loop that writes through a MapWriter as the server will.
#ifndef RATSLAM_TESTS_STORAGE_STORE_TEST_UTIL_H_
#define RATSLAM_TESTS_STORAGE_STORE_TEST_UTIL_H_

#include <cstdint>
#include <memory>
#include <ostream>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/engine.h"
#include "gtest/gtest.h"
#include "storage/live_map.h"
#include "storage/map_store.h"
#include "storage/postgres_map_store.h"
#include "storage/sqlite_map_store.h"

namespace ratslam::storage::testing {

// A fresh folder under the test's temporary directory, removed afterwards.
class TempDirTest : public ::testing::Test {
 protected:
  void SetUp() override;
  void TearDown() override;
  std::string Path(const std::string& name) const { return dir_ + "/" + name; }

 private:
  std::string dir_;
};

// The MapStore implementations, for tests that hold for all.
enum class StoreKind { kSqlite, kMemory, kPostgres };
// A new, empty store of `kind`: the SQLite one on a new file at `sqlite_path`, the
// PostgreSQL one on a new database of the test's server (tests/postgres_server.h), whose
// options go to `database` when given. Null when it cannot be made: the test has failed,
// or (PostgreSQL not installed) should skip; StoreAvailable says which.
std::unique_ptr<MapStore> NewStore(StoreKind kind, const std::string& sqlite_path,
                                   v1::PostgresqlOptions* database = nullptr);
// The store NewStore made, opened again on its data (the file at `sqlite_path`, or
// `database`) as another process would: new connections, nothing cached. Null for the
// memory store, which no other process can open, and when it does not open (the test has
// failed).
std::unique_ptr<MapStore> ReopenStore(StoreKind kind, const std::string& sqlite_path,
                                      const v1::PostgresqlOptions& database);
// False (and the test should GTEST_SKIP) when `kind` cannot run here: PostgreSQL missing on
// a developer's machine. Under CI a missing PostgreSQL fails the test instead.
bool StoreAvailable(StoreKind kind);
// The options of a PostgreSQL store on a new database, with a short writer lease.
v1::PostgresqlOptions NewPostgresDatabase();
void PrintTo(StoreKind kind, std::ostream* os);
// "Sqlite", "Memory", "Postgres": for parameterised test names.
std::string StoreKindName(const ::testing::TestParamInfo<StoreKind>& info);

// One frame of a route, its image owned.
struct StoredFrame {
  double timestamp = 0;
  Odometry odometry;
  int width = 0, height = 0;
  std::vector<uint8_t> pixels;
  Frame frame() const;
};

// The README's simulated loop (config/sim_loop.pbtxt, 749 frames), rendered once.
const std::vector<StoredFrame>& LoopFrames();
RatSlamOptions LoopOptions();
// The same with adaptive thresholds (config/sim_loop_adaptive.pbtxt).
RatSlamOptions AdaptiveLoopOptions();

// Frames of random noise: every one makes a new landmark and a new experience.
std::vector<StoredFrame> NoiseFrames(size_t count, int width, int height, uint64_t seed);

// The outcome of one frame, as a client would see it.
struct Outcome {
  Pose2D pose;
  std::optional<uint32_t> experience;
  LandmarkEvent landmark;
  bool operator==(const Outcome& other) const;
};

// Maps frames [begin, end) into `live` as `session`, committing after every frame and
// checkpointing as `live` is set to. Appends each frame's outcome to `outcomes` when given.
absl::Status MapFrames(LiveMap& live, LiveSession& session, const std::vector<StoredFrame>& frames, size_t begin,
                       size_t end, std::vector<Outcome>* outcomes);
// LiveMap::Options checkpointing every `frames` mapped frames (0: only when asked), and
// saving agent states at checkpoints only, whatever the clock says.
LiveMap::Options CheckpointEvery(size_t frames);

// Runs SQL on a file directly (bypassing the store), failing the test on error.
void RawSql(const std::string& path, const std::string& sql);
// The single integer `sql` returns from `path`.
int64_t RawQueryInt(const std::string& path, const std::string& sql);
// The file's bytes.
std::string FileBytes(const std::string& path);

}  // namespace ratslam::storage::testing

#endif  // RATSLAM_TESTS_STORAGE_STORE_TEST_UTIL_H_
