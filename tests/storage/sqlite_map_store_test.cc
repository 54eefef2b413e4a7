#include "storage/sqlite_map_store.h"
#include "storage/live_map.h"

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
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

ImportOptions ImportAs(const std::string& name) {
  ImportOptions options;
  options.as_name = name;
  return options;
}

ImportOptions Replacing() {
  ImportOptions options;
  options.replace = true;
  return options;
}

std::string SnapshotBytes(const Map& map) {
  std::string bytes;
  map.ToSnapshot().SerializeToString(&bytes);
  return bytes;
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

TEST_F(SqliteMapStoreTest, CreatesListsAndDeletesMaps) {
  auto store = OpenStoreOrNull(Path("maps.db"));
  absl::StatusOr<MapInfo> created = store->CreateMap("campus", LoopOptions());
  ASSERT_THAT(created, IsOk());
  EXPECT_EQ(created->name, "campus");
  EXPECT_THAT(created->created_at, HasSubstr("T"));
  EXPECT_EQ(created->options.SerializeAsString(), LoopOptions().SerializeAsString());
  ASSERT_TRUE(store->CreateMap("garage", RatSlamOptions()).ok());

  EXPECT_THAT(store->CreateMap("campus", LoopOptions()), StatusIs(absl::StatusCode::kAlreadyExists));
  absl::StatusOr<std::vector<MapInfo>> maps = store->ListMaps();
  ASSERT_TRUE(maps.ok());
  ASSERT_THAT(*maps, SizeIs(2));
  EXPECT_EQ((*maps)[0].name, "campus");
  EXPECT_EQ((*maps)[1].name, "garage");

  ASSERT_TRUE(store->DeleteMap("campus").ok());
  EXPECT_THAT(store->GetMap("campus"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store->DeleteMap("campus"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_TRUE(store->GetMap("garage").ok());
}

TEST_F(SqliteMapStoreTest, RejectsBadNamesAndOptions) {
  auto store = OpenStoreOrNull(Path("maps.db"));
  for (const char* name : {"", "../etc/passwd", "a/b", "has space", ".hidden", "-flag", "tab\there"}) {
    absl::Status s = store->CreateMap(name, LoopOptions()).status();
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument)) << name;
  }
  EXPECT_EQ(store->CreateMap(std::string(129, 'a'), LoopOptions()).status().code(), absl::StatusCode::kInvalidArgument);
  RatSlamOptions bad = LoopOptions();
  bad.mutable_local_view()->set_vt_shift_match(-1);
  absl::Status s = store->CreateMap("ok-name_1.0", bad).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("local_view.vt_shift_match"));
  EXPECT_TRUE(store->CreateMap("ok-name_1.0", LoopOptions()).ok());

  StoreOptions options;
  options.set_checkpoint_every_frames(0);
  absl::Status bad_store = OpenSqliteMapStore(Path("other.db"), WithStore(options)).status();
  EXPECT_THAT(bad_store, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(bad_store.message(), HasSubstr("checkpoint_every_frames"));
}

TEST_F(SqliteMapStoreTest, ReloadedMapIsIdenticalAfterACheckpoint) {
  const std::string path = Path("maps.db");
  std::unique_ptr<Map> mapped = MapLoop(path, "loop", 300, 0);
  ASSERT_GT(mapped->templates().size(), 5u);
  ASSERT_GT(mapped->graph().links().size(), 5u);

  auto store = OpenStoreOrNull(path);  // a new connection: nothing cached
  absl::StatusOr<std::unique_ptr<Map>> loaded = store->LoadMap("loop");
  ASSERT_THAT(loaded, IsOk());
  EXPECT_EQ(SnapshotBytes(**loaded), SnapshotBytes(*mapped));
}

TEST_F(SqliteMapStoreTest, EveryCommitHoldsTheNewElementsAndCheckpointsMovePoses) {
  const std::string path = Path("maps.db");
  std::unique_ptr<Map> mapped = MapLoop(path, "loop", 500, 0, /*close=*/false);
  auto store = OpenStoreOrNull(path);
  absl::StatusOr<std::unique_ptr<Map>> loaded = store->LoadMap("loop");
  ASSERT_THAT(loaded, IsOk());
  // Commits alone store every template, experience and link exactly...
  ASSERT_EQ((*loaded)->templates().size(), mapped->templates().size());
  for (uint32_t id = 0; id < mapped->templates().size(); ++id) {
    ASSERT_TRUE(std::ranges::equal((*loaded)->templates().cells(id), mapped->templates().cells(id)));
  }
  ASSERT_EQ((*loaded)->graph().size(), mapped->graph().size());
  ASSERT_EQ((*loaded)->graph().links().size(), mapped->graph().links().size());
  for (size_t i = 0; i < mapped->graph().links().size(); ++i) {
    EXPECT_EQ((*loaded)->graph().links()[i].from, mapped->graph().links()[i].from);
    EXPECT_EQ((*loaded)->graph().links()[i].to, mapped->graph().links()[i].to);
    EXPECT_EQ((*loaded)->graph().links()[i].d, mapped->graph().links()[i].d);
  }
  // ... but poses as they were when each experience was made: relaxation moved them since
  // (there were loop closures), and only a checkpoint writes moved poses.
  int moved = 0;
  for (uint32_t id = 0; id < mapped->graph().size(); ++id) {
    moved += (*loaded)->graph().experience(id).x != mapped->graph().experience(id).x;
  }
  EXPECT_GT(moved, 0);
}

TEST_F(SqliteMapStoreTest, StoresProvenanceAndSessions) {
  const std::string path = Path("maps.db");
  std::unique_ptr<Map> mapped = MapLoop(path, "loop", 120, 50);
  EXPECT_EQ(RawQueryInt(path, "SELECT count(*) FROM templates WHERE session_id = 1 AND frame IS NOT NULL"),
            mapped->templates().size());
  EXPECT_EQ(RawQueryInt(path, "SELECT count(*) FROM experiences WHERE session_id = 1 AND frame < 120"),
            mapped->graph().size());
  EXPECT_EQ(RawQueryInt(path, "SELECT frame FROM templates WHERE id = 0"), 0);

  auto store = OpenStoreOrNull(path);
  absl::StatusOr<std::vector<SessionInfo>> sessions = store->ListSessions("loop");
  ASSERT_TRUE(sessions.ok());
  ASSERT_THAT(*sessions, SizeIs(1));
  EXPECT_EQ((*sessions)[0].client_name, "robot");
  EXPECT_TRUE((*sessions)[0].closed_cleanly);
  EXPECT_TRUE((*sessions)[0].ended_at.has_value());
  EXPECT_EQ((*sessions)[0].frames, 120u);
  EXPECT_TRUE((*sessions)[0].has_agent_state);

  EXPECT_THAT(store->CloseSession("loop", 1, nullptr, true), StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(store->CloseSession("loop", 7, nullptr, true), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store->CloseSession("nope", 1, nullptr, true), StatusIs(absl::StatusCode::kNotFound));

  // A resumed session continues the client's latest saved state; another client's does not.
  absl::StatusOr<OpenedSession> resumed =
      store->OpenSession("loop", "robot", SessionMode::kMapping, true, /*write_access=*/true);
  ASSERT_THAT(resumed, IsOk());
  EXPECT_EQ(resumed->session.id, 2u);
  EXPECT_EQ(resumed->session.resumed_from, 1u);
  ASSERT_TRUE(resumed->resume_state.has_value());
  EXPECT_EQ(resumed->resume_state->frames(), 120u);
  absl::StatusOr<OpenedSession> other =
      store->OpenSession("loop", "other", SessionMode::kLocalization, true, /*write_access=*/true);
  ASSERT_TRUE(other.ok());
  EXPECT_FALSE(other->resume_state.has_value());

  // Sessions left open by a process that died are ended, not cleanly.
  absl::StatusOr<int> abandoned = store->EndAbandonedSessions();
  ASSERT_TRUE(abandoned.ok());
  EXPECT_EQ(*abandoned, 2);
  sessions = store->ListSessions("loop");
  ASSERT_TRUE(sessions.ok());
  EXPECT_FALSE((*sessions)[1].closed_cleanly);
  EXPECT_TRUE((*sessions)[1].ended_at.has_value());
  EXPECT_EQ((*sessions)[2].mode, SessionMode::kLocalization);
}

TEST_F(SqliteMapStoreTest, OneWriterPerMapThatMatchesTheStore) {
  auto store = OpenStoreOrNull(Path("maps.db"));
  ASSERT_TRUE(store->CreateMap("loop", LoopOptions()).ok());
  auto engine = std::move(*Engine::Create(LoopOptions()));
  auto map = engine->NewMap();
  {
    absl::StatusOr<std::unique_ptr<MapWriter>> writer = store->OpenWriter("loop", *map);
    ASSERT_TRUE(writer.ok());
    EXPECT_THAT(store->OpenWriter("loop", *map), StatusIs(absl::StatusCode::kFailedPrecondition));
    EXPECT_THAT(store->DeleteMap("loop"), StatusIs(absl::StatusCode::kFailedPrecondition));
  }
  EXPECT_THAT(store->OpenWriter("missing", *map), StatusIs(absl::StatusCode::kNotFound));
  // A map in memory that is ahead of the store is refused.
  Agent agent = engine->NewAgent();
  FrameResult result;
  ASSERT_TRUE(engine->Step(*map, agent, LoopFrames()[0].frame(), &result).ok());
  ASSERT_EQ(map->templates().size(), 1u);
  absl::Status s = store->OpenWriter("loop", *map).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(s.message(), HasSubstr("not what the store holds"));
}

TEST_F(SqliteMapStoreTest, ReportsMapSizes) {
  const std::string path = Path("maps.db");
  std::unique_ptr<Map> mapped = MapLoop(path, "loop", 400, 100);
  auto store = OpenStoreOrNull(path);
  ASSERT_TRUE(store->CreateMap("empty", LoopOptions()).ok());
  absl::StatusOr<MapStats> stats = store->GetStats("loop");
  ASSERT_THAT(stats, IsOk());
  EXPECT_EQ(stats->templates, mapped->templates().size());
  EXPECT_EQ(stats->experiences, mapped->graph().size());
  EXPECT_EQ(stats->links, mapped->graph().links().size());
  EXPECT_EQ(stats->places, mapped->places().size());
  EXPECT_GT(stats->places, 0u);
  EXPECT_EQ(stats->sessions, 1u);
  EXPECT_EQ(stats->open_sessions, 0u);
  // 40x15 cells per template at least, and the pages of the rest.
  EXPECT_GE(stats->template_bytes, stats->templates * 600);
  EXPECT_GT(stats->graph_bytes, stats->experiences * 8 * 6);
  EXPECT_GE(stats->place_bytes, stats->places * 512);  // a 32x16 descriptor a place
  EXPECT_EQ(stats->map_bytes, stats->template_bytes + stats->graph_bytes + stats->place_bytes + stats->session_bytes);
  EXPECT_GE(stats->database_bytes, stats->map_bytes);
  EXPECT_FALSE(stats->last_update.empty());

  absl::StatusOr<MapStats> empty = store->GetStats("empty");
  ASSERT_TRUE(empty.ok());
  EXPECT_EQ(empty->templates, 0u);
  EXPECT_EQ(empty->map_bytes, 0u);
  EXPECT_THAT(store->GetStats("nope"), StatusIs(absl::StatusCode::kNotFound));
}

TEST_F(SqliteMapStoreTest, ExportsAStandaloneFileAndImportsIt) {
  const std::string path = Path("maps.db");
  std::unique_ptr<Map> mapped = MapLoop(path, "loop", 250, 0);
  auto store = OpenStoreOrNull(path, ReadOnly());  // exporting never writes the source
  const std::string exported = Path("loop.db");
  ASSERT_TRUE(store->ExportMap("loop", exported).ok());
  EXPECT_FALSE(fs::exists(exported + ".partial"));
  EXPECT_FALSE(fs::exists(exported + "-wal"));  // one self-contained file

  // Never over an existing file.
  const std::string before = testing::FileBytes(exported);
  EXPECT_THAT(store->ExportMap("loop", exported), StatusIs(absl::StatusCode::kAlreadyExists));
  EXPECT_EQ(testing::FileBytes(exported), before);
  EXPECT_THAT(store->ExportMap("nope", Path("nope.db")), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_FALSE(fs::exists(Path("nope.db")));

  auto other = OpenStoreOrNull(Path("other.db"));
  ASSERT_TRUE(other->CreateMap("loop", RatSlamOptions()).ok());  // a clash
  absl::Status clash = other->ImportMap(exported, {}).status();
  EXPECT_THAT(clash, StatusIs(absl::StatusCode::kAlreadyExists));
  EXPECT_THAT(clash.message(), HasSubstr("another name"));

  absl::StatusOr<MapInfo> renamed = other->ImportMap(exported, ImportAs("loop-copy"));
  ASSERT_THAT(renamed, IsOk());
  EXPECT_EQ(renamed->name, "loop-copy");
  absl::StatusOr<MapInfo> replaced = other->ImportMap(exported, Replacing());
  ASSERT_THAT(replaced, IsOk());
  for (const char* name : {"loop", "loop-copy"}) {
    absl::StatusOr<std::unique_ptr<Map>> loaded = other->LoadMap(name);
    ASSERT_THAT(loaded, IsOk());
    EXPECT_EQ(SnapshotBytes(**loaded), SnapshotBytes(*mapped)) << name;
    absl::StatusOr<std::vector<SessionInfo>> sessions = other->ListSessions(name);
    ASSERT_TRUE(sessions.ok());
    ASSERT_THAT(*sessions, SizeIs(1));
    EXPECT_TRUE((*sessions)[0].has_agent_state);
  }
  absl::StatusOr<CheckReport> report = other->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok()) << report->problems.front();

  // A file holding several maps needs the one to take named.
  EXPECT_EQ(OpenStoreOrNull(Path("third.db"))->ImportMap(Path("other.db"), {}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// An import reads a file from anyone: one that is not exactly a map database, or whose map
// would fail `ratslam-map check`, is refused with the reason, and leaves the store as it was.
TEST_F(SqliteMapStoreTest, ImportsOnlyFilesThatAreExactlyAMapDatabaseThatChecks) {
  const std::string path = Path("maps.db");
  MapLoop(path, "loop", 300, 0);
  auto store = OpenStoreOrNull(path);
  int files = 0;
  auto exported = [&](const std::string& damage) {
    const std::string file = Path(absl::StrCat("upload-", files++, ".db"));
    EXPECT_TRUE(store->ExportMap("loop", file).ok());
    if (!damage.empty()) RawSql(file, "PRAGMA foreign_keys = OFF; " + damage);
    return file;
  };
  auto other = OpenStoreOrNull(Path("other.db"));
  ImportOptions bounded;
  bounded.timeout = absl::Seconds(30);  // a regression fails the test, never hangs it
  auto refused = [&](const std::string& file, const std::string& why) {
    absl::Status s = other->ImportMap(file, bounded).status();
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument)) << s;
    EXPECT_THAT(s.message(), HasSubstr(why));
    EXPECT_THAT(*other->ListMaps(), SizeIs(0));
  };
  // Sessions as a view over an endless recursive query: the copy would never end.
  refused(exported("DROP TABLE sessions; CREATE VIEW sessions (map_id, id, client_name, mode, started_at, "
                   "ended_at, closed_cleanly, frames, resumed_from) AS WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL "
                   "SELECT x + 1 FROM c) SELECT 1, x, 'robot', 1, '', NULL, 0, 0, NULL FROM c;"),
          "view");
  refused(exported("CREATE TRIGGER t AFTER INSERT ON maps BEGIN SELECT 1; END;"), "trigger");
  refused(exported("CREATE INDEX extra ON templates (mean);"), "schema");
  refused(exported("ALTER TABLE links ADD COLUMN note;"), "schema");
  // Rows that SQLite takes but the map does not.
  refused(exported("UPDATE agent_states SET state = x'deadbeef';"), "agent state");
  refused(exported("UPDATE templates SET width = 41 WHERE id = 0;"), "templates are not 40x15");
  refused(exported("DELETE FROM templates WHERE id = 3;"), "refers to a missing row");

  // A session that never ended runs nowhere here: imported as ended, not cleanly.
  ASSERT_TRUE(other->ImportMap(exported("UPDATE sessions SET ended_at = NULL, closed_cleanly = 0;"), bounded).ok());
  absl::StatusOr<std::vector<SessionInfo>> sessions = other->ListSessions("loop");
  ASSERT_TRUE(sessions.ok());
  ASSERT_THAT(*sessions, SizeIs(1));
  EXPECT_TRUE((*sessions)[0].ended_at.has_value());
  EXPECT_FALSE((*sessions)[0].closed_cleanly);
  EXPECT_EQ(other->GetStats("loop")->open_sessions, 0u);
  absl::StatusOr<CheckReport> report = other->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok()) << report->problems.front();
}

// Each step on the file's bytes is bounded in time and can be cancelled; either leaves
// nothing imported.
TEST_F(SqliteMapStoreTest, AnImportStopsAtItsDeadlineOrWhenCancelled) {
  const std::string path = Path("maps.db");
  MapLoop(path, "loop", 300, 0);
  const std::string file = Path("loop.db");
  ASSERT_TRUE(OpenStoreOrNull(path)->ExportMap("loop", file).ok());
  auto other = OpenStoreOrNull(Path("other.db"));
  ImportOptions late;
  late.timeout = absl::Nanoseconds(1);
  absl::Status s = other->ImportMap(file, late).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kDeadlineExceeded)) << s;
  EXPECT_THAT(s.message(), HasSubstr("nothing was imported"));
  ImportOptions cancelled;
  cancelled.cancelled = [] { return true; };
  EXPECT_THAT(other->ImportMap(file, cancelled), StatusIs(absl::StatusCode::kCancelled));
  EXPECT_THAT(*other->ListMaps(), SizeIs(0));
  // The store is untouched and the same file imports when given the time.
  ASSERT_TRUE(other->ImportMap(file, {}).ok());
  EXPECT_THAT(*other->ListMaps(), SizeIs(1));
}

// An adaptive map's thresholds are stored at checkpoints, reported with its sizes, and
// travel with its exports; a state that does not parse is damage, found by Check.
TEST_F(SqliteMapStoreTest, AdaptiveThresholdsAreStoredAtCheckpointsAndTravelWithTheMap) {
  const std::string path = Path("maps.db");
  const RatSlamOptions options = AdaptiveLoopOptions();
  std::unique_ptr<Map> mapped = MapLoop(path, "loop", 300, 0, /*close=*/true, options);
  ASSERT_NE(mapped->adaptive_thresholds(), nullptr);
  ASSERT_GT(mapped->adaptive_thresholds()->samples(), 0u);
  {
    auto store = OpenStoreOrNull(path, ReadOnly());
    absl::StatusOr<MapStats> stats = store->GetStats("loop");
    ASSERT_THAT(stats, IsOk());
    EXPECT_TRUE(stats->adaptive_thresholds);
    EXPECT_EQ(stats->threshold_samples, mapped->adaptive_thresholds()->samples());
    EXPECT_EQ(stats->thresholds.create, mapped->thresholds().create);
    EXPECT_EQ(stats->thresholds.recognize, mapped->thresholds().recognize);
    absl::StatusOr<std::unique_ptr<Map>> loaded = store->LoadMap("loop");
    ASSERT_THAT(loaded, IsOk());
    EXPECT_EQ(SnapshotBytes(**loaded), SnapshotBytes(*mapped));
    ASSERT_TRUE(store->ExportMap("loop", Path("loop.db")).ok());
  }
  auto other = OpenStoreOrNull(Path("other.db"));
  ASSERT_TRUE(other->ImportMap(Path("loop.db"), ImportAs("copy")).ok());
  absl::StatusOr<std::unique_ptr<Map>> copy = other->LoadMap("copy");
  ASSERT_THAT(copy, IsOk());
  EXPECT_EQ(SnapshotBytes(**copy), SnapshotBytes(*mapped));
  // The map as kept travels with it.
  ASSERT_EQ((*copy)->solved_poses().size(), mapped->graph().size());
  EXPECT_EQ((*copy)->solved_poses().back().x, mapped->solved_poses().back().x);

  // A fixed map reports its options' thresholds, and nothing adaptive.
  MapLoop(path, "fixed", 50, 0);
  absl::StatusOr<MapStats> fixed = OpenStoreOrNull(path)->GetStats("fixed");
  ASSERT_TRUE(fixed.ok());
  EXPECT_FALSE(fixed->adaptive_thresholds);
  EXPECT_EQ(fixed->thresholds.create, LoopOptions().local_view().vt_create_threshold());
  EXPECT_EQ(fixed->thresholds.recognize, LoopOptions().local_view().vt_recognize_threshold());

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

TEST_F(SqliteMapStoreTest, NegativeZeroSurvivesTheRoundTrip) {
  // REAL columns would store -0.0 as the integer 0; a resumed run would then diverge.
  auto store = OpenStoreOrNull(Path("maps.db"));
  ASSERT_TRUE(store->CreateMap("z", LoopOptions()).ok());
  auto engine = std::move(*Engine::Create(LoopOptions()));
  auto map = engine->NewMap();
  auto writer = std::move(*store->OpenWriter("z", *map));
  const std::vector<uint8_t> cells(600, 7);
  const uint32_t t = map->AddTemplate(cells, -0.0, 1.0, -0.0);
  Experience e;
  e.x = -0.0;
  e.y = 1e-300;
  e.th = -0.0;
  e.template_id = t;
  map->AttachExperience(t, map->mutable_graph().AddExperience(e));
  ASSERT_TRUE(writer->Commit(*map).ok());
  absl::StatusOr<std::unique_ptr<Map>> loaded = store->LoadMap("z");
  ASSERT_TRUE(loaded.ok());
  EXPECT_TRUE(std::signbit((*loaded)->graph().experience(0).x));
  EXPECT_TRUE(std::signbit((*loaded)->graph().experience(0).th));
  EXPECT_TRUE(std::signbit((*loaded)->template_info(0).pc_x));
  EXPECT_EQ(SnapshotBytes(**loaded), SnapshotBytes(*map));
}

}  // namespace
}  // namespace ratslam::storage
