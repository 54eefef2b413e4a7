// A run interrupted at any frame, saved, reopened in a new process and continued gives
// exactly the same poses, ids and map as the uninterrupted run: with fixed thresholds, and
// with adaptive ones, whose state is part of the map.
#include <sys/wait.h>
#include <unistd.h>

#include <tuple>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include "storage/live_map.h"
#include "storage/sqlite_map_store.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::storage {
namespace {

using ::ratslam::testing::IsOk;
using testing::AdaptiveLoopOptions;
using testing::CheckpointEvery;
using testing::LoopFrames;
using testing::LoopOptions;
using testing::MapFrames;
using testing::Outcome;

struct Reference {
  std::vector<Outcome> outcomes;
  std::string snapshot;
};

// The map without its solved poses (the map as kept), which the engine never reads.
std::string EngineSnapshot(const Map& map) {
  v1::MapSnapshot snapshot = map.ToSnapshot();
  for (v1::ExperienceRecord& e : *snapshot.mutable_experiences()) {
    e.clear_solved_x();
    e.clear_solved_y();
    e.clear_solved_th();
  }
  return snapshot.SerializeAsString();
}

// The demo loop's configs: fixed thresholds (config/sim_loop.pbtxt) or adaptive ones, with
// every place laid (the default): a resumed session's place history starts empty
// (core/agent.h), so with places_where_recognised off it lays places while the history
// refills where the whole run laid none.
RatSlamOptions Options(bool adaptive) {
  RatSlamOptions options = adaptive ? AdaptiveLoopOptions() : LoopOptions();
  options.mutable_place_recognition()->set_places_where_recognised(true);
  return options;
}

// The whole route in one go, in memory.
const Reference& Uninterrupted(bool adaptive) {
  static const Reference* references[2] = {nullptr, nullptr};
  const Reference*& reference = references[adaptive];
  if (reference == nullptr) {
    auto* r = new Reference();
    auto engine = std::move(*Engine::Create(Options(adaptive)));
    auto map = engine->NewMap();
    Agent agent = engine->NewAgent();
    FrameResult result;
    for (const auto& frame : LoopFrames()) {
      EXPECT_TRUE(engine->Step(*map, agent, frame.frame(), &result).ok());
      r->outcomes.push_back(Outcome{result.pose, result.experience_id, result.landmark});
    }
    map->ToSnapshot().SerializeToString(&r->snapshot);
    reference = r;
  }
  return *reference;
}

// In a child process: maps frames [0, cut) into a new database, checkpointing every 64
// frames, then saves and closes its session as a server would on shutdown. Exit status 0
// when everything went as in the uninterrupted run.
int MapUntil(const std::string& path, size_t cut, bool adaptive) {
  auto store = OpenSqliteMapStore(path, {});
  if (!store.ok() || !(*store)->CreateMap("loop", Options(adaptive)).ok()) return 10;
  auto live = LiveMap::Open(**store, "loop", std::make_unique<Map>(Options(adaptive)), CheckpointEvery(64));
  if (!live.ok()) return 11;
  std::optional<uint32_t> resumed_from;
  auto session = (*live)->OpenSession("robot", SessionMode::kMapping, true, &resumed_from);
  if (!session.ok() || resumed_from) return 12;
  std::vector<Outcome> outcomes;
  if (!MapFrames(**live, **session, LoopFrames(), 0, cut, &outcomes).ok()) return 13;
  for (size_t i = 0; i < cut; ++i) {
    if (!(outcomes[i] == Uninterrupted(adaptive).outcomes[i])) return 14;
  }
  // As a server does at a session's end: the map as kept gets its least-squares poses,
  // which the continued run must never see.
  if (!(*live)->End(*session, true).ok()) return 15;
  return 0;
}

class ResumeTest : public testing::TempDirTest, public ::testing::WithParamInterface<std::tuple<bool, size_t>> {};

TEST_P(ResumeTest, ContinuesExactlyInANewProcess) {
  const auto [adaptive, cut] = GetParam();
  const Reference& reference = Uninterrupted(adaptive);
  ASSERT_LT(cut, reference.outcomes.size());
  const std::string path = Path("maps.db");

  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) _exit(MapUntil(path, cut, adaptive));
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_EQ(WEXITSTATUS(status), 0) << "the child's run failed (see MapUntil for the code)";

  auto store = std::move(*OpenSqliteMapStore(path, {}));
  absl::StatusOr<std::unique_ptr<LiveMap>> live = LiveMap::Load(*store, "loop", CheckpointEvery(64));
  ASSERT_THAT(live, IsOk());
  std::optional<uint32_t> resumed_from;
  absl::StatusOr<LiveSession*> session = (*live)->OpenSession("robot", SessionMode::kMapping, true, &resumed_from);
  ASSERT_THAT(session, IsOk());
  EXPECT_EQ(resumed_from, 1u);
  EXPECT_EQ((*session)->agent.frames, cut);

  std::vector<Outcome> outcomes;
  ASSERT_TRUE(MapFrames(**live, **session, LoopFrames(), cut, LoopFrames().size(), &outcomes).ok());
  for (size_t i = cut; i < reference.outcomes.size(); ++i) {
    const Outcome& got = outcomes[i - cut];
    const Outcome& want = reference.outcomes[i];
    ASSERT_TRUE(got == want) << "frame " << i << ": pose (" << got.pose.x << ", " << got.pose.y << ", "
                             << got.pose.theta << ") landmark " << got.landmark.id << " experience "
                             << got.experience.value_or(-1) << "; uninterrupted: (" << want.pose.x << ", "
                             << want.pose.y << ", " << want.pose.theta << ") landmark " << want.landmark.id
                             << " experience " << want.experience.value_or(-1);
  }
  // The first session's solved poses came back with the map; the engine's own poses are
  // those of the uninterrupted run.
  EXPECT_GT((*live)->map().solved_poses().size(), 0u);
  EXPECT_EQ(EngineSnapshot((*live)->map()), reference.snapshot)
      << "the continued map differs from the uninterrupted one";

  // And what the store now holds is that map too.
  ASSERT_TRUE((*live)->End(*session, true).ok());
  absl::StatusOr<std::unique_ptr<Map>> stored = store->LoadMap("loop");
  ASSERT_TRUE(stored.ok());
  EXPECT_EQ(EngineSnapshot(**stored), reference.snapshot);
}

// The first frame, frames between checkpoints, on a checkpoint, after the first loop
// closure (the route's second lap starts near frame 375) and just before the end.
INSTANTIATE_TEST_SUITE_P(CutPoints, ResumeTest,
                         ::testing::Combine(::testing::Bool(), ::testing::Values(1, 97, 128, 430, 747)),
                         [](const ::testing::TestParamInfo<std::tuple<bool, size_t>>& param) {
                           return absl::StrCat(std::get<0>(param.param) ? "Adaptive" : "Fixed", "At",
                                               std::get<1>(param.param));
                         });

}  // namespace
}  // namespace ratslam::storage
