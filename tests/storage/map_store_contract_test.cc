// The MapStore contract (storage/map_store.h), held by every implementation; and the
// in-memory and PostgreSQL stores keeping exactly what the SQLite store keeps for the same
// frames. What only one store does (SQLite's files, PostgreSQL's processes sharing a
// database) is in its own test.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "core/engine.h"
#include "core/map.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/live_map.h"
#include "storage/map_store.h"
#include "storage/memory_map_store.h"
#include "storage/sqlite_map_store.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::storage {
namespace {

namespace fs = std::filesystem;
using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using testing::AdaptiveLoopOptions;
using testing::CheckpointEvery;
using ::testing::ElementsAre;
using ::testing::Field;
using ::testing::HasSubstr;
using testing::LoopFrames;
using testing::LoopOptions;
using testing::MapFrames;
using ::testing::Not;
using testing::RawSql;
using ::testing::SizeIs;
using testing::StoreKind;

std::string SnapshotBytes(const Map& map) { return map.ToSnapshot().SerializeAsString(); }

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

class MapStoreContractTest : public testing::TempDirTest, public ::testing::WithParamInterface<StoreKind> {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (!testing::StoreAvailable(GetParam())) GTEST_SKIP() << "PostgreSQL is not installed";
    store_ = testing::NewStore(GetParam(), Path("maps.db"), &database_);
    ASSERT_NE(store_, nullptr);
  }

  // The store opened again on the same data, as a restarted server would: what it gives
  // back was read from the store, not cached. The memory store lives in this process only,
  // so it stays as it is.
  void Reopen() {
    if (GetParam() == StoreKind::kMemory) return;
    store_.reset();  // closed first, as a process that stopped
    store_ = testing::ReopenStore(GetParam(), Path("maps.db"), database_);
    ASSERT_NE(store_, nullptr);
  }

  // Another new, empty store of the same kind, to import into.
  std::unique_ptr<MapStore> OtherStore(const std::string& file) {
    std::unique_ptr<MapStore> other = testing::NewStore(GetParam(), Path(file));
    EXPECT_NE(other, nullptr);
    return other;
  }

  // Export and import write and read the SQLite file format, which the memory store does
  // not (MemoryMapStoreTest checks that it says so).
  bool Exports() const { return GetParam() != StoreKind::kMemory; }

  // Maps `frames` of the loop into a new map `name`, one session, committing every frame
  // and checkpointing every `checkpoint_every` (0: never); returns the map as it is in
  // memory.
  std::unique_ptr<Map> MapLoop(const std::string& name, size_t frames, size_t checkpoint_every, bool close = true,
                               const RatSlamOptions& options = LoopOptions()) {
    EXPECT_THAT(store_->CreateMap(name, options), IsOk());
    auto live = LiveMap::Open(*store_, name, std::make_unique<Map>(options), CheckpointEvery(checkpoint_every));
    EXPECT_THAT(live, IsOk());
    if (!live.ok()) return std::make_unique<Map>(options);
    auto session = (*live)->OpenSession("robot", SessionMode::kMapping, false);
    EXPECT_THAT(session, IsOk());
    EXPECT_THAT(MapFrames(**live, **session, LoopFrames(), 0, frames, nullptr), IsOk());
    // Ending it solves the map as kept, as a server does when a session ends.
    if (close) {
      EXPECT_THAT((*live)->End(*session, true), IsOk());
    }
    absl::StatusOr<std::unique_ptr<Map>> map = Map::FromSnapshot((*live)->map().ToSnapshot());
    EXPECT_THAT(map, IsOk());
    return map.ok() ? std::move(*map) : std::make_unique<Map>(options);
  }

  std::unique_ptr<MapStore> store_;
  v1::PostgresqlOptions database_;  // of a PostgreSQL store
};

TEST_P(MapStoreContractTest, CreatesListsAndDeletesMapsByName) {
  ASSERT_THAT(store_->CreateMap("b", RatSlamOptions()), IsOk());  // the defaults are a valid map's
  absl::StatusOr<MapInfo> a = store_->CreateMap("a", LoopOptions());
  ASSERT_THAT(a, IsOk());
  EXPECT_EQ(a->name, "a");
  EXPECT_THAT(a->created_at, HasSubstr("T"));  // ISO 8601
  EXPECT_EQ(a->options.SerializeAsString(), LoopOptions().SerializeAsString());

  EXPECT_THAT(store_->CreateMap("a", LoopOptions()), StatusIs(absl::StatusCode::kAlreadyExists));
  absl::StatusOr<std::vector<MapInfo>> maps = store_->ListMaps();
  ASSERT_THAT(maps, IsOk());
  EXPECT_THAT(*maps, ElementsAre(Field(&MapInfo::name, "a"), Field(&MapInfo::name, "b")));
  EXPECT_THAT(store_->GetMap("nowhere"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store_->LoadMap("nowhere"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store_->GetStats("nowhere"), StatusIs(absl::StatusCode::kNotFound));

  ASSERT_THAT(store_->DeleteMap("a"), IsOk());
  EXPECT_THAT(store_->GetMap("a"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store_->DeleteMap("a"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store_->GetMap("b"), IsOk());
}

TEST_P(MapStoreContractTest, RejectsBadNamesAndOptions) {
  for (const char* name : {"", "../etc/passwd", "a/b", "has space", ".hidden", "-flag", "-a", "tab\there"}) {
    EXPECT_THAT(store_->CreateMap(name, LoopOptions()), StatusIs(absl::StatusCode::kInvalidArgument)) << name;
  }
  EXPECT_THAT(store_->CreateMap(std::string(129, 'a'), LoopOptions()), StatusIs(absl::StatusCode::kInvalidArgument));
  RatSlamOptions bad = LoopOptions();
  bad.mutable_local_view()->set_vt_shift_match(-1);
  absl::Status s = store_->CreateMap("ok-name_1.0", bad).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("local_view.vt_shift_match"));
  RatSlamOptions invalid = LoopOptions();
  invalid.mutable_pose_cells()->set_pc_dim_xy(0);
  EXPECT_THAT(store_->CreateMap("c", invalid), StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(store_->CreateMap("ok-name_1.0", LoopOptions()), IsOk());
  absl::StatusOr<std::vector<MapInfo>> maps = store_->ListMaps();
  ASSERT_THAT(maps, IsOk());
  EXPECT_THAT(*maps, SizeIs(1)) << "a refused map was kept";
}

TEST_P(MapStoreContractTest, OneWriterPerMapAndOnlyForTheMapAsStored) {
  ASSERT_THAT(store_->CreateMap("loop", LoopOptions()), IsOk());
  absl::StatusOr<std::unique_ptr<Map>> map = store_->LoadMap("loop");
  ASSERT_THAT(map, IsOk());
  absl::StatusOr<std::unique_ptr<MapWriter>> writer = store_->OpenWriter("loop", **map);
  ASSERT_THAT(writer, IsOk());
  EXPECT_THAT(store_->OpenWriter("loop", **map), StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(store_->DeleteMap("loop"), StatusIs(absl::StatusCode::kFailedPrecondition));
  writer->reset();
  EXPECT_THAT(store_->OpenWriter("missing", **map), StatusIs(absl::StatusCode::kNotFound));

  // A map in memory that holds more than the store does is refused: built by hand, or
  // stepped by an engine past what was committed.
  Map grown(LoopOptions());
  grown.AddTemplate(std::vector<uint8_t>(grown.templates().cell_count(), 7), 0, 0, 0);
  EXPECT_THAT(store_->OpenWriter("loop", grown), StatusIs(absl::StatusCode::kFailedPrecondition));
  std::unique_ptr<Engine> engine = std::move(*Engine::Create(LoopOptions()));
  std::unique_ptr<Map> stepped = engine->NewMap();
  Agent agent = engine->NewAgent();
  FrameResult result;
  ASSERT_THAT(engine->Step(*stepped, agent, LoopFrames()[0].frame(), &result), IsOk());
  ASSERT_EQ(stepped->templates().size(), 1u);
  absl::Status s = store_->OpenWriter("loop", *stepped).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(s.message(), HasSubstr("not what the store holds"));
  EXPECT_THAT(store_->OpenWriter("loop", **map), IsOk());
}

TEST_P(MapStoreContractTest, ReloadedMapIsIdenticalAfterACheckpoint) {
  std::unique_ptr<Map> mapped = MapLoop("loop", 300, 0);
  ASSERT_GT(mapped->templates().size(), 5u);
  ASSERT_GT(mapped->graph().links().size(), 5u);
  Reopen();
  absl::StatusOr<std::unique_ptr<Map>> loaded = store_->LoadMap("loop");
  ASSERT_THAT(loaded, IsOk());
  EXPECT_EQ(SnapshotBytes(**loaded), SnapshotBytes(*mapped));
}

TEST_P(MapStoreContractTest, EveryCommitHoldsTheNewElementsAndCheckpointsMovePoses) {
  std::unique_ptr<Map> mapped = MapLoop("loop", 500, 0, /*close=*/false);
  Reopen();
  absl::StatusOr<std::unique_ptr<Map>> loaded = store_->LoadMap("loop");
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

// Doubles go in and come back bit for bit: a resumed run would diverge on -0.0 stored as 0
// (SQLite's REAL columns), or on a subnormal rounded away.
TEST_P(MapStoreContractTest, DoublesKeepEveryBit) {
  ASSERT_THAT(store_->CreateMap("z", LoopOptions()), IsOk());
  std::unique_ptr<Engine> engine = std::move(*Engine::Create(LoopOptions()));
  std::unique_ptr<Map> map = engine->NewMap();
  absl::StatusOr<std::unique_ptr<MapWriter>> writer = store_->OpenWriter("z", *map);
  ASSERT_THAT(writer, IsOk());
  const uint32_t t = map->AddTemplate(std::vector<uint8_t>(map->templates().cell_count(), 7), -0.0, 1e-310, -0.0);
  Experience e;
  e.x = -0.0;
  e.y = 1e-300;
  e.th = -0.0;
  e.template_id = t;
  map->AttachExperience(t, map->mutable_graph().AddExperience(e));
  ASSERT_THAT((*writer)->Commit(*map), IsOk());
  writer->reset();
  Reopen();
  absl::StatusOr<std::unique_ptr<Map>> loaded = store_->LoadMap("z");
  ASSERT_THAT(loaded, IsOk());
  EXPECT_TRUE(std::signbit((*loaded)->graph().experience(0).x));
  EXPECT_TRUE(std::signbit((*loaded)->graph().experience(0).th));
  EXPECT_EQ((*loaded)->graph().experience(0).y, 1e-300);
  EXPECT_TRUE(std::signbit((*loaded)->template_info(0).pc_x));
  EXPECT_EQ((*loaded)->template_info(0).pc_y, 1e-310);
  EXPECT_EQ(SnapshotBytes(**loaded), SnapshotBytes(*map));
}

TEST_P(MapStoreContractTest, SessionsResumeTheLatestStateOfTheSameClientModeAndAccess) {
  ASSERT_THAT(store_->CreateMap("loop", LoopOptions()), IsOk());
  v1::AgentState state;
  state.set_frames(42);
  absl::StatusOr<OpenedSession> first = store_->OpenSession("loop", "robot", SessionMode::kMapping, false, true);
  ASSERT_THAT(first, IsOk());
  EXPECT_EQ(first->session.id, 1u);
  ASSERT_THAT(store_->CloseSession("loop", 1, &state, /*cleanly=*/true), IsOk());
  EXPECT_THAT(store_->CloseSession("loop", 1, &state, true), StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(store_->CloseSession("loop", 9, &state, true), StatusIs(absl::StatusCode::kNotFound));

  // Another client, mode or access finds nothing to resume.
  for (const auto& [client, mode, write] :
       {std::tuple{"other", SessionMode::kMapping, true}, std::tuple{"robot", SessionMode::kLocalization, true},
        std::tuple{"robot", SessionMode::kMapping, false}}) {
    absl::StatusOr<OpenedSession> none = store_->OpenSession("loop", client, mode, true, write);
    ASSERT_THAT(none, IsOk());
    EXPECT_FALSE(none->session.resumed_from.has_value()) << client;
    EXPECT_FALSE(none->resume_state.has_value());
  }
  absl::StatusOr<OpenedSession> resumed = store_->OpenSession("loop", "robot", SessionMode::kMapping, true, true);
  ASSERT_THAT(resumed, IsOk());
  EXPECT_EQ(resumed->session.id, 5u);
  EXPECT_EQ(resumed->session.resumed_from, 1u);
  ASSERT_TRUE(resumed->resume_state.has_value());
  EXPECT_EQ(resumed->resume_state->frames(), 42u);
  EXPECT_THAT(store_->OpenSession("loop", std::string(257, 'x'), SessionMode::kMapping, false, true),
              StatusIs(absl::StatusCode::kInvalidArgument));

  // Four still open; a server starting after a crash ends them, not cleanly.
  absl::StatusOr<int> ended = store_->EndAbandonedSessions();
  ASSERT_THAT(ended, IsOk());
  EXPECT_EQ(*ended, 4);
  absl::StatusOr<std::vector<SessionInfo>> sessions = store_->ListSessions("loop");
  ASSERT_THAT(sessions, IsOk());
  ASSERT_EQ(sessions->size(), 5u);
  EXPECT_TRUE((*sessions)[0].closed_cleanly);
  EXPECT_TRUE((*sessions)[0].has_agent_state);
  EXPECT_EQ((*sessions)[0].frames, 42u);
  for (size_t i = 1; i < sessions->size(); ++i) {
    EXPECT_TRUE((*sessions)[i].ended_at.has_value());
    EXPECT_FALSE((*sessions)[i].closed_cleanly);
  }
  EXPECT_EQ((*sessions)[4].resumed_from, 1u);
  EXPECT_FALSE((*sessions)[3].write_access);
}

// A mapping session, as a server runs one: its frames and agent state as of its end, for
// a resume; sessions are kept per map, with their client and mode.
TEST_P(MapStoreContractTest, KeepsAMappingSessionsFramesAndStateForAResume) {
  MapLoop("loop", 120, 50);
  Reopen();
  absl::StatusOr<std::vector<SessionInfo>> sessions = store_->ListSessions("loop");
  ASSERT_THAT(sessions, IsOk());
  ASSERT_THAT(*sessions, SizeIs(1));
  EXPECT_EQ((*sessions)[0].client_name, "robot");
  EXPECT_EQ((*sessions)[0].mode, SessionMode::kMapping);
  EXPECT_TRUE((*sessions)[0].closed_cleanly);
  EXPECT_TRUE((*sessions)[0].ended_at.has_value());
  EXPECT_EQ((*sessions)[0].frames, 120u);
  EXPECT_TRUE((*sessions)[0].has_agent_state);

  EXPECT_THAT(store_->CloseSession("loop", 1, nullptr, true), StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(store_->CloseSession("loop", 7, nullptr, true), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store_->CloseSession("nope", 1, nullptr, true), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store_->ListSessions("nope"), StatusIs(absl::StatusCode::kNotFound));

  // A resumed session continues the client's latest saved state; another client's does not.
  absl::StatusOr<OpenedSession> resumed =
      store_->OpenSession("loop", "robot", SessionMode::kMapping, true, /*write_access=*/true);
  ASSERT_THAT(resumed, IsOk());
  EXPECT_EQ(resumed->session.id, 2u);
  EXPECT_EQ(resumed->session.resumed_from, 1u);
  ASSERT_TRUE(resumed->resume_state.has_value());
  EXPECT_EQ(resumed->resume_state->frames(), 120u);
  absl::StatusOr<OpenedSession> other =
      store_->OpenSession("loop", "other", SessionMode::kLocalization, true, /*write_access=*/true);
  ASSERT_THAT(other, IsOk());
  EXPECT_FALSE(other->resume_state.has_value());

  // Sessions left open by a process that died are ended, not cleanly.
  absl::StatusOr<int> abandoned = store_->EndAbandonedSessions();
  ASSERT_THAT(abandoned, IsOk());
  EXPECT_EQ(*abandoned, 2);
  sessions = store_->ListSessions("loop");
  ASSERT_THAT(sessions, IsOk());
  ASSERT_THAT(*sessions, SizeIs(3));
  EXPECT_FALSE((*sessions)[1].closed_cleanly);
  EXPECT_TRUE((*sessions)[1].ended_at.has_value());
  EXPECT_EQ((*sessions)[2].client_name, "other");
  EXPECT_EQ((*sessions)[2].mode, SessionMode::kLocalization);
}

// A commit carrying the agent state of a session the map does not have fails whole, with
// the same code from every store: nothing of what the map gained is written (the SQL
// stores learn it from the state's foreign key, after the rows), and the next commit
// writes it all.
TEST_P(MapStoreContractTest, ACommitForASessionTheMapDoesNotHaveWritesNothing) {
  const std::unique_ptr<Map> grown = MapLoop("source", 150, 0);
  ASSERT_THAT(store_->CreateMap("loop", LoopOptions()), IsOk());
  absl::StatusOr<OpenedSession> session = store_->OpenSession("loop", "robot", SessionMode::kMapping, false, true);
  ASSERT_THAT(session, IsOk());
  const Map empty(LoopOptions());
  absl::StatusOr<std::unique_ptr<MapWriter>> writer = store_->OpenWriter("loop", empty);
  ASSERT_THAT(writer, IsOk());

  const v1::AgentState state;
  const SessionCheckpoint nobody{session->session.id + 7, &state};
  EXPECT_THAT(
      (*writer)->SaveStates(*grown, std::span(&nobody, 1)),
      StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr(absl::StrCat("session ", session->session.id + 7))));
  absl::StatusOr<MapStats> stats = store_->GetStats("loop");
  ASSERT_THAT(stats, IsOk());
  EXPECT_EQ(stats->templates, 0u);
  EXPECT_EQ(stats->experiences, 0u);

  const SessionCheckpoint robot{session->session.id, &state};
  ASSERT_THAT((*writer)->SaveStates(*grown, std::span(&robot, 1)), IsOk());
  writer->reset();
  Reopen();
  absl::StatusOr<std::unique_ptr<Map>> loaded = store_->LoadMap("loop");
  ASSERT_THAT(loaded, IsOk());
  EXPECT_EQ((*loaded)->templates().size(), grown->templates().size());
  EXPECT_EQ((*loaded)->graph().size(), grown->graph().size());
  EXPECT_EQ((*loaded)->graph().links().size(), grown->graph().links().size());
}

TEST_P(MapStoreContractTest, ReportsMapSizes) {
  std::unique_ptr<Map> mapped = MapLoop("loop", 400, 100);
  Reopen();
  ASSERT_THAT(store_->CreateMap("empty", LoopOptions()), IsOk());
  absl::StatusOr<MapStats> stats = store_->GetStats("loop");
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

  absl::StatusOr<MapStats> empty = store_->GetStats("empty");
  ASSERT_THAT(empty, IsOk());
  EXPECT_EQ(empty->templates, 0u);
  EXPECT_EQ(empty->map_bytes, 0u);
  EXPECT_THAT(store_->GetStats("nope"), StatusIs(absl::StatusCode::kNotFound));
}

// An adaptive map's thresholds are stored at checkpoints and reported with its sizes, as
// loading the map would compute them; a fixed map reports its options' thresholds.
TEST_P(MapStoreContractTest, AdaptiveThresholdsAreStoredAtCheckpointsAndReportedWithTheMap) {
  std::unique_ptr<Map> mapped = MapLoop("loop", 400, 100, /*close=*/true, AdaptiveLoopOptions());
  ASSERT_NE(mapped->adaptive_thresholds(), nullptr);
  ASSERT_GT(mapped->adaptive_thresholds()->samples(), 0u);
  Reopen();
  absl::StatusOr<MapStats> stats = store_->GetStats("loop");
  ASSERT_THAT(stats, IsOk());
  EXPECT_TRUE(stats->adaptive_thresholds);
  EXPECT_EQ(stats->threshold_samples, mapped->adaptive_thresholds()->samples());
  EXPECT_EQ(stats->thresholds.create, mapped->thresholds().create);
  EXPECT_EQ(stats->thresholds.recognize, mapped->thresholds().recognize);
  EXPECT_GT(stats->template_bytes, stats->templates * 600);
  EXPECT_GE(stats->database_bytes, stats->map_bytes);
  absl::StatusOr<std::unique_ptr<Map>> loaded = store_->LoadMap("loop");
  ASSERT_THAT(loaded, IsOk());
  EXPECT_EQ(SnapshotBytes(**loaded), SnapshotBytes(*mapped));
  ASSERT_NE((*loaded)->adaptive_thresholds(), nullptr);
  absl::StatusOr<CheckReport> report = store_->Check();
  ASSERT_THAT(report, IsOk());
  EXPECT_EQ(report->maps, 1);
  EXPECT_TRUE(report->ok()) << report->problems.front();

  MapLoop("fixed", 50, 0);
  absl::StatusOr<MapStats> fixed = store_->GetStats("fixed");
  ASSERT_THAT(fixed, IsOk());
  EXPECT_FALSE(fixed->adaptive_thresholds);
  EXPECT_EQ(fixed->thresholds.create, LoopOptions().local_view().vt_create_threshold());
  EXPECT_EQ(fixed->thresholds.recognize, LoopOptions().local_view().vt_recognize_threshold());
}

// An export is a standalone SQLite map database, whichever store wrote it: it opens in the
// SQLite store, and imports into any store that imports, whole, with its sessions.
TEST_P(MapStoreContractTest, ExportsAStandaloneFileAndImportsIt) {
  if (!Exports()) GTEST_SKIP() << "the memory store does not export";
  std::unique_ptr<Map> mapped = MapLoop("loop", 300, 100);
  const std::string exported = Path("loop.db");
  ASSERT_THAT(store_->ExportMap("loop", exported), IsOk());
  EXPECT_FALSE(fs::exists(exported + ".partial"));
  EXPECT_FALSE(fs::exists(exported + "-wal"));  // one self-contained file

  // Never over an existing file.
  const std::string before = testing::FileBytes(exported);
  EXPECT_THAT(store_->ExportMap("loop", exported), StatusIs(absl::StatusCode::kAlreadyExists));
  EXPECT_EQ(testing::FileBytes(exported), before);
  EXPECT_THAT(store_->ExportMap("nope", Path("nope.db")), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_FALSE(fs::exists(Path("nope.db")));

  // The file is the SQLite store's: it opens there, checks, and holds the same map.
  {
    absl::StatusOr<std::unique_ptr<MapStore>> sqlite = OpenSqliteMapStore(exported, {});
    ASSERT_THAT(sqlite, IsOk());
    absl::StatusOr<CheckReport> report = (*sqlite)->Check();
    ASSERT_THAT(report, IsOk());
    EXPECT_TRUE(report->ok()) << report->problems.front();
    absl::StatusOr<std::unique_ptr<Map>> loaded = (*sqlite)->LoadMap("loop");
    ASSERT_THAT(loaded, IsOk());
    EXPECT_EQ(SnapshotBytes(**loaded), SnapshotBytes(*mapped));
    absl::StatusOr<std::vector<SessionInfo>> sessions = (*sqlite)->ListSessions("loop");
    ASSERT_THAT(sessions, IsOk());
    ASSERT_THAT(*sessions, SizeIs(1));
    EXPECT_TRUE((*sessions)[0].has_agent_state);
    EXPECT_EQ((*sessions)[0].frames, 300u);
  }

  // Back into the store it came from only under another name (or replacing the original,
  // below in another store).
  EXPECT_THAT(store_->ImportMap(exported, {}), StatusIs(absl::StatusCode::kAlreadyExists));
  absl::StatusOr<MapInfo> copy = store_->ImportMap(exported, ImportAs("copy"));
  ASSERT_THAT(copy, IsOk());
  EXPECT_EQ(copy->name, "copy");
  absl::StatusOr<std::unique_ptr<Map>> copied = store_->LoadMap("copy");
  ASSERT_THAT(copied, IsOk());
  EXPECT_EQ(SnapshotBytes(**copied), SnapshotBytes(*mapped));
  std::unique_ptr<MapStore> other = OtherStore("other.db");
  ASSERT_NE(other, nullptr);
  ASSERT_THAT(other->CreateMap("loop", RatSlamOptions()), IsOk());  // a clash
  absl::Status clash = other->ImportMap(exported, {}).status();
  EXPECT_THAT(clash, StatusIs(absl::StatusCode::kAlreadyExists));
  EXPECT_THAT(clash.message(), HasSubstr("another name"));
  absl::StatusOr<MapInfo> renamed = other->ImportMap(exported, ImportAs("loop-copy"));
  ASSERT_THAT(renamed, IsOk());
  EXPECT_EQ(renamed->name, "loop-copy");
  absl::StatusOr<MapInfo> replaced = other->ImportMap(exported, Replacing());
  ASSERT_THAT(replaced, IsOk());
  EXPECT_EQ(replaced->name, "loop");
  for (const char* name : {"loop", "loop-copy"}) {
    absl::StatusOr<std::unique_ptr<Map>> loaded = other->LoadMap(name);
    ASSERT_THAT(loaded, IsOk());
    EXPECT_EQ(SnapshotBytes(**loaded), SnapshotBytes(*mapped)) << name;
    absl::StatusOr<std::vector<SessionInfo>> sessions = other->ListSessions(name);
    ASSERT_THAT(sessions, IsOk());
    ASSERT_THAT(*sessions, SizeIs(1));
    EXPECT_TRUE((*sessions)[0].has_agent_state);
    // A resume continues from the imported state.
    absl::StatusOr<OpenedSession> resumed = other->OpenSession(name, "robot", SessionMode::kMapping, true, true);
    ASSERT_THAT(resumed, IsOk());
    EXPECT_EQ(resumed->session.resumed_from, 1u);
    ASSERT_TRUE(resumed->resume_state.has_value());
    EXPECT_EQ(resumed->resume_state->frames(), 300u);
  }
  ASSERT_THAT(other->EndAbandonedSessions(), IsOk());
  absl::StatusOr<CheckReport> report = other->Check();
  ASSERT_THAT(report, IsOk());
  EXPECT_EQ(report->maps, 2);
  EXPECT_TRUE(report->ok()) << report->problems.front();

  // A file holding several maps needs the one to take named.
  {
    std::unique_ptr<MapStore> several = testing::NewStore(StoreKind::kSqlite, Path("several.db"));
    ASSERT_NE(several, nullptr);
    ASSERT_THAT(several->CreateMap("one", LoopOptions()), IsOk());
    ASSERT_THAT(several->CreateMap("two", LoopOptions()), IsOk());
  }
  EXPECT_THAT(store_->ImportMap(Path("several.db"), {}), StatusIs(absl::StatusCode::kInvalidArgument));
  // Nor is a file that is no database taken.
  const std::string junk = Path("junk.db");
  std::ofstream(junk) << "not a database at all";
  EXPECT_THAT(store_->ImportMap(junk, ImportAs("junk")), Not(IsOk()));
  absl::StatusOr<std::vector<MapInfo>> maps = store_->ListMaps();
  ASSERT_THAT(maps, IsOk());
  EXPECT_THAT(*maps, ElementsAre(Field(&MapInfo::name, "copy"), Field(&MapInfo::name, "loop")));
}

// An import reads a file from anyone: one that is not exactly a map database, or whose map
// would fail `ratslam-map check`, is refused with the reason, and leaves the store as it was.
TEST_P(MapStoreContractTest, ImportsOnlyFilesThatAreExactlyAMapDatabaseThatChecks) {
  if (!Exports()) GTEST_SKIP() << "the memory store does not import";
  MapLoop("loop", 300, 0);
  int files = 0;
  auto exported = [&](const std::string& damage) {
    const std::string file = Path(absl::StrCat("upload-", files++, ".db"));
    EXPECT_THAT(store_->ExportMap("loop", file), IsOk());
    if (!damage.empty()) RawSql(file, "PRAGMA foreign_keys = OFF; " + damage);
    return file;
  };
  std::unique_ptr<MapStore> other = OtherStore("other.db");
  ASSERT_NE(other, nullptr);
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
  ASSERT_THAT(other->ImportMap(exported("UPDATE sessions SET ended_at = NULL, closed_cleanly = 0;"), bounded), IsOk());
  absl::StatusOr<std::vector<SessionInfo>> sessions = other->ListSessions("loop");
  ASSERT_THAT(sessions, IsOk());
  ASSERT_THAT(*sessions, SizeIs(1));
  EXPECT_TRUE((*sessions)[0].ended_at.has_value());
  EXPECT_FALSE((*sessions)[0].closed_cleanly);
  EXPECT_EQ(other->GetStats("loop")->open_sessions, 0u);
  absl::StatusOr<CheckReport> report = other->Check();
  ASSERT_THAT(report, IsOk());
  EXPECT_TRUE(report->ok()) << report->problems.front();
}

// Each step on the file's bytes is bounded in time and can be cancelled; either leaves
// nothing imported.
TEST_P(MapStoreContractTest, AnImportStopsAtItsDeadlineOrWhenCancelled) {
  if (!Exports()) GTEST_SKIP() << "the memory store does not import";
  MapLoop("loop", 300, 0);
  const std::string file = Path("loop.db");
  ASSERT_THAT(store_->ExportMap("loop", file), IsOk());
  std::unique_ptr<MapStore> other = OtherStore("other.db");
  ASSERT_NE(other, nullptr);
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
  ASSERT_THAT(other->ImportMap(file, {}), IsOk());
  EXPECT_THAT(*other->ListMaps(), SizeIs(1));
}

// The map as kept (its solved poses) and an adaptive map's thresholds travel with its
// export.
TEST_P(MapStoreContractTest, AnAdaptiveMapTravelsWithItsThresholdsAndSolvedPoses) {
  if (!Exports()) GTEST_SKIP() << "the memory store does not export";
  std::unique_ptr<Map> mapped = MapLoop("loop", 300, 0, /*close=*/true, AdaptiveLoopOptions());
  ASSERT_NE(mapped->adaptive_thresholds(), nullptr);
  ASSERT_THAT(store_->ExportMap("loop", Path("loop.db")), IsOk());
  std::unique_ptr<MapStore> other = OtherStore("other.db");
  ASSERT_NE(other, nullptr);
  ASSERT_THAT(other->ImportMap(Path("loop.db"), ImportAs("copy")), IsOk());
  absl::StatusOr<std::unique_ptr<Map>> copy = other->LoadMap("copy");
  ASSERT_THAT(copy, IsOk());
  EXPECT_EQ(SnapshotBytes(**copy), SnapshotBytes(*mapped));
  ASSERT_EQ((*copy)->solved_poses().size(), mapped->graph().size());
  EXPECT_EQ((*copy)->solved_poses().back().x, mapped->solved_poses().back().x);
  absl::StatusOr<MapStats> stats = other->GetStats("copy");
  ASSERT_THAT(stats, IsOk());
  EXPECT_TRUE(stats->adaptive_thresholds);
  EXPECT_EQ(stats->threshold_samples, mapped->adaptive_thresholds()->samples());
}

INSTANTIATE_TEST_SUITE_P(Stores, MapStoreContractTest,
                         ::testing::Values(StoreKind::kSqlite, StoreKind::kMemory, StoreKind::kPostgres),
                         testing::StoreKindName);

// What a store keeps, as a load, the sessions and the statistics give it back.
struct Kept {
  std::string map;  // the loaded map's snapshot, serialised
  std::vector<std::tuple<uint32_t, uint64_t, bool, bool, std::optional<uint32_t>>> sessions;
  std::tuple<uint64_t, uint64_t, uint64_t, uint64_t, double, double, uint64_t> stats;
  bool operator==(const Kept&) const = default;
};

Kept KeptBy(MapStore& store) {
  Kept kept;
  absl::StatusOr<std::unique_ptr<Map>> map = store.LoadMap("loop");
  EXPECT_THAT(map, IsOk());
  if (map.ok()) kept.map = (*map)->ToSnapshot().SerializeAsString();
  absl::StatusOr<std::vector<SessionInfo>> sessions = store.ListSessions("loop");
  EXPECT_THAT(sessions, IsOk());
  for (const SessionInfo& s : *sessions) {
    kept.sessions.emplace_back(s.id, s.frames, s.has_agent_state, s.ended_at.has_value(), s.resumed_from);
  }
  absl::StatusOr<MapStats> stats = store.GetStats("loop");
  EXPECT_THAT(stats, IsOk());
  kept.stats = {stats->templates,        stats->experiences,       stats->links,
                stats->open_sessions,    stats->thresholds.create, stats->thresholds.recognize,
                stats->threshold_samples};
  return kept;
}

class StoreAgreementTest : public testing::TempDirTest,
                           public ::testing::WithParamInterface<std::tuple<StoreKind, bool>> {};

// The same frames, sessions and checkpoints through the SQLite store and another: after
// commits only (poses and agent states as of the last checkpoint), after a checkpoint,
// and after a session's end and a resume, each keeps the same, bit for bit.
TEST_P(StoreAgreementTest, KeepsWhatTheSqliteStoreKeeps) {
  const auto [kind, adaptive] = GetParam();
  if (!testing::StoreAvailable(kind)) GTEST_SKIP() << "PostgreSQL is not installed";
  const RatSlamOptions options = adaptive ? AdaptiveLoopOptions() : LoopOptions();
  std::unique_ptr<MapStore> sqlite = testing::NewStore(StoreKind::kSqlite, Path("maps.db"));
  std::unique_ptr<MapStore> other = testing::NewStore(kind, Path("other.db"));
  ASSERT_NE(other, nullptr);
  std::vector<std::unique_ptr<LiveMap>> live;
  std::vector<LiveSession*> sessions;
  for (MapStore* store : {sqlite.get(), other.get()}) {
    ASSERT_THAT(store->CreateMap("loop", options), IsOk());
    absl::StatusOr<std::unique_ptr<LiveMap>> opened = LiveMap::Load(*store, "loop", CheckpointEvery(100));
    ASSERT_THAT(opened, IsOk());
    live.push_back(std::move(*opened));
    absl::StatusOr<LiveSession*> session = live.back()->OpenSession("robot", SessionMode::kMapping, false);
    ASSERT_THAT(session, IsOk());
    sessions.push_back(*session);
  }
  for (size_t i = 0; i < 2; ++i) {
    ASSERT_THAT(MapFrames(*live[i], *sessions[i], LoopFrames(), 0, 450, nullptr), IsOk());
  }
  const Kept sqlite_kept = KeptBy(*sqlite);
  EXPECT_EQ(sqlite_kept, KeptBy(*other)) << "after frame 450, the last checkpoint at 400";
  for (size_t i = 0; i < 2; ++i) {
    ASSERT_THAT(live[i]->Checkpoint(), IsOk());
  }
  const Kept checkpointed = KeptBy(*sqlite);
  EXPECT_EQ(checkpointed, KeptBy(*other)) << "after a checkpoint";
  EXPECT_NE(checkpointed.map, sqlite_kept.map) << "no pose moved between checkpoints: the test shows nothing";

  for (size_t i = 0; i < 2; ++i) {
    ASSERT_THAT(live[i]->End(sessions[i], /*cleanly=*/true), IsOk());
    absl::StatusOr<LiveSession*> resumed = live[i]->OpenSession("robot", SessionMode::kMapping, true);
    ASSERT_THAT(resumed, IsOk());
    ASSERT_THAT(MapFrames(*live[i], **resumed, LoopFrames(), 450, LoopFrames().size(), nullptr), IsOk());
    ASSERT_THAT(live[i]->End(*resumed, true), IsOk());
  }
  EXPECT_EQ(KeptBy(*sqlite), KeptBy(*other)) << "after the resumed session's end";
}

INSTANTIATE_TEST_SUITE_P(Stores, StoreAgreementTest,
                         ::testing::Combine(::testing::Values(StoreKind::kMemory, StoreKind::kPostgres),
                                            ::testing::Bool()),
                         [](const auto& param) {
                           return absl::StrCat(std::get<0>(param.param) == StoreKind::kMemory ? "Memory" : "Postgres",
                                               std::get<1>(param.param) ? "Adaptive" : "Fixed");
                         });

TEST(MemoryMapStoreTest, SaysItDoesNotExportOrImport) {
  std::unique_ptr<MapStore> store = NewMemoryMapStore();
  ASSERT_THAT(store->CreateMap("loop", LoopOptions()), IsOk());
  EXPECT_THAT(store->ExportMap("loop", "/tmp/never.db"),
              StatusIs(absl::StatusCode::kUnimplemented, HasSubstr("SQLite")));
  EXPECT_THAT(store->ImportMap("/tmp/never.db", {}), StatusIs(absl::StatusCode::kUnimplemented, HasSubstr("SQLite")));
  absl::StatusOr<CheckReport> report = store->Check();
  ASSERT_THAT(report, IsOk());
  EXPECT_EQ(report->maps, 1);
  EXPECT_TRUE(report->ok());
}

}  // namespace
}  // namespace ratslam::storage
