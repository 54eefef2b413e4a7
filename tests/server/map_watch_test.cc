// WatchMap against a real server: a watcher that follows the documented protocol (fetch
// the graph on a resync, then apply the events) ends with the map the store holds, a
// stalled watcher never holds mapping back, and the watch's ends get the right codes.
#include <chrono>
#include <cmath>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "tests/server/server_fixture.h"

namespace ratslam::server::testing {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

// The map as a watcher knows it, kept by MapEvent's rules.
struct WatchedMap {
  std::vector<v1::Pose2D> poses;       // by experience id
  std::vector<uint64_t> pose_version;  // the version each pose was last set at
  uint64_t links = 0, landmarks = 0;
  int resyncs = 0;
  std::map<uint64_t, v1::SessionPose> sessions;  // latest pose by session id
  std::vector<v1::SessionChange> changes;

  absl::Status Fetch(client::MapClient& client, const std::string& map) {
    absl::StatusOr<v1::MapGraph> graph = client.GetMapGraph(map, 100);
    if (!graph.ok()) return graph.status();
    poses.clear();
    pose_version.clear();
    for (const v1::GraphExperience& e : graph->experiences()) {
      poses.push_back(e.pose());
      pose_version.push_back(graph->map_version());
    }
    links = graph->links_size();
    landmarks = graph->landmarks_size();
    return absl::OkStatus();
  }

  void Apply(const v1::MapEvent& event) {
    for (const v1::GraphExperience& e : event.new_experiences()) {
      if (e.id() < poses.size()) continue;  // in the graph already
      ASSERT_EQ(e.id(), poses.size()) << "an experience was skipped";
      poses.push_back(e.pose());
      pose_version.push_back(event.map_version());
    }
    for (const v1::GraphLink& l : event.new_links()) {
      if (l.id() < links) continue;
      ASSERT_EQ(l.id(), links) << "a link was skipped";
      ++links;
    }
    for (const v1::GraphLandmark& l : event.new_landmarks()) {
      if (l.id() < landmarks) continue;
      ASSERT_EQ(l.id(), landmarks) << "a landmark was skipped";
      ++landmarks;
    }
    ASSERT_EQ(event.moved_x_size(), event.moved_ids_size());
    ASSERT_EQ(event.moved_y_size(), event.moved_ids_size());
    ASSERT_EQ(event.moved_theta_size(), event.moved_ids_size());
    for (int i = 0; i < event.moved_ids_size(); ++i) {
      const uint64_t id = event.moved_ids(i);
      ASSERT_LT(id, poses.size()) << "a move of an experience not yet told";
      if (event.map_version() <= pose_version[id]) continue;
      poses[id].set_x(event.moved_x(i));
      poses[id].set_y(event.moved_y(i));
      poses[id].set_theta(event.moved_theta(i));
      pose_version[id] = event.map_version();
    }
    for (const v1::SessionPose& p : event.sessions()) sessions[p.session_id()] = p;
    for (const v1::SessionChange& c : event.session_changes()) changes.push_back(c);
  }

  // Follows the watch until `done` holds (or the watch ends): fetches the graph on every
  // resync, as MapEvent says.
  template <typename Next, typename Done>
  void Follow(Next next, client::MapClient& client, const std::string& map, Done done) {
    v1::MapEvent event;
    while (!done(*this) && next(&event)) {
      if (event.resync()) {
        ++resyncs;
        ASSERT_THAT(Fetch(client, map), IsOk());
        continue;
      }
      Apply(event);
    }
  }
};

bool SessionEnded(const WatchedMap& m) {
  for (const v1::SessionChange& c : m.changes) {
    if (!c.opened()) return true;
  }
  return false;
}

// The watched map is the stored one: every element, and every pose within what a watch
// leaves unsaid (moves under a millimetre).
void ExpectSameAsStored(const WatchedMap& watched, const std::string& db, const std::string& name) {
  auto store = std::move(*storage::OpenSqliteMapStore(db, ReadOnlyStore()));
  absl::StatusOr<std::unique_ptr<Map>> map = store->LoadMap(name);
  ASSERT_THAT(map, IsOk());
  ASSERT_EQ(watched.poses.size(), (*map)->graph().size());
  EXPECT_EQ(watched.links, (*map)->graph().links().size());
  EXPECT_EQ(watched.landmarks, (*map)->templates().size());
  for (size_t i = 0; i < watched.poses.size(); ++i) {
    const Experience& e = (*map)->graph().experience(static_cast<uint32_t>(i));
    ASSERT_NEAR(watched.poses[i].x(), e.x, 1.01e-3) << i;
    ASSERT_NEAR(watched.poses[i].y(), e.y, 1.01e-3) << i;
  }
}

TEST_F(ServerTest, AWatcherFollowsTheMapAsItIsMapped) {
  StartServer();
  ASSERT_THAT(client_->CreateMap("loop", LoopOptions()), IsOk());
  absl::StatusOr<std::unique_ptr<client::Watch>> watch = client_->WatchMap("loop");
  ASSERT_THAT(watch, IsOk());
  WatchedMap watched;
  std::thread follower(
      [&] { watched.Follow([&](v1::MapEvent* e) { return (*watch)->Next(e); }, *client_, "loop", SessionEnded); });
  std::vector<v1::PoseUpdate> replies;
  {
    auto mapper = client_->OpenSession(Open("loop", "mapper"));
    ASSERT_THAT(mapper, IsOk());
    replies = StreamFrames(**mapper, 0, 500);
  }
  follower.join();
  ASSERT_EQ(replies.size(), 500u);
  EXPECT_EQ(watched.resyncs, 1);  // the first event only: this watcher kept up
  ExpectSameAsStored(watched, Path("maps.db"), "loop");
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("loop");
  ASSERT_THAT(stats, IsOk());
  ASSERT_GT(stats->links(), stats->experiences() - 1) << "the loop should have closed";
  // The session opened and ended, and its last pose was its last reply's.
  ASSERT_EQ(watched.changes.size(), 2u);
  EXPECT_TRUE(watched.changes[0].opened());
  EXPECT_EQ(watched.changes[0].client_name(), "mapper");
  EXPECT_EQ(watched.changes[0].mode(), v1::OpenSession::MODE_MAPPING);
  EXPECT_FALSE(watched.changes[1].opened());
  ASSERT_EQ(watched.sessions.size(), 1u);
  const v1::SessionPose& last = watched.sessions.begin()->second;
  EXPECT_EQ(last.seq(), 499u);
  EXPECT_EQ(last.pose().x(), replies.back().pose().x());
  EXPECT_EQ(last.experience_id(), replies.back().experience_id());
}

TEST_F(ServerTest, AStalledWatcherNeverHoldsMappingBackAndIsToldToResync) {
  config_.mutable_limits()->set_max_watch_event_bytes(4096);
  StartServer();
  ASSERT_THAT(client_->CreateMap("loop", LoopOptions()), IsOk());
  // A client whose transport takes 1 KiB ahead of what it reads: the server cannot hand
  // its events to the kernel's buffers, and has to hold them itself.
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, 1024);
  args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  auto stub =
      v1::MapService::NewStub(grpc::CreateCustomChannel(server_->address(), grpc::InsecureChannelCredentials(), args));
  grpc::ClientContext context;
  v1::WatchMapRequest request;
  request.set_map("loop");
  std::unique_ptr<grpc::ClientReader<v1::MapEvent>> stalled = stub->WatchMap(&context, request);
  v1::MapEvent first;
  ASSERT_TRUE(stalled->Read(&first));
  ASSERT_TRUE(first.resync());
  // It reads nothing while the whole loop is mapped, and mapping goes on regardless.
  {
    auto mapper = client_->OpenSession(Open("loop", "mapper"));
    ASSERT_THAT(mapper, IsOk());
    ASSERT_EQ(StreamFrames(**mapper, 0, LoopFrames().size()).size(), LoopFrames().size());
  }
  // Then it reads: what it missed was dropped for a resync, and following the protocol
  // still ends with the stored map.
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("loop");
  ASSERT_THAT(stats, IsOk());
  WatchedMap watched;
  watched.Follow(
      [&](v1::MapEvent* e) { return stalled->Read(e); }, *client_, "loop",
      [&](const WatchedMap& m) { return m.poses.size() == stats->experiences() && m.links == stats->links(); });
  EXPECT_GE(watched.resyncs, 1) << "the watcher's events were all held for it";
  ExpectSameAsStored(watched, Path("maps.db"), "loop");
  context.TryCancel();
}

TEST_F(ServerTest, WatchesEndWithTheRightCode) {
  auto [writer, reader] = StartServerWithTwoTokens();
  EXPECT_THAT(writer->WatchMap("nope"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));
  EXPECT_THAT(client_->WatchMap("nope"), StatusIs(absl::StatusCode::kUnauthenticated));
  ASSERT_THAT(writer->CreateMap("m", LoopOptions()), IsOk());
  EXPECT_THAT(client_->WatchMap("m"), StatusIs(absl::StatusCode::kUnauthenticated));
  // A reader may watch; deleting the map ends the watch, NOT_FOUND.
  absl::StatusOr<std::unique_ptr<client::Watch>> watch = reader->WatchMap("m");
  ASSERT_THAT(watch, IsOk());
  v1::MapEvent event;
  ASSERT_THAT(writer->DeleteMap("m"), IsOk());
  while ((*watch)->Next(&event)) {
  }
  EXPECT_THAT((*watch)->Finish(), StatusIs(absl::StatusCode::kNotFound, HasSubstr("deleted")));
  // Cancelling ends it CANCELLED.
  ASSERT_THAT(writer->CreateMap("m", LoopOptions()), IsOk());
  watch = reader->WatchMap("m");
  ASSERT_THAT(watch, IsOk());
  (*watch)->Cancel();
  while ((*watch)->Next(&event)) {
  }
  EXPECT_THAT((*watch)->Finish(), StatusIs(absl::StatusCode::kCancelled));
}

TEST_F(ServerTest, WatchersAreBoundedAndShutdownEndsThem) {
  config_.mutable_limits()->set_max_watchers(1);
  StartServer();
  ASSERT_THAT(client_->CreateMap("m", LoopOptions()), IsOk());
  absl::StatusOr<std::unique_ptr<client::Watch>> first = client_->WatchMap("m");
  ASSERT_THAT(first, IsOk());
  EXPECT_THAT(client_->WatchMap("m"), StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("max_watchers")));
  first->reset();  // cancels: its place comes back
  absl::StatusOr<std::unique_ptr<client::Watch>> second;
  for (int i = 0; i < 100; ++i) {
    second = client_->WatchMap("m");
    if (second.ok()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_THAT(second, IsOk());
  server_->Shutdown();
  v1::MapEvent event;
  while ((*second)->Next(&event)) {
  }
  EXPECT_THAT((*second)->Finish(), StatusIs(absl::StatusCode::kUnavailable));
}

}  // namespace
}  // namespace ratslam::server::testing
