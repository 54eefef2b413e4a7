// A writer killed with SIGKILL in the middle of a long write sequence loses nothing it had
// committed, and leaves a database that passes every check and can be mapped on.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <random>

#include "gtest/gtest.h"
#include "storage/live_map.h"
#include "storage/sqlite_map_store.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::storage {
namespace {

using ::ratslam::testing::IsOk;
using testing::LoopOptions;
using testing::NoiseFrames;
using testing::StoredFrame;

// What a writer had committed when it said so.
struct Committed {
  uint32_t frame, templates, experiences, links;
};

constexpr size_t kFrames = 2000;

const std::vector<StoredFrame>& Frames() {
  static const auto* frames = new std::vector<StoredFrame>(NoiseFrames(kFrames, 160, 60, 11));
  return *frames;
}

// In the child: maps every frame (each makes a landmark, an experience and a link),
// committing each and writing a Committed record to `out` only after the commit returned:
// the record is the "reply" a client would get.
[[noreturn]] void WriteForever(const std::string& path, int out) {
  auto store = OpenSqliteMapStore(path, {});
  if (!store.ok()) _exit(10);
  auto live = LiveMap::Open(**store, "noise", std::make_unique<Map>(LoopOptions()), {.checkpoint_every_frames = 50});
  if (!live.ok()) _exit(11);
  auto session = (*live)->OpenSession("robot", SessionMode::kMapping, false);
  if (!session.ok()) _exit(12);
  const Map& map = (*live)->map();
  FrameResult result;
  for (uint32_t i = 0; i < kFrames; ++i) {
    absl::Status s = (*live)->Step(**session, Frames()[i].frame(), &result);
    if (s.ok()) s = (*live)->Commit();
    if (s.ok()) s = (*live)->CheckpointIfDue();
    if (!s.ok()) _exit(13);
    const Committed c{i, map.templates().size(), map.graph().size(), static_cast<uint32_t>(map.graph().links().size())};
    if (write(out, &c, sizeof c) != sizeof c) _exit(14);
  }
  _exit(0);
}

class CrashTest : public testing::TempDirTest {};

TEST_F(CrashTest, SigkillMidWriteLosesNothingCommitted) {
  // The same frames mapped in memory: what the store must hold a prefix of.
  auto engine = std::move(*Engine::Create(LoopOptions()));
  auto reference = engine->NewMap();
  {
    Agent agent = engine->NewAgent();
    FrameResult result;
    for (const StoredFrame& frame : Frames()) ASSERT_TRUE(engine->Step(*reference, agent, frame.frame(), &result).ok());
  }
  std::mt19937 rng(2026);
  for (int trial = 0; trial < 3; ++trial) {
    SCOPED_TRACE(::testing::Message() << "trial " << trial);
    const std::string path = Path("trial" + std::to_string(trial) + ".db");
    {
      auto store = std::move(*OpenSqliteMapStore(path, {}));
      ASSERT_TRUE(store->CreateMap("noise", LoopOptions()).ok());
    }
    int pipe_fds[2];
    ASSERT_EQ(pipe(pipe_fds), 0);
    const pid_t child = fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      close(pipe_fds[0]);
      WriteForever(path, pipe_fds[1]);
    }
    close(pipe_fds[1]);
    const uint32_t kill_after = std::uniform_int_distribution<uint32_t>(100, 1200)(rng);
    Committed last{};
    uint32_t seen = 0;
    while (seen < kill_after && read(pipe_fds[0], &last, sizeof last) == sizeof last) ++seen;
    ASSERT_EQ(seen, kill_after) << "the writer stopped early";
    ASSERT_EQ(kill(child, SIGKILL), 0);
    // Records already in the pipe were committed too.
    Committed c{};
    while (read(pipe_fds[0], &c, sizeof c) == sizeof c) last = c;
    close(pipe_fds[0]);
    int status = 0;
    ASSERT_EQ(waitpid(child, &status, 0), child);
    ASSERT_TRUE(WIFSIGNALED(status)) << "the writer ended on its own (exit " << WEXITSTATUS(status) << ")";

    auto store = std::move(*OpenSqliteMapStore(path, {}));
    absl::StatusOr<CheckReport> report = store->Check();
    ASSERT_THAT(report, IsOk());
    ASSERT_TRUE(report->ok()) << report->problems.front();
    absl::StatusOr<std::unique_ptr<Map>> map = store->LoadMap("noise");
    ASSERT_THAT(map, IsOk());
    EXPECT_GE((*map)->templates().size(), last.templates);
    EXPECT_GE((*map)->graph().size(), last.experiences);
    EXPECT_GE((*map)->graph().links().size(), last.links);
    // Exactly the reference's elements, in order.
    for (uint32_t id = 0; id < (*map)->templates().size(); ++id) {
      ASSERT_TRUE(std::ranges::equal((*map)->templates().cells(id), reference->templates().cells(id))) << id;
    }
    for (size_t i = 0; i < (*map)->graph().links().size(); ++i) {
      ASSERT_EQ((*map)->graph().links()[i].from, reference->graph().links()[i].from);
      ASSERT_EQ((*map)->graph().links()[i].to, reference->graph().links()[i].to);
      ASSERT_EQ((*map)->graph().links()[i].d, reference->graph().links()[i].d);
    }

    // The killed session is open, not closed cleanly; ending it and mapping on works.
    absl::StatusOr<std::vector<SessionInfo>> sessions = store->ListSessions("noise");
    ASSERT_TRUE(sessions.ok());
    ASSERT_EQ(sessions->size(), 1u);
    EXPECT_FALSE((*sessions)[0].closed_cleanly);
    EXPECT_FALSE((*sessions)[0].ended_at.has_value());
    EXPECT_EQ(*store->EndAbandonedSessions(), 1);
    absl::StatusOr<std::unique_ptr<LiveMap>> live = LiveMap::Load(*store, "noise", testing::CheckpointEvery(20));
    ASSERT_THAT(live, IsOk());
    std::optional<uint32_t> resumed_from;
    absl::StatusOr<LiveSession*> session = (*live)->OpenSession("robot", SessionMode::kMapping, true, &resumed_from);
    ASSERT_THAT(session, IsOk());
    ASSERT_TRUE(resumed_from.has_value());  // from the last checkpoint
    // On from the frame after its last checkpoint (timestamps must increase).
    const size_t from = (*session)->agent.frames;
    absl::Status mapped = testing::MapFrames(**live, **session, Frames(), from, from + 40, nullptr);
    ASSERT_THAT(mapped, IsOk());
    report = store->Check();
    ASSERT_TRUE(report.ok());
    EXPECT_TRUE(report->ok()) << report->problems.front();
  }
}

}  // namespace
}  // namespace ratslam::storage
