// The one mapping sequence through a store: frames stepped and committed, checkpoints at
// their cadence, sessions attached and ended with their state saved.
#include "storage/live_map.h"

#include <chrono>
#include <thread>

#include "core/agent.h"
#include "gtest/gtest.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::storage {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using testing::CheckpointEvery;
using testing::LoopFrames;
using testing::LoopOptions;
using testing::MapFrames;

// On either store: LiveMap needs only the MapStore interface.
class LiveMapTest : public testing::TempDirTest, public ::testing::WithParamInterface<testing::StoreKind> {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (!testing::StoreAvailable(GetParam())) GTEST_SKIP() << "PostgreSQL is not installed";
    store_ = testing::NewStore(GetParam(), Path("maps.db"));
    ASSERT_NE(store_, nullptr);
    ASSERT_TRUE(store_->CreateMap("loop", LoopOptions()).ok());
  }
  std::unique_ptr<LiveMap> Open(size_t checkpoint_every) {
    absl::StatusOr<std::unique_ptr<LiveMap>> live = LiveMap::Load(*store_, "loop", CheckpointEvery(checkpoint_every));
    EXPECT_THAT(live, IsOk());
    return live.ok() ? std::move(*live) : nullptr;
  }
  SessionInfo Session(uint32_t id) {
    absl::StatusOr<std::vector<SessionInfo>> sessions = store_->ListSessions("loop");
    EXPECT_THAT(sessions, IsOk());
    for (const SessionInfo& s : *sessions) {
      if (s.id == id) return s;
    }
    ADD_FAILURE() << "no session " << id;
    return {};
  }

  std::unique_ptr<MapStore> store_;
};

// Between checkpoints, the agent states are saved with the frames' commit once
// save_states_every has passed: a resume after a crash continues from about then, not from
// the last checkpoint (here, from nowhere: none came).
TEST_P(LiveMapTest, AgentStatesAreSavedOnTheClockBetweenCheckpoints) {
  for (const auto every : {std::chrono::milliseconds(0), std::chrono::milliseconds(1)}) {
    SCOPED_TRACE(every.count());
    absl::StatusOr<std::unique_ptr<LiveMap>> live =
        LiveMap::Load(*store_, "loop", {.checkpoint_every_frames = 1000, .save_states_every = every});
    ASSERT_THAT(live, IsOk());
    absl::StatusOr<LiveSession*> session = (*live)->OpenSession("robot", SessionMode::kMapping, false);
    ASSERT_THAT(session, IsOk());
    const uint32_t id = (*session)->id;
    for (size_t i = 0; i < 30; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
      ASSERT_TRUE(MapFrames(**live, **session, LoopFrames(), i, i + 1, nullptr).ok());
    }
    const SessionInfo saved = Session(id);
    EXPECT_EQ(saved.has_agent_state, every.count() > 0);
    EXPECT_EQ(saved.frames, every.count() > 0 ? 30u : 0u);
    // The poses wait for the checkpoint; the frames' elements do not.
    absl::StatusOr<std::unique_ptr<Map>> stored = store_->LoadMap("loop");
    ASSERT_THAT(stored, IsOk());
    EXPECT_EQ((*stored)->graph().size(), (*live)->map().graph().size());
    ASSERT_THAT((*live)->End(*session, true), IsOk());
  }
}

TEST_P(LiveMapTest, CheckpointsAtItsCadenceAndEndsWithTheStateSavedAndThePosesSolved) {
  std::unique_ptr<LiveMap> live = Open(50);
  ASSERT_NE(live, nullptr);
  absl::StatusOr<LiveSession*> session = live->OpenSession("robot", SessionMode::kMapping, false);
  ASSERT_THAT(session, IsOk());
  const uint32_t id = (*session)->id;
  ASSERT_TRUE(MapFrames(*live, **session, LoopFrames(), 0, 120, nullptr).ok());
  // Every frame committed; the agent state as of the last checkpoint, frame 100.
  absl::StatusOr<std::unique_ptr<Map>> stored = store_->LoadMap("loop");
  ASSERT_TRUE(stored.ok());
  EXPECT_EQ((*stored)->templates().size(), live->map().templates().size());
  EXPECT_EQ((*stored)->graph().size(), live->map().graph().size());
  EXPECT_EQ(Session(id).frames, 100u);
  EXPECT_TRUE(Session(id).has_agent_state);
  EXPECT_FALSE(Session(id).ended_at.has_value());

  ASSERT_TRUE(live->End(*session, /*cleanly=*/true).ok());
  EXPECT_EQ(live->sessions(), 0u);
  const SessionInfo ended = Session(id);
  EXPECT_EQ(ended.frames, 120u);
  EXPECT_TRUE(ended.closed_cleanly);
  EXPECT_TRUE(ended.ended_at.has_value());
  stored = store_->LoadMap("loop");
  ASSERT_TRUE(stored.ok());
  EXPECT_EQ((*stored)->solved_poses().size(), (*stored)->graph().size()) << "the map as kept was not solved";
  // The saved state continues the agent.
  std::optional<uint32_t> resumed_from;
  absl::StatusOr<LiveSession*> resumed = live->OpenSession("robot", SessionMode::kMapping, true, &resumed_from);
  ASSERT_THAT(resumed, IsOk());
  EXPECT_EQ(resumed_from, id);
  EXPECT_EQ((*resumed)->agent.frames, 120u);
  LiveSession stray;
  EXPECT_THAT(live->End(&stray, true), StatusIs(absl::StatusCode::kNotFound));
}

TEST_P(LiveMapTest, LocalisationChangesNothingAndCountsNoMappedFrame) {
  std::unique_ptr<LiveMap> live = Open(1);
  ASSERT_NE(live, nullptr);
  absl::StatusOr<LiveSession*> mapping = live->OpenSession("robot", SessionMode::kMapping, false);
  ASSERT_TRUE(mapping.ok());
  ASSERT_TRUE(MapFrames(*live, **mapping, LoopFrames(), 0, 200, nullptr).ok());
  ASSERT_TRUE(live->End(*mapping, true).ok());
  const size_t templates = live->map().templates().size(), experiences = live->map().graph().size();

  absl::StatusOr<LiveSession*> localising = live->OpenSession("visitor", SessionMode::kLocalization, false);
  ASSERT_TRUE(localising.ok());
  const uint32_t id = (*localising)->id;
  ASSERT_TRUE(MapFrames(*live, **localising, LoopFrames(), 200, 300, nullptr).ok());
  EXPECT_EQ(live->map().templates().size(), templates);
  EXPECT_EQ(live->map().graph().size(), experiences);
  // No mapped frame, so no checkpoint fell due, even at a cadence of one.
  EXPECT_FALSE(Session(id).has_agent_state);
  ASSERT_TRUE(live->End(*localising, true).ok());
  EXPECT_EQ(Session(id).frames, 100u);
}

TEST_P(LiveMapTest, AResumeStateThatDoesNotFitIsRefusedAndEndsTheSessionWithNothingSaved) {
  std::unique_ptr<LiveMap> live = Open(50);
  ASSERT_NE(live, nullptr);
  RatSlamOptions other = LoopOptions();
  other.mutable_pose_cells()->set_pc_dim_xy(other.pose_cells().pc_dim_xy() + 2);
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(other);
  ASSERT_TRUE(engine.ok());
  absl::StatusOr<OpenedSession> opened = store_->OpenSession("loop", "robot", SessionMode::kMapping, false, true);
  ASSERT_TRUE(opened.ok());
  opened->resume_state = AgentToState((*engine)->NewAgent());
  absl::StatusOr<LiveSession*> attached = live->Attach(*opened);
  EXPECT_THAT(attached, StatusIs(absl::StatusCode::kFailedPrecondition)) << attached.status();
  EXPECT_EQ(live->sessions(), 0u);
  const SessionInfo session = Session(opened->session.id);
  EXPECT_TRUE(session.ended_at.has_value());
  EXPECT_FALSE(session.closed_cleanly);
  EXPECT_FALSE(session.has_agent_state) << "a state nobody continued could be resumed from";
}

INSTANTIATE_TEST_SUITE_P(Stores, LiveMapTest,
                         ::testing::Values(testing::StoreKind::kSqlite, testing::StoreKind::kMemory,
                                           testing::StoreKind::kPostgres),
                         testing::StoreKindName);

}  // namespace
}  // namespace ratslam::storage
