#include "tests/storage/store_test_util.h"

#include <sqlite3.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "sim/sim.h"
#include "storage/memory_map_store.h"
#include "tests/postgres_server.h"
#include "tests/test_util.h"

namespace ratslam::storage::testing {

namespace fs = std::filesystem;

void TempDirTest::SetUp() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  // Parameterised tests' names hold slashes ("Stores/LiveMapTest", "Ends/Sqlite").
  const std::string name = absl::StrReplaceAll(absl::StrCat(info->test_suite_name(), "_", info->name()), {{"/", "_"}});
  dir_ = absl::StrCat(::testing::TempDir(), "ratslam_", name, "_", getpid());
  fs::remove_all(dir_);
  fs::create_directories(dir_);
}

void TempDirTest::TearDown() {
  if (!HasFailure()) fs::remove_all(dir_);
}

// A build without the PostgreSQL store skips its tests, under CI too: it was asked for.
bool StoreAvailable(StoreKind kind) {
  return kind != StoreKind::kPostgres || (HavePostgresMapStore() && ratslam::testing::RequirePostgres());
}

v1::PostgresqlOptions NewPostgresDatabase() {
  v1::PostgresqlOptions options;
  ratslam::testing::PostgresServer* server = ratslam::testing::SharedPostgres();
  if (server == nullptr) {
    ADD_FAILURE() << "no PostgreSQL server";
    return options;
  }
  absl::StatusOr<std::string> uri = server->CreateDatabase();
  EXPECT_TRUE(uri.ok()) << uri.status();
  options.set_uri(uri.ok() ? *uri : "");
  options.set_writer_lease_ms(1500);
  return options;
}

std::unique_ptr<MapStore> NewStore(StoreKind kind, const std::string& sqlite_path, v1::PostgresqlOptions* database) {
  if (kind == StoreKind::kMemory) return NewMemoryMapStore();
  if (!StoreAvailable(kind)) return nullptr;
  v1::PostgresqlOptions postgres;
  if (kind == StoreKind::kPostgres) postgres = NewPostgresDatabase();
  if (database != nullptr) *database = postgres;
  return ReopenStore(kind, sqlite_path, postgres);
}

std::unique_ptr<MapStore> ReopenStore(StoreKind kind, const std::string& sqlite_path,
                                      const v1::PostgresqlOptions& database) {
  absl::StatusOr<std::unique_ptr<MapStore>> store;
  switch (kind) {
    case StoreKind::kMemory:
      return nullptr;
    case StoreKind::kSqlite:
      store = OpenSqliteMapStore(sqlite_path, {});
      break;
    case StoreKind::kPostgres:
      store = OpenPostgresMapStore(database);
      break;
  }
  EXPECT_TRUE(store.ok()) << store.status();
  return store.ok() ? std::move(*store) : nullptr;
}

void PrintTo(StoreKind kind, std::ostream* os) {
  *os << (kind == StoreKind::kMemory ? "memory" : kind == StoreKind::kSqlite ? "sqlite" : "postgres");
}

std::string StoreKindName(const ::testing::TestParamInfo<StoreKind>& info) {
  switch (info.param) {
    case StoreKind::kMemory:
      return "Memory";
    case StoreKind::kSqlite:
      return "Sqlite";
    case StoreKind::kPostgres:
      return "Postgres";
  }
  return "Unknown";
}

Frame StoredFrame::frame() const {
  Frame f;
  f.timestamp = timestamp;
  f.odometry = odometry;
  f.image = ImageView{pixels.data(), width, height, width, PixelFormat::kGray8};
  return f;
}

const std::vector<StoredFrame>& LoopFrames() {
  static const std::vector<StoredFrame>* frames = [] {
    auto* out = new std::vector<StoredFrame>();
    sim::LoopSequenceOptions sequence;
    sequence.noise.rot_bias = 0.01;
    sequence.noise.trans_sigma = 0.05;
    sequence.noise.rot_sigma = 0.01;
    std::unique_ptr<dataset::Dataset> dataset = sim::MakeLoopDataset(sequence);
    dataset::DatasetFrame frame;
    for (size_t i = 0; i < dataset->size(); ++i) {
      if (absl::Status s = dataset->Read(i, &frame); !s.ok()) {
        ADD_FAILURE() << s;
        break;
      }
      StoredFrame& f = out->emplace_back();
      f.timestamp = frame.timestamp;
      f.odometry = frame.odometry.value_or(Odometry{});
      f.width = frame.image.cols;
      f.height = frame.image.rows;
      f.pixels.resize(static_cast<size_t>(f.width) * static_cast<size_t>(f.height));
      for (int y = 0; y < f.height; ++y) {
        std::memcpy(f.pixels.data() + static_cast<size_t>(y) * static_cast<size_t>(f.width), frame.image.ptr(y),
                    static_cast<size_t>(f.width));
      }
    }
    return out;
  }();
  return *frames;
}

namespace {

using ::ratslam::testing::IsOk;

RatSlamOptions Config(const char* path) {
  absl::StatusOr<RatSlamOptions> options = LoadOptionsFile(ratslam::testing::SourcePath(path));
  EXPECT_THAT(options, IsOk());
  return options.value_or(RatSlamOptions());
}

}  // namespace

RatSlamOptions LoopOptions() { return Config("config/sim_loop.pbtxt"); }
RatSlamOptions AdaptiveLoopOptions() { return Config("config/sim_loop_adaptive.pbtxt"); }

std::vector<StoredFrame> NoiseFrames(size_t count, int width, int height, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<StoredFrame> frames(count);
  for (size_t i = 0; i < count; ++i) {
    StoredFrame& f = frames[i];
    f.timestamp = 0.2 * static_cast<double>(i);
    f.odometry = Odometry{1.0, 0.05};
    f.width = width;
    f.height = height;
    f.pixels.resize(static_cast<size_t>(width) * static_cast<size_t>(height));
    for (uint8_t& p : f.pixels) p = static_cast<uint8_t>(rng() & 0xff);
  }
  return frames;
}

bool Outcome::operator==(const Outcome& other) const {
  auto same = [](double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; };
  return same(pose.x, other.pose.x) && same(pose.y, other.pose.y) && same(pose.theta, other.pose.theta) &&
         experience == other.experience && landmark.kind == other.landmark.kind && landmark.id == other.landmark.id;
}

absl::Status MapFrames(LiveMap& live, LiveSession& session, const std::vector<StoredFrame>& frames, size_t begin,
                       size_t end, std::vector<Outcome>* outcomes) {
  FrameResult result;
  for (size_t i = begin; i < end; ++i) {
    RATSLAM_RETURN_IF_ERROR(live.Step(session, frames[i].frame(), &result));
    RATSLAM_RETURN_IF_ERROR(live.Commit());
    RATSLAM_RETURN_IF_ERROR(live.CheckpointIfDue());
    if (outcomes != nullptr) outcomes->push_back(Outcome{result.pose, result.experience_id, result.landmark});
  }
  return absl::OkStatus();
}

LiveMap::Options CheckpointEvery(size_t frames) {
  return {.checkpoint_every_frames = frames == 0 ? std::numeric_limits<uint32_t>::max() : static_cast<uint32_t>(frames),
          .save_states_every = std::chrono::milliseconds(0)};
}

void RawSql(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  char* error = nullptr;
  const int rc = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &error);
  EXPECT_EQ(rc, SQLITE_OK) << (error != nullptr ? error : "") << " in " << sql;
  sqlite3_free(error);
  sqlite3_close(db);
}

int64_t RawQueryInt(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    ADD_FAILURE() << "cannot open " << path;
    sqlite3_close(db);
    return -1;
  }
  sqlite3_stmt* stmt = nullptr;
  int64_t value = -1;
  if (sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt, nullptr) == SQLITE_OK && sqlite3_step(stmt) == SQLITE_ROW) {
    value = sqlite3_column_int64(stmt, 0);
  } else {
    ADD_FAILURE() << sqlite3_errmsg(db) << " in " << sql;
  }
  sqlite3_finalize(stmt);
  sqlite3_close(db);
  return value;
}

std::string FileBytes(const std::string& path) {
  absl::StatusOr<std::string> bytes = ReadFileToString(path);
  EXPECT_THAT(bytes, IsOk());
  return bytes.ok() ? std::move(*bytes) : std::string();
}

}  // namespace ratslam::storage::testing
