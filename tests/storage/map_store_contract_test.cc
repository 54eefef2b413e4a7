// The MapStore contract (storage/map_store.h), held by every implementation; and the
// in-memory and PostgreSQL stores keeping exactly what the SQLite store keeps for the same
// frames.
#include <memory>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/live_map.h"
#include "storage/map_store.h"
#include "storage/memory_map_store.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::storage {
namespace {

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
using testing::StoreKind;

class MapStoreContractTest : public testing::TempDirTest, public ::testing::WithParamInterface<StoreKind> {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (!testing::StoreAvailable(GetParam())) GTEST_SKIP() << "PostgreSQL is not installed";
    store_ = testing::NewStore(GetParam(), Path("maps.db"));
    ASSERT_NE(store_, nullptr);
  }
  std::unique_ptr<MapStore> store_;
};

TEST_P(MapStoreContractTest, CreatesListsAndDeletesMapsByName) {
  ASSERT_THAT(store_->CreateMap("b", LoopOptions()), IsOk());
  absl::StatusOr<MapInfo> a = store_->CreateMap("a", LoopOptions());
  ASSERT_THAT(a, IsOk());
  EXPECT_EQ(a->name, "a");
  EXPECT_FALSE(a->created_at.empty());
  EXPECT_EQ(a->options.SerializeAsString(), LoopOptions().SerializeAsString());

  EXPECT_THAT(store_->CreateMap("a", LoopOptions()), StatusIs(absl::StatusCode::kAlreadyExists));
  EXPECT_THAT(store_->CreateMap("-a", LoopOptions()), StatusIs(absl::StatusCode::kInvalidArgument));
  RatSlamOptions invalid = LoopOptions();
  invalid.mutable_pose_cells()->set_pc_dim_xy(0);
  EXPECT_THAT(store_->CreateMap("c", invalid), StatusIs(absl::StatusCode::kInvalidArgument));

  absl::StatusOr<std::vector<MapInfo>> maps = store_->ListMaps();
  ASSERT_THAT(maps, IsOk());
  EXPECT_THAT(*maps, ElementsAre(Field(&MapInfo::name, "a"), Field(&MapInfo::name, "b")));
  EXPECT_THAT(store_->GetMap("nowhere"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store_->LoadMap("nowhere"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store_->GetStats("nowhere"), StatusIs(absl::StatusCode::kNotFound));

  ASSERT_THAT(store_->DeleteMap("a"), IsOk());
  EXPECT_THAT(store_->GetMap("a"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(store_->DeleteMap("a"), StatusIs(absl::StatusCode::kNotFound));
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

  // A map in memory that holds more than the store does is refused.
  Map grown(LoopOptions());
  grown.AddTemplate(std::vector<uint8_t>(grown.templates().cell_count(), 7), 0, 0, 0);
  EXPECT_THAT(store_->OpenWriter("loop", grown), StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(store_->OpenWriter("loop", **map), IsOk());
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
