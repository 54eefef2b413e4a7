// A map's worker on the in-memory store, without sockets: what it answers for each frame,
// and that it answers only what the store has committed.
#include "server/map_worker.h"

#include <memory>
#include <vector>

#include "common/mutex.h"
#include "gtest/gtest.h"
#include "server/frames.h"
#include "storage/live_map.h"
#include "storage/memory_map_store.h"
#include "tests/server/wire_frames.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using storage::testing::CheckpointEvery;
using storage::testing::LoopFrames;
using storage::testing::LoopOptions;
using storage::testing::MapFrames;
using storage::testing::Outcome;
using testing::WireFrame;

// Keeps what the worker sends a session, and the landmarks the store held as each reply
// went out.
class RecordingSink final : public SessionSink {
 public:
  explicit RecordingSink(storage::MapStore& store) : store_(store) {}

  void OnResponse(v1::StreamResponse response) override {
    absl::StatusOr<storage::MapStats> stats = store_.GetStats("loop");
    MutexLock lock(&mu_);
    stored_landmarks_.push_back(stats.ok() ? stats->templates : 0);
    responses_.push_back(std::move(response));
  }
  void OnEnded(const absl::Status& status) override {
    MutexLock lock(&mu_);
    ended_ = status;
    cv_.SignalAll();
  }

  absl::Status WaitForEnd() {
    MutexLock lock(&mu_);
    while (!ended_) cv_.Wait(&mu_);
    return *ended_;
  }
  // After WaitForEnd.
  const std::vector<v1::StreamResponse>& responses() const ABSL_NO_THREAD_SAFETY_ANALYSIS { return responses_; }
  const std::vector<uint64_t>& stored_landmarks() const ABSL_NO_THREAD_SAFETY_ANALYSIS { return stored_landmarks_; }

 private:
  storage::MapStore& store_;
  Mutex mu_;
  CondVar cv_;
  std::vector<v1::StreamResponse> responses_ ABSL_GUARDED_BY(mu_);
  std::vector<uint64_t> stored_landmarks_ ABSL_GUARDED_BY(mu_);
  std::optional<absl::Status> ended_ ABSL_GUARDED_BY(mu_);
};

struct Worker {
  std::unique_ptr<storage::MapStore> store = storage::NewMemoryMapStore();
  std::shared_ptr<MapWorker> worker;

  explicit Worker(const WorkerOptions& options) {
    EXPECT_THAT(store->CreateMap("loop", LoopOptions()), IsOk());
    absl::StatusOr<std::unique_ptr<storage::LiveMap>> live =
        storage::LiveMap::Load(*store, "loop", CheckpointEvery(options.checkpoint_every_frames));
    EXPECT_THAT(live, IsOk());
    absl::StatusOr<std::shared_ptr<MapWorker>> started = MapWorker::Start(std::move(*live), options);
    EXPECT_THAT(started, IsOk());
    worker = std::move(*started);
  }

  std::shared_ptr<WorkerSession> Attach(std::shared_ptr<SessionSink> sink) {
    absl::StatusOr<storage::OpenedSession> opened =
        store->OpenSession("loop", "robot", storage::SessionMode::kMapping, false, true);
    EXPECT_THAT(opened, IsOk());
    auto session = std::make_shared<WorkerSession>();
    session->opened = std::move(*opened);
    session->sink = std::move(sink);
    v1::StreamResponse reply;
    reply.mutable_opened()->set_session_id(session->id());
    worker->Attach(session, std::move(reply));
    return session;
  }
};

TEST(MapWorkerTest, AnswersEachFrameWithTheEnginesResultOnlyOnceTheStoreHasIt) {
  constexpr size_t kFrames = 300;
  WorkerOptions options;
  options.max_frames_per_commit = 8;
  options.checkpoint_every_frames = 100;
  options.save_states_every = std::chrono::milliseconds(0);  // as the reference below
  Worker w(options);
  auto sink = std::make_shared<RecordingSink>(*w.store);
  std::shared_ptr<WorkerSession> session = w.Attach(sink);
  for (size_t i = 0; i < kFrames; ++i) w.worker->Submit(session, WireFrame(i + 1, LoopFrames()[i]));
  w.worker->Close(session, absl::OkStatus(), /*cleanly=*/true);
  ASSERT_THAT(sink->WaitForEnd(), IsOk());

  // The same frames through a LiveMap directly.
  std::unique_ptr<storage::MapStore> reference_store = storage::NewMemoryMapStore();
  ASSERT_THAT(reference_store->CreateMap("loop", LoopOptions()), IsOk());
  absl::StatusOr<std::unique_ptr<storage::LiveMap>> reference =
      storage::LiveMap::Load(*reference_store, "loop", CheckpointEvery(100));
  ASSERT_THAT(reference, IsOk());
  absl::StatusOr<storage::LiveSession*> reference_session =
      (*reference)->OpenSession("robot", storage::SessionMode::kMapping, false);
  ASSERT_THAT(reference_session, IsOk());
  std::vector<Outcome> expected;
  ASSERT_THAT(MapFrames(**reference, **reference_session, LoopFrames(), 0, kFrames, &expected), IsOk());

  const std::vector<v1::StreamResponse>& responses = sink->responses();
  ASSERT_EQ(responses.size(), kFrames + 1);
  EXPECT_TRUE(responses[0].has_opened());
  uint64_t created = 0;
  for (size_t i = 0; i < kFrames; ++i) {
    SCOPED_TRACE(i);
    const v1::PoseUpdate& pose = responses[i + 1].pose();
    EXPECT_EQ(pose.seq(), i + 1);
    EXPECT_EQ(pose.pose().x(), expected[i].pose.x);
    EXPECT_EQ(pose.pose().y(), expected[i].pose.y);
    EXPECT_EQ(pose.pose().theta(), expected[i].pose.theta);
    EXPECT_EQ(pose.has_experience_id(), expected[i].experience.has_value());
    if (expected[i].experience) {
      EXPECT_EQ(pose.experience_id(), *expected[i].experience);
    }
    EXPECT_EQ(pose.landmark().SerializeAsString(), ToLandmarkEvent(expected[i].landmark).SerializeAsString());
    if (pose.landmark().kind() == v1::LandmarkEvent::KIND_CREATED) created = pose.landmark().id() + 1;
    // A reply means committed: the landmark it reports is in the store already.
    EXPECT_GE(sink->stored_landmarks()[i + 1], created);
  }
  EXPECT_GT(created, 10u);

  absl::StatusOr<std::vector<storage::SessionInfo>> sessions = w.store->ListSessions("loop");
  ASSERT_THAT(sessions, IsOk());
  ASSERT_EQ(sessions->size(), 1u);
  EXPECT_TRUE((*sessions)[0].closed_cleanly);
  EXPECT_EQ((*sessions)[0].frames, kFrames);
}

TEST(MapWorkerTest, AFrameThatDoesNotDecodeEndsItsSessionAfterTheFramesBeforeIt) {
  Worker w(WorkerOptions{});
  auto sink = std::make_shared<RecordingSink>(*w.store);
  std::shared_ptr<WorkerSession> session = w.Attach(sink);
  w.worker->Submit(session, WireFrame(1, LoopFrames()[0]));
  v1::Frame broken = WireFrame(2, LoopFrames()[1]);
  broken.mutable_image()->set_encoding(v1::Image::ENCODING_PNG_OR_JPEG);
  broken.mutable_image()->set_data("not a png");
  w.worker->Submit(session, std::move(broken));
  EXPECT_THAT(sink->WaitForEnd(), StatusIs(absl::StatusCode::kInvalidArgument));
  ASSERT_EQ(sink->responses().size(), 2u);
  EXPECT_EQ(sink->responses()[1].pose().seq(), 1u);
  EXPECT_EQ(w.worker->sessions(), 0);
}

}  // namespace
}  // namespace ratslam::server
