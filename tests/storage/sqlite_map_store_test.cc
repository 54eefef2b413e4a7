// What the SQLite store adds to the contract (tests/storage/map_store_contract_test.cc
// holds it for every store): a file that is its own, checked, migrated and never written
// when read-only or not ours, and damage to it found, not crashed on.
#include "storage/sqlite_map_store.h"

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/live_map.h"
#include "storage/schema.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::storage {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;

namespace fs = std::filesystem;
using testing::AdaptiveLoopOptions;
using testing::CheckpointEvery;
using ::testing::HasSubstr;
using testing::LoopFrames;
using testing::LoopOptions;
using testing::MapFrames;
using testing::RawQueryInt;
using testing::RawSql;
using ::testing::SizeIs;

// The store at `path`; when it does not open, the test fails (going on) and this is null.
std::unique_ptr<MapStore> OpenStoreOrNull(const std::string& path, OpenOptions options = {}) {
  absl::StatusOr<std::unique_ptr<MapStore>> store = OpenSqliteMapStore(path, options);
  EXPECT_THAT(store, IsOk());
  return store.ok() ? std::move(*store) : nullptr;
}

OpenOptions ReadOnly() {
  OpenOptions options;
  options.read_only = true;
  return options;
}

OpenOptions NoCreate() {
  OpenOptions options;
  options.create = false;
  return options;
}

OpenOptions WithStore(const StoreOptions& store) {
  OpenOptions options;
  options.store = store;
  return options;
}

class SqliteMapStoreTest : public testing::TempDirTest {
 protected:
  // Maps `frames` of the loop into a new map `name` of the database at `path`, one
  // session, committing every frame; returns the map as it is in memory.
  std::unique_ptr<Map> MapLoop(const std::string& path, const std::string& name, size_t frames, size_t checkpoint_every,
                               bool close = true, const RatSlamOptions& options = LoopOptions()) {
    auto store = OpenStoreOrNull(path);
    EXPECT_TRUE(store->CreateMap(name, options).ok());
    auto live = LiveMap::Open(*store, name, std::make_unique<Map>(options), CheckpointEvery(checkpoint_every));
    EXPECT_THAT(live, IsOk());
    auto session = (*live)->OpenSession("robot", SessionMode::kMapping, false);
    EXPECT_THAT(session, IsOk());
    EXPECT_TRUE(MapFrames(**live, **session, LoopFrames(), 0, frames, nullptr).ok());
    // Ending it solves the map as kept, as a server does when a session ends.
    if (close) {
      EXPECT_TRUE((*live)->End(*session, true).ok());
    }
    absl::StatusOr<std::unique_ptr<Map>> map = Map::FromSnapshot((*live)->map().ToSnapshot());
    EXPECT_THAT(map, IsOk());
    return std::move(*map);
  }
};

// Map names and options are the contract's (MapStoreContractTest); the store's own
// options are the SQLite store's.
TEST_F(SqliteMapStoreTest, RejectsBadStoreOptions) {
  StoreOptions options;
  options.set_checkpoint_every_frames(0);
  absl::Status bad_store = OpenSqliteMapStore(Path("other.db"), WithStore(options)).status();
  EXPECT_THAT(bad_store, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(bad_store.message(), HasSubstr("checkpoint_every_frames"));
}

// Each template and experience is stored with the session and frame that made it
// (MapWriter::Record). Nothing in MapStore reads that back, so it shows only in the
// tables: the sessions themselves are the contract's (MapStoreContractTest).
TEST_F(SqliteMapStoreTest, StoresTheSessionAndFrameThatMadeEachElement) {
  const std::string path = Path("maps.db");
  std::unique_ptr<Map> mapped = MapLoop(path, "loop", 120, 50);
  EXPECT_EQ(RawQueryInt(path, "SELECT count(*) FROM templates WHERE session_id = 1 AND frame IS NOT NULL"),
            mapped->templates().size());
  EXPECT_EQ(RawQueryInt(path, "SELECT count(*) FROM experiences WHERE session_id = 1 AND frame < 120"),
            mapped->graph().size());
  EXPECT_EQ(RawQueryInt(path, "SELECT frame FROM templates WHERE id = 0"), 0);
}

// An adaptive map's thresholds are the contract's (MapStoreContractTest); a stored
// threshold state that does not parse is damage, written here behind the store's back.
TEST_F(SqliteMapStoreTest, AnAdaptiveStateThatDoesNotParseIsDamageFoundByCheck) {
  const std::string path = Path("maps.db");
  MapLoop(path, "loop", 300, 0, /*close=*/true, AdaptiveLoopOptions());
  RawSql(path, "UPDATE maps SET adaptive_thresholds = x'ffff' WHERE name = 'loop'");
  auto store = OpenStoreOrNull(path);
  EXPECT_THAT(store->LoadMap("loop"), StatusIs(absl::StatusCode::kDataLoss));
  absl::StatusOr<CheckReport> report = store->Check();
  ASSERT_TRUE(report.ok());
  ASSERT_FALSE(report->ok());
  EXPECT_THAT(report->problems.front(), HasSubstr("adaptive threshold state"));
}

TEST_F(SqliteMapStoreTest, CheckFindsBrokenInvariants) {
  const std::string path = Path("maps.db");
  MapLoop(path, "loop", 200, 0);
  {
    auto store = OpenStoreOrNull(path);
    absl::StatusOr<CheckReport> report = store->Check();
    ASSERT_TRUE(report.ok());
    EXPECT_TRUE(report->ok());
    EXPECT_EQ(report->maps, 1);
  }
  // Damage the map behind the store's back (foreign keys off, as any other tool might).
  RawSql(path,
         "PRAGMA foreign_keys = OFF; DELETE FROM templates WHERE id = 1; DELETE FROM experiences WHERE id = 2;"
         "UPDATE templates SET cells = x'00' WHERE id = 3;");
  auto store = OpenStoreOrNull(path);
  absl::StatusOr<CheckReport> report = store->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_FALSE(report->ok());
  const std::string all = absl::StrJoin(report->problems, "\n");
  EXPECT_THAT(all, HasSubstr("foreign key"));
  EXPECT_THAT(all, HasSubstr("templates ids are not dense"));
  EXPECT_THAT(all, HasSubstr("experiences ids are not dense"));
  EXPECT_THAT(all, HasSubstr("links have an end that does not exist"));
  EXPECT_THAT(all, HasSubstr("templates are not 40x15"));
  EXPECT_THAT(store->LoadMap("loop"), StatusIs(absl::StatusCode::kDataLoss));
}

// An id column holding what no uint32 can (2^32 would cast to 0, a valid id) is damage,
// named by its column, in every table that holds ids.
TEST_F(SqliteMapStoreTest, IdsBeyondUint32AreDamageNotWrappedAround) {
  const std::string path = Path("maps.db");
  MapLoop(path, "loop", 100, 0);
  ASSERT_THAT(OpenStoreOrNull(path)->LoadMap("loop"), IsOk());
  for (const auto& [update, column] : std::vector<std::pair<std::string, std::string>>{
           {"UPDATE places SET experience_id = 4294967296 WHERE id = 3", "places.experience_id"},
           {"UPDATE places SET run = -1 WHERE id = 0", "places.run"},
           {"UPDATE links SET to_id = 4294967297 WHERE id = 0", "links.to_id"},
           {"UPDATE experiences SET template_id = 4294967296 WHERE id = 1", "experiences.template_id"},
       }) {
    const std::string copy = Path("damaged.db");
    std::filesystem::copy_file(path, copy, std::filesystem::copy_options::overwrite_existing);
    RawSql(copy, "PRAGMA foreign_keys = OFF; " + update);
    absl::StatusOr<std::unique_ptr<Map>> loaded = OpenStoreOrNull(copy)->LoadMap("loop");
    EXPECT_THAT(loaded, StatusIs(absl::StatusCode::kDataLoss)) << update;
    EXPECT_THAT(loaded.status().message(), HasSubstr(column)) << loaded.status();
  }
}

TEST_F(SqliteMapStoreTest, RefusesFilesThatAreNotOursAndLeavesThemAlone) {
  const std::string text = Path("notes.txt");
  std::ofstream(text) << "these are my notes, not a database\n" << std::string(5000, 'x');
  const std::string text_before = testing::FileBytes(text);
  absl::Status s = OpenSqliteMapStore(text, {}).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kDataLoss));
  EXPECT_THAT(s.message(), HasSubstr("not a database"));
  EXPECT_EQ(testing::FileBytes(text), text_before);

  const std::string foreign = Path("foreign.db");
  RawSql(foreign, "CREATE TABLE photos (id INTEGER PRIMARY KEY, data BLOB); INSERT INTO photos VALUES (1, x'00');");
  const std::string foreign_before = testing::FileBytes(foreign);
  s = OpenSqliteMapStore(foreign, {}).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(s.message(), HasSubstr("not a RatSLAM map database"));
  EXPECT_EQ(testing::FileBytes(foreign), foreign_before);

  const std::string newer = Path("newer.db");
  ASSERT_NE(OpenStoreOrNull(newer), nullptr);
  RawSql(newer, "PRAGMA user_version = 99");
  const std::string newer_before = testing::FileBytes(newer);
  s = OpenSqliteMapStore(newer, {}).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(s.message(), HasSubstr("newer than this build"));
  EXPECT_EQ(testing::FileBytes(newer), newer_before);

  s = OpenSqliteMapStore(Path("missing.db"), ReadOnly()).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kNotFound));
  EXPECT_FALSE(fs::exists(Path("missing.db")));
  EXPECT_THAT(OpenSqliteMapStore(Path("missing.db"), NoCreate()), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(OpenSqliteMapStore(Path(""), {}), StatusIs(absl::StatusCode::kFailedPrecondition));  // a folder
}

TEST_F(SqliteMapStoreTest, CorruptPagesAreReportedNeverCrash) {
  const std::string path = Path("maps.db");
  MapLoop(path, "loop", 300, 0);
  {
    auto store = OpenStoreOrNull(path);
    ASSERT_TRUE(store->Vacuum().ok());  // everything into the main file
  }
  ASSERT_FALSE(fs::exists(path + "-wal") && fs::file_size(path + "-wal") > 0);
  // Overwrite pages in the middle of the file with garbage.
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    const auto size = static_cast<std::streamoff>(fs::file_size(path));
    ASSERT_GT(size, 40000);
    for (std::streamoff at = 8192; at + 700 < size; at += size / 5) {
      f.seekp(at);
      for (int i = 0; i < 700; ++i) f.put(static_cast<char>((i * 37 + 11) & 0xff));
    }
  }
  absl::StatusOr<std::unique_ptr<MapStore>> store = OpenSqliteMapStore(path, {});
  if (!store.ok()) {
    EXPECT_THAT(store, StatusIs(absl::StatusCode::kDataLoss)) << store.status();
    return;
  }
  absl::StatusOr<CheckReport> report = (*store)->Check();
  EXPECT_TRUE(!report.ok() || !report->ok()) << "the damage went unnoticed";
  absl::StatusOr<std::unique_ptr<Map>> loaded = (*store)->LoadMap("loop");
  if (!loaded.ok()) {
    EXPECT_THAT(loaded, StatusIs(absl::StatusCode::kDataLoss)) << loaded.status();
  }
}

TEST_F(SqliteMapStoreTest, ReadOnlyStoresNeverWrite) {
  const std::string path = Path("maps.db");
  MapLoop(path, "loop", 50, 0);
  {
    auto store = OpenStoreOrNull(path);
    ASSERT_TRUE(store->Vacuum().ok());
  }
  const std::string before = testing::FileBytes(path);
  auto store = OpenStoreOrNull(path, ReadOnly());
  EXPECT_TRUE(store->LoadMap("loop").ok());
  EXPECT_TRUE(store->GetStats("loop").ok());
  // Exporting reads the source only: a read-only store exports.
  EXPECT_THAT(store->ExportMap("loop", Path("loop.db")), IsOk());
  for (absl::Status s : {store->CreateMap("x", LoopOptions()).status(), store->DeleteMap("loop"),
                         store->OpenSession("loop", "c", SessionMode::kMapping, false, /*write_access=*/true).status(),
                         store->Vacuum()}) {
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kFailedPrecondition));
    EXPECT_THAT(s.message(), HasSubstr("read-only"));
  }
  store.reset();
  EXPECT_EQ(testing::FileBytes(path), before);
}

// 0 when opening `path` for writing fails with a clear FailedPrecondition.
int ExpectPermissionError(const std::string& path) {
  absl::Status s = OpenSqliteMapStore(path, {}).status();
  if (s.code() != absl::StatusCode::kFailedPrecondition) return 1;
  if (s.message().find("can only be read") == absl::string_view::npos) return 2;
  return 0;
}

TEST_F(SqliteMapStoreTest, AFileWithoutWritePermissionIsAClearError) {
  const std::string path = Path("maps.db");
  ASSERT_NE(OpenStoreOrNull(path), nullptr);
  ASSERT_EQ(chmod(path.c_str(), 0444), 0);
  const std::string before = testing::FileBytes(path);
  if (geteuid() != 0) {
    EXPECT_EQ(ExpectPermissionError(path), 0);
  } else {
    // Root writes through permissions: try as an unprivileged user, in a child process.
    const pid_t child = fork();
    ASSERT_GE(child, 0);
    if (child == 0) _exit(setuid(65534) != 0 ? 3 : ExpectPermissionError(path));
    int status = 0;
    ASSERT_EQ(waitpid(child, &status, 0), child);
    ASSERT_TRUE(WIFEXITED(status));
    EXPECT_EQ(WEXITSTATUS(status), 0) << "1: wrong code, 2: unclear message, 3: could not drop privileges";
  }
  EXPECT_EQ(testing::FileBytes(path), before);
}

TEST_F(SqliteMapStoreTest, AFullDatabaseFailsTheCommitAndKeepsWhatWasCommitted) {
  const std::string path = Path("maps.db");
  StoreOptions small;
  small.set_max_size_mib(1);
  auto store = OpenStoreOrNull(path, WithStore(small));
  RatSlamOptions options = LoopOptions();
  ASSERT_TRUE(store->CreateMap("noise", options).ok());
  auto engine = std::move(*Engine::Create(options));
  auto map = engine->NewMap();
  Agent agent = engine->NewAgent();
  auto writer = std::move(*store->OpenWriter("noise", *map));
  const uint32_t session =
      store->OpenSession("noise", "robot", SessionMode::kMapping, false, /*write_access=*/true)->session.id;
  const std::vector<testing::StoredFrame> frames = testing::NoiseFrames(3000, 160, 60, 3);
  FrameResult result;
  uint32_t committed = 0;
  absl::Status full;
  for (const testing::StoredFrame& frame : frames) {
    ASSERT_TRUE(engine->Step(*map, agent, frame.frame(), &result).ok());
    writer->Record(session, agent.frames, result);
    full = writer->Commit(*map);
    if (!full.ok()) break;
    committed = map->templates().size();
  }
  ASSERT_THAT(full, StatusIs(absl::StatusCode::kResourceExhausted)) << full;
  EXPECT_THAT(full.message(), HasSubstr("full"));
  EXPECT_GT(committed, 100u);
  // Retrying while still full fails the same way and changes nothing.
  EXPECT_THAT(writer->Commit(*map), StatusIs(absl::StatusCode::kResourceExhausted));
  writer.reset();
  store.reset();

  auto reopened = OpenStoreOrNull(path);
  absl::StatusOr<CheckReport> report = reopened->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok()) << report->problems.front();
  absl::StatusOr<std::unique_ptr<Map>> loaded = reopened->LoadMap("noise");
  ASSERT_THAT(loaded, IsOk());
  EXPECT_EQ((*loaded)->templates().size(), committed);
  // With room again (no cap), the rest goes in.
  auto more = std::move(*reopened->OpenWriter("noise", **loaded));
  EXPECT_TRUE(more->Commit(**loaded).ok());
}

// The first schema version, frozen as it shipped: migrations must bring such files forward.
constexpr char kVersion1Schema[] = R"sql(
CREATE TABLE maps (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE, created_at TEXT NOT NULL, options BLOB NOT NULL);
CREATE TABLE sessions (map_id INTEGER NOT NULL REFERENCES maps(id), id INTEGER NOT NULL, client_name TEXT NOT NULL,
  mode INTEGER NOT NULL, started_at TEXT NOT NULL, ended_at TEXT, closed_cleanly INTEGER NOT NULL DEFAULT 0,
  frames INTEGER NOT NULL DEFAULT 0, PRIMARY KEY (map_id, id));
CREATE TABLE templates (map_id INTEGER NOT NULL REFERENCES maps(id), id INTEGER NOT NULL, width INTEGER NOT NULL,
  height INTEGER NOT NULL, mean, cells BLOB NOT NULL, pc_x, pc_y, pc_th, session_id INTEGER, frame INTEGER,
  PRIMARY KEY (map_id, id), FOREIGN KEY (map_id, session_id) REFERENCES sessions(map_id, id));
CREATE TABLE experiences (map_id INTEGER NOT NULL REFERENCES maps(id), id INTEGER NOT NULL, x, y, th,
  template_id INTEGER NOT NULL, pc_x, pc_y, pc_th, session_id INTEGER, frame INTEGER, PRIMARY KEY (map_id, id),
  FOREIGN KEY (map_id, template_id) REFERENCES templates(map_id, id),
  FOREIGN KEY (map_id, session_id) REFERENCES sessions(map_id, id));
CREATE INDEX experiences_by_template ON experiences (map_id, template_id);
CREATE TABLE links (map_id INTEGER NOT NULL REFERENCES maps(id), id INTEGER NOT NULL, from_id INTEGER NOT NULL,
  to_id INTEGER NOT NULL, d, heading, facing, dt, kind INTEGER NOT NULL, PRIMARY KEY (map_id, id),
  FOREIGN KEY (map_id, from_id) REFERENCES experiences(map_id, id),
  FOREIGN KEY (map_id, to_id) REFERENCES experiences(map_id, id));
CREATE INDEX links_from ON links (map_id, from_id);
CREATE INDEX links_to ON links (map_id, to_id);
PRAGMA application_id = 1381190733;
PRAGMA user_version = 1;
)sql";

TEST_F(SqliteMapStoreTest, MigratesAVersion1Database) {
  static_assert(kApplicationId == 1381190733);
  const std::string path = Path("v1.db");
  // One threshold: the maps whose places can be rebuilt (Map::RebuildPlaces).
  RatSlamOptions options = LoopOptions();
  options.mutable_local_view()->clear_vt_create_threshold();
  options.mutable_local_view()->clear_vt_recognize_threshold();
  options.mutable_local_view()->set_vt_match_threshold(0.03);
  std::string options_hex;
  for (unsigned char c : options.SerializeAsString()) options_hex += absl::StrFormat("%02x", c);
  const std::string cells(600, 'A');
  std::string cells_hex;
  for (unsigned char c : cells) cells_hex += absl::StrFormat("%02x", c);
  RawSql(path, absl::StrCat(kVersion1Schema, "INSERT INTO maps VALUES (1, 'old', '2026-01-02T03:04:05.000Z', x'",
                            options_hex, "');",
                            "INSERT INTO sessions VALUES (1, 1, 'rover', 1, '2026-01-02T03:04:05.000Z', "
                            "'2026-01-02T04:00:00.000Z', 1, 3);",
                            "INSERT INTO templates VALUES (1, 0, 40, 15, 0.25, x'", cells_hex, "', 1, 2, 3, 1, 0);",
                            "INSERT INTO templates VALUES (1, 1, 40, 15, 0.25, x'", cells_hex, "', 4, 5, 6, 1, 2);",
                            "INSERT INTO experiences VALUES (1, 0, 0.0, 0.0, 0.0, 0, 1, 2, 3, 1, 0);",
                            "INSERT INTO experiences VALUES (1, 1, 2.5, -1.0, 0.5, 1, 4, 5, 6, 1, 2);",
                            "INSERT INTO links VALUES (1, 0, 0, 1, 2.7, -0.4, 0.5, 0.4, 1);"));
  ASSERT_EQ(RawQueryInt(path, "PRAGMA user_version"), 1);

  auto store = OpenStoreOrNull(path);
  EXPECT_EQ(RawQueryInt(path, "PRAGMA user_version"), kSchemaVersion);
  absl::StatusOr<MapInfo> info = store->GetMap("old");
  ASSERT_THAT(info, IsOk());
  EXPECT_EQ(info->updated_at, "2026-01-02T03:04:05.000Z");  // filled from created_at
  absl::StatusOr<std::unique_ptr<Map>> map = store->LoadMap("old");
  ASSERT_THAT(map, IsOk());
  EXPECT_EQ((*map)->templates().size(), 2u);
  EXPECT_EQ((*map)->graph().experience(1).x, 2.5);
  EXPECT_EQ((*map)->graph().links()[0].d, 2.7);
  // Mapped before the place index: it loads without one (localised by its landmarks).
  EXPECT_TRUE((*map)->places().empty());
  absl::StatusOr<std::vector<SessionInfo>> sessions = store->ListSessions("old");
  ASSERT_TRUE(sessions.ok());
  ASSERT_THAT(*sessions, SizeIs(1));
  EXPECT_FALSE((*sessions)[0].has_agent_state);  // version 1 kept no agent states
  // Version 2's additions work on the migrated file.
  absl::StatusOr<OpenedSession> session =
      store->OpenSession("old", "rover", SessionMode::kMapping, true, /*write_access=*/true);
  ASSERT_THAT(session, IsOk());
  EXPECT_FALSE(session->resume_state.has_value());
  absl::StatusOr<CheckReport> report = store->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok()) << report->problems.front();

  // ratslam-map rebuild-places: the places its graph can rebuild, stored for the next
  // load; one per experience, along the link between them. Once only.
  absl::StatusOr<uint32_t> rebuilt = RebuildPlaceIndex(*store, "old");
  ASSERT_THAT(rebuilt, IsOk());
  EXPECT_EQ(*rebuilt, 2u);
  absl::StatusOr<std::unique_ptr<Map>> reloaded = store->LoadMap("old");
  ASSERT_THAT(reloaded, IsOk());
  ASSERT_EQ((*reloaded)->places().size(), 2u);
  EXPECT_EQ((*reloaded)->places().place(1).experience, 1u);
  EXPECT_EQ((*reloaded)->places().place(1).distance, 2.7);
  absl::StatusOr<MapStats> stats = store->GetStats("old");
  ASSERT_THAT(stats, IsOk());
  EXPECT_EQ(stats->places, 2u);
  EXPECT_THAT(RebuildPlaceIndex(*store, "old"),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("map 'old': the map has a place index")));
  EXPECT_THAT(RebuildPlaceIndex(*store, "nope"), StatusIs(absl::StatusCode::kNotFound));
  report = store->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok()) << report->problems.front();

  // A version-1 file opened read-only is not migrated, and says so.
  const std::string untouched = Path("v1-ro.db");
  RawSql(untouched, kVersion1Schema);
  absl::Status s = OpenSqliteMapStore(untouched, ReadOnly()).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(s.message(), HasSubstr("needs migrating"));
  EXPECT_EQ(RawQueryInt(untouched, "PRAGMA user_version"), 1);
}

}  // namespace
}  // namespace ratslam::storage
