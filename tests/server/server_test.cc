// The map server, for real: a server on 127.0.0.1 (port 0) over a SQLite file in a temp
// folder, driven through the MapClient library.
#include "server/server.h"

#include <fcntl.h>
#include <linux/fs.h>
#include <sys/ioctl.h>
#include <sys/resource.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <semaphore>
#include <thread>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "client/map_client.h"
#include "common/frame_memory.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/sqlite_map_store.h"
#include "tests/server/cluster_key.h"
#include "tests/server/server_fixture.h"
#include "tests/server/wire_frames.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;

namespace fs = std::filesystem;
using storage::testing::AdaptiveLoopOptions;
using storage::testing::LoopFrames;
using storage::testing::LoopOptions;
using storage::testing::StoredFrame;
using ::testing::HasSubstr;

using testing::ExpectSameAsOffline;
using testing::OfflineResults;
using testing::ReadOnlyStore;
using testing::RuleOptions;
using testing::SameBits;
using testing::ServerTest;
using testing::WireFrame;

// With fixed thresholds and with adaptive ones (whose state is part of the map).
class ServerRuleTest : public ServerTest, public ::testing::WithParamInterface<bool> {};

TEST_P(ServerRuleTest, StreamedPosesAreTheEnginesAndSurviveARestart) {
  const bool adaptive = GetParam();
  StartServer();
  ASSERT_TRUE(client_->CreateMap("loop", RuleOptions(adaptive)).ok());
  constexpr size_t kCut = 300;
  {
    auto session = client_->OpenSession(Open("loop", "robot"));
    ASSERT_THAT(session, IsOk());
    EXPECT_EQ((*session)->opened().session_id(), 1u);
    const std::vector<v1::PoseUpdate> replies = StreamFrames(**session, 0, kCut);
    ASSERT_EQ(replies.size(), kCut);
    for (size_t i = 0; i < kCut; ++i) {
      ASSERT_EQ(replies[i].seq(), i);
      ExpectSameAsOffline(replies[i], i, adaptive);
    }
  }
  absl::StatusOr<v1::MapStats> before = client_->GetMapStats("loop");
  ASSERT_THAT(before, IsOk());
  EXPECT_GT(before->landmarks(), 10u);
  EXPECT_GT(before->bytes_on_disk(), before->landmarks() * 600);
  // The thresholds the next frame is decided under.
  const Thresholds next = OfflineResults(adaptive)[kCut].thresholds;
  EXPECT_EQ(before->adaptive_thresholds(), adaptive);
  EXPECT_EQ(before->create_threshold(), next.create);
  EXPECT_EQ(before->recognize_threshold(), next.recognize);
  EXPECT_EQ(before->threshold_samples(),
            adaptive
                ? (kCut - 1) * static_cast<uint64_t>(RuleOptions(true).local_view().vt_adaptive().samples_per_frame())
                : 0u);

  // A new server process on the same file: the map is there, and the session resumes
  // exactly where it stopped.
  server_->Shutdown();
  server_.reset();
  {
    // The session's end gave the map as kept its least-squares poses.
    auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), ReadOnlyStore()));
    absl::StatusOr<std::unique_ptr<Map>> stored = store->LoadMap("loop");
    ASSERT_THAT(stored, IsOk());
    EXPECT_GT((*stored)->graph().size(), 0u);
    EXPECT_EQ((*stored)->solved_poses().size(), (*stored)->graph().size());
  }
  StartServer();
  absl::StatusOr<v1::MapStats> after = client_->GetMapStats("loop");
  ASSERT_THAT(after, IsOk());
  EXPECT_EQ(after->landmarks(), before->landmarks());
  EXPECT_EQ(after->experiences(), before->experiences());
  EXPECT_EQ(after->links(), before->links());
  // Read from the store now (the map is not loaded): the same.
  EXPECT_EQ(after->create_threshold(), before->create_threshold());
  EXPECT_EQ(after->recognize_threshold(), before->recognize_threshold());
  EXPECT_EQ(after->threshold_samples(), before->threshold_samples());
  auto session = client_->OpenSession(Open("loop", "robot", v1::OpenSession::MODE_MAPPING, /*resume=*/true));
  ASSERT_THAT(session, IsOk());
  EXPECT_EQ((*session)->opened().resumed_from(), 1u);
  EXPECT_EQ((*session)->opened().landmarks(), before->landmarks());
  const std::vector<v1::PoseUpdate> replies = StreamFrames(**session, kCut, LoopFrames().size());
  ASSERT_EQ(replies.size(), LoopFrames().size() - kCut);
  for (size_t i = 0; i < replies.size(); ++i) ExpectSameAsOffline(replies[i], kCut + i, adaptive);
}

INSTANTIATE_TEST_SUITE_P(Rules, ServerRuleTest, ::testing::Bool(), [](const ::testing::TestParamInfo<bool>& param) {
  return param.param ? "Adaptive" : "Fixed";
});

// Two clients mapping one adaptive map at once (asked for over the server's fixed
// default thresholds) both feed its thresholds: every frame of either is sampled.
TEST_F(ServerTest, TwoClientsMapOneAdaptiveMapTogether) {
  StartServer();
  RatSlamOptions adaptive;
  adaptive.mutable_local_view()->set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_ADAPTIVE);
  absl::StatusOr<v1::MapInfo> info = client_->CreateMap("shared", adaptive);
  ASSERT_THAT(info, IsOk());
  EXPECT_TRUE(UsesAdaptiveThresholds(info->options().local_view()));
  const size_t lap = LoopFrames().size() / 2;
  auto first = client_->OpenSession(Open("shared", "first"));
  ASSERT_THAT(first, IsOk());
  auto second_client = Connect({});
  auto second = second_client->OpenSession(Open("shared", "second"));
  ASSERT_THAT(second, IsOk());
  std::vector<v1::PoseUpdate> a, b;
  std::thread other([&] { b = StreamFrames(**second, lap, LoopFrames().size()); });
  a = StreamFrames(**first, 0, lap);
  other.join();
  ASSERT_EQ(a.size(), lap);
  ASSERT_EQ(b.size(), LoopFrames().size() - lap);
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("shared");
  ASSERT_THAT(stats, IsOk());
  EXPECT_TRUE(stats->adaptive_thresholds());
  // Only the very first frame of the map, with no landmark yet to compare with, is not sampled.
  const uint64_t per_frame = static_cast<uint64_t>(info->options().local_view().vt_adaptive().samples_per_frame());
  EXPECT_EQ(stats->threshold_samples(), (LoopFrames().size() - 1) * per_frame);
  EXPECT_LE(stats->recognize_threshold(), stats->create_threshold());
  EXPECT_NE(stats->create_threshold(), ConfiguredThresholds(info->options().local_view()).create);
}

// The same server over PostgreSQL (store.postgresql): a mapping session gives exactly the
// offline engine's results, and a server started afresh on the same database resumes it
// where it stopped, so the whole loop still matches offline.
TEST_F(ServerTest, MapsInPostgresqlAndResumesInANewServer) {
  if (!storage::testing::StoreAvailable(storage::testing::StoreKind::kPostgres)) {
    GTEST_SKIP() << "PostgreSQL is not installed";
  }
  *config_.mutable_store()->mutable_postgresql() = storage::testing::NewPostgresDatabase();
  StartServer();
  ASSERT_THAT(client_->CreateMap("pg", LoopOptions()), IsOk());
  const size_t lap = LoopFrames().size() / 2;
  {
    auto session = client_->OpenSession(Open("pg", "robot"));
    ASSERT_THAT(session, IsOk());
    const std::vector<v1::PoseUpdate> replies = StreamFrames(**session, 0, lap);
    ASSERT_EQ(replies.size(), lap);
    for (size_t i = 0; i < lap; ++i) ExpectSameAsOffline(replies[i], i);
  }
  client_.reset();
  server_.reset();
  StartServer();
  auto resumed = client_->OpenSession(Open("pg", "robot", v1::OpenSession::MODE_MAPPING, /*resume=*/true));
  ASSERT_THAT(resumed, IsOk());
  const std::vector<v1::PoseUpdate> rest = StreamFrames(**resumed, lap, LoopFrames().size());
  ASSERT_EQ(rest.size(), LoopFrames().size() - lap);
  for (size_t i = 0; i < rest.size(); ++i) ExpectSameAsOffline(rest[i], lap + i);
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("pg");
  ASSERT_THAT(stats, IsOk());
  uint32_t landmarks = 0;
  for (const FrameResult& r : OfflineResults()) {
    if (r.new_template) landmarks = std::max(landmarks, *r.new_template + 1);
  }
  EXPECT_EQ(stats->landmarks(), landmarks);
  EXPECT_EQ(stats->sessions(), 2u);
  absl::StatusOr<std::vector<v1::MapInfo>> maps = client_->ListMaps();
  ASSERT_THAT(maps, IsOk());
  ASSERT_EQ(maps->size(), 1u);
}

// Three servers on one PostgreSQL database, a client on each, one map: the first client's
// server writes the map, the others forward their streams there, and the sharing holds as
// on one server (the second recognises the first's landmarks while both are open, and a
// localisation session on the third finds them). Any server answers for the map, and a
// watch on the third follows the map where it is written.
TEST_F(ServerTest, ThreeServersShareOneMapInPostgresql) {
  if (!storage::testing::StoreAvailable(storage::testing::StoreKind::kPostgres)) {
    GTEST_SKIP() << "PostgreSQL is not installed";
  }
  *config_.mutable_store()->mutable_postgresql() = storage::testing::NewPostgresDatabase();
  config_.set_cluster_key_file(testing::WriteClusterKey(Path("cluster.key")));
  StartServer();
  // Each server has a scratch folder of its own, as on separate machines.
  ServerConfig second_config = config_, third_config = config_;
  second_config.set_db(Path("second.db"));
  third_config.set_db(Path("third.db"));
  absl::StatusOr<std::unique_ptr<Server>> other = Server::Start(second_config);
  ASSERT_THAT(other, IsOk());
  auto other_client = client::MapClient::Connect((*other)->address(), {});
  ASSERT_THAT(other_client, IsOk());
  absl::StatusOr<std::unique_ptr<Server>> third = Server::Start(third_config);
  ASSERT_THAT(third, IsOk());
  auto third_client = client::MapClient::Connect((*third)->address(), {});
  ASSERT_THAT(third_client, IsOk());

  ASSERT_THAT(client_->CreateMap("shared", LoopOptions()), IsOk());
  // Watched on the third before anyone writes the map: a watch there, which ends (to be
  // made again) once another server writes the map.
  auto early = (*third_client)->WatchMap("shared");
  ASSERT_THAT(early, IsOk());
  const size_t lap = LoopFrames().size() / 2;
  auto first = client_->OpenSession(Open("shared", "first"));
  ASSERT_THAT(first, IsOk());
  const std::vector<v1::PoseUpdate> mapped = StreamFrames(**first, 0, lap, nullptr, /*close=*/false);
  ASSERT_EQ(mapped.size(), lap);
  {
    std::atomic<bool> ended{false};
    std::thread guard([&early, &ended] {
      const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
      while (!ended && std::chrono::steady_clock::now() < deadline) {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
      (*early)->Cancel();  // a watch that never ends fails the test rather than hang it
    });
    v1::MapEvent event;
    while ((*early)->Next(&event)) {
    }
    ended = true;
    EXPECT_THAT((*early)->Finish(), StatusIs(absl::StatusCode::kUnavailable))
        << "a watch on a server that does not write the map did not end when another came to write it";
    guard.join();
  }
  // Watched again: forwarded to the map's writer, whose version and events it gets.
  auto watch = (*third_client)->WatchMap("shared");
  ASSERT_THAT(watch, IsOk());
  // Written by the watching thread while the test reads them.
  std::atomic<size_t> watched_experiences{0};
  std::atomic<bool> saw_second{false};
  std::thread watching([&] {
    v1::MapEvent event;
    bool first_event = true;
    while ((*watch)->Next(&event)) {
      if (first_event) {
        EXPECT_GT(event.map_version(), 0u) << "the resync is not the writer's";
      }
      first_event = false;
      watched_experiences += static_cast<size_t>(event.new_experiences_size());
      for (const v1::SessionPose& pose : event.sessions()) {
        if (pose.client_name() == "second") saw_second = true;
      }
    }
  });
  for (size_t i = 0; i < lap; ++i) ExpectSameAsOffline(mapped[i], i);
  uint64_t first_landmarks = 0;
  for (const auto& u : mapped) {
    if (u.landmark().kind() == v1::LandmarkEvent::KIND_CREATED) {
      first_landmarks = std::max(first_landmarks, u.landmark().id() + 1);
    }
  }

  auto second = (*other_client)->OpenSession(Open("shared", "second"));
  ASSERT_THAT(second, IsOk());
  EXPECT_EQ((*second)->opened().landmarks(), first_landmarks);
  const std::vector<v1::PoseUpdate> replies = StreamFrames(**second, lap, LoopFrames().size());
  ASSERT_EQ(replies.size(), LoopFrames().size() - lap);
  size_t recognised = 0;
  for (const auto& u : replies) {
    recognised += u.landmark().kind() == v1::LandmarkEvent::KIND_MATCHED && u.landmark().id() < first_landmarks;
  }
  EXPECT_GT(recognised, replies.size() / 4) << "the second client saw few of the first's landmarks";
  auto localizer = (*third_client)->OpenSession(Open("shared", "third", v1::OpenSession::MODE_LOCALIZATION));
  ASSERT_THAT(localizer, IsOk());
  size_t found = 0;
  for (const auto& u : StreamFrames(**localizer, 0, 100))
    found += u.landmark().kind() == v1::LandmarkEvent::KIND_MATCHED;
  EXPECT_GT(found, 25u) << "the third client's localisation found few of the map's landmarks";
  // The watch saw what the second client added, through the server that forwarded it.
  for (int wait = 0; wait < 100 && !saw_second; ++wait) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  (*watch)->Cancel();
  watching.join();
  EXPECT_GT(watched_experiences.load(), 0u);
  EXPECT_TRUE(saw_second) << "the watch did not see the second client's poses";
  for (client::MapClient* c : {client_.get(), other_client->get(), third_client->get()}) {
    absl::StatusOr<v1::MapStats> stats = c->GetMapStats("shared");
    ASSERT_THAT(stats, IsOk());
    EXPECT_EQ(stats->sessions(), 3u);
    EXPECT_EQ(stats->open_sessions(), 1u);  // the first is still open
    absl::StatusOr<std::vector<v1::MapInfo>> maps = c->ListMaps();
    ASSERT_THAT(maps, IsOk());
    EXPECT_EQ(maps->size(), 1u);
  }
  // The calls that read the map as its writer holds it are forwarded to the writer too,
  // and answer the same from either server.
  const v1::Image image = WireFrame(60, LoopFrames()[60]).image();
  absl::StatusOr<v1::LocalizeResponse> here = client_->Localize("shared", image);
  absl::StatusOr<v1::LocalizeResponse> there = (*other_client)->Localize("shared", image);
  ASSERT_THAT(here, IsOk());
  ASSERT_THAT(there, IsOk());
  EXPECT_EQ(there->status(), v1::LocalizeResponse::STATUS_FOUND);
  EXPECT_EQ(there->SerializeAsString(), here->SerializeAsString());
  absl::StatusOr<v1::MapGraph> graph_here = client_->GetMapGraph("shared");
  absl::StatusOr<v1::MapGraph> graph_there = (*other_client)->GetMapGraph("shared");
  ASSERT_THAT(graph_there, IsOk());
  ASSERT_THAT(graph_here, IsOk());
  EXPECT_EQ(graph_there->experiences_size(), graph_here->experiences_size());
  EXPECT_GT(graph_there->experiences_size(), 0);
  absl::StatusOr<v1::Landmark> landmark = (*other_client)->GetLandmark("shared", 0);
  ASSERT_THAT(landmark, IsOk());
  EXPECT_FALSE(landmark->png().empty());
  (*first)->CloseSend();
  v1::PoseUpdate ignored;
  while ((*first)->Receive(&ignored)) {
  }
  EXPECT_THAT((*first)->Finish(), IsOk());
  third_client->reset();
  third->reset();
  other_client->reset();
  other->reset();
}

TEST_F(ServerTest, TwoClientsShareOneMap) {
  StartServer();
  ASSERT_TRUE(client_->CreateMap("shared", LoopOptions()).ok());
  const size_t lap = LoopFrames().size() / 2;
  auto first = client_->OpenSession(Open("shared", "first"));
  ASSERT_TRUE(first.ok());
  const std::vector<v1::PoseUpdate> mapped = StreamFrames(**first, 0, lap, nullptr, /*close=*/false);
  ASSERT_EQ(mapped.size(), lap);
  uint64_t first_landmarks = 0;
  for (const auto& u : mapped) {
    if (u.landmark().kind() == v1::LandmarkEvent::KIND_CREATED)
      first_landmarks = std::max(first_landmarks, u.landmark().id() + 1);
  }
  ASSERT_GT(first_landmarks, 5u);

  // While the first is still open, a second client drives the same route (the second lap)
  // and recognises the first's landmarks, linking into the same graph.
  auto second_client = Connect({});
  auto second = second_client->OpenSession(Open("shared", "second"));
  ASSERT_THAT(second, IsOk());
  EXPECT_EQ((*second)->opened().landmarks(), first_landmarks);
  const std::vector<v1::PoseUpdate> replies = StreamFrames(**second, lap, LoopFrames().size());
  size_t recognised = 0;
  for (const auto& u : replies) {
    recognised += u.landmark().kind() == v1::LandmarkEvent::KIND_MATCHED && u.landmark().id() < first_landmarks;
  }
  EXPECT_GT(recognised, replies.size() / 4) << "the second client saw few of the first's landmarks";
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("shared");
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->open_sessions(), 1u);  // the first is still open
  EXPECT_EQ(stats->sessions(), 2u);
  (*first)->CloseSend();
  v1::PoseUpdate ignored;
  while ((*first)->Receive(&ignored)) {
  }
  EXPECT_TRUE((*first)->Finish().ok());
}

TEST_F(ServerTest, LocalisationReadsTheMapAndSeesNewLandmarks) {
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  auto mapper = client_->OpenSession(Open("m", "mapper"));
  ASSERT_TRUE(mapper.ok());
  auto localizer = Connect({})->OpenSession(Open("m", "viewer", v1::OpenSession::MODE_LOCALIZATION));
  ASSERT_THAT(localizer, IsOk());
  EXPECT_EQ((*localizer)->opened().landmarks(), 0u);
  // The mapper maps the first 120 frames; the localiser, open all along, then recognises them.
  ASSERT_EQ(StreamFrames(**mapper, 0, 120, nullptr, false).size(), 120u);
  absl::StatusOr<v1::MapStats> before = client_->GetMapStats("m");
  ASSERT_TRUE(before.ok());
  const std::vector<v1::PoseUpdate> seen = StreamFrames(**localizer, 0, 120);
  size_t matched = 0;
  for (const auto& u : seen) {
    EXPECT_NE(u.landmark().kind(), v1::LandmarkEvent::KIND_CREATED);
    matched += u.landmark().kind() == v1::LandmarkEvent::KIND_MATCHED;
  }
  EXPECT_GT(matched, 60u);
  absl::StatusOr<v1::MapStats> after = client_->GetMapStats("m");
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(after->landmarks(), before->landmarks());
  EXPECT_EQ(after->experiences(), before->experiences());
  EXPECT_EQ(after->links(), before->links());
  (*mapper)->CloseSend();
  v1::PoseUpdate ignored;
  while ((*mapper)->Receive(&ignored)) {
  }
  EXPECT_TRUE((*mapper)->Finish().ok());
}

// Runs one stream whose requests are `requests` and returns how it ended.
absl::Status RawStream(const std::string& address, const std::vector<v1::StreamRequest>& requests,
                       const std::string& token = "") {
  auto channel = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
  auto stub = v1::SlamService::NewStub(channel);
  grpc::ClientContext context;
  if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
  auto stream = stub->Stream(&context);
  for (const auto& r : requests) {
    if (!stream->Write(r)) break;
  }
  stream->WritesDone();
  v1::StreamResponse response;
  while (stream->Read(&response)) {
  }
  return client::FromGrpc(stream->Finish());
}

v1::StreamRequest OpenRequest(const std::string& map) {
  v1::StreamRequest r;
  r.mutable_open()->set_map(map);
  r.mutable_open()->set_mode(v1::OpenSession::MODE_MAPPING);
  return r;
}

v1::StreamRequest FrameRequest(const v1::Frame& frame) {
  v1::StreamRequest r;
  *r.mutable_frame() = frame;
  return r;
}

TEST_F(ServerTest, BadStreamsGetTheRightCodeAndAMessage) {
  config_.mutable_limits()->set_max_message_bytes(1 << 20);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  const std::string address = server_->address();
  const v1::Frame good = WireFrame(0, LoopFrames()[0]);

  absl::Status s = RawStream(address, {FrameRequest(good)});
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("first message"));

  s = RawStream(address, {OpenRequest("nope")});
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(s.message(), HasSubstr("no map named 'nope'"));

  s = RawStream(address, {OpenRequest("../etc")});
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));

  v1::Frame wrong_size = good;
  wrong_size.mutable_image()->set_width(good.image().width() + 1);
  s = RawStream(address, {OpenRequest("m"), FrameRequest(wrong_size)});
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("image.data has"));

  v1::Frame nan = good;
  nan.mutable_odometry()->set_v_rot(std::nan(""));
  s = RawStream(address, {OpenRequest("m"), FrameRequest(nan)});
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("finite"));

  v1::Frame corrupt = good;
  corrupt.mutable_image()->set_encoding(v1::Image::ENCODING_PNG_OR_JPEG);
  corrupt.mutable_image()->set_data("\x89PNG\r\n\x1a\n garbage that is not a png at all, not even close");
  s = RawStream(address, {OpenRequest("m"), FrameRequest(corrupt)});
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));

  v1::Frame second = WireFrame(1, LoopFrames()[1]);
  second.set_seq(0);
  s = RawStream(address, {OpenRequest("m"), FrameRequest(good), FrameRequest(second)});
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("seq must increase"));

  v1::Frame huge = good;
  huge.mutable_image()->set_width(1500);
  huge.mutable_image()->set_height(1000);
  huge.mutable_image()->mutable_data()->assign(1500 * 1000, 'x');
  s = RawStream(address, {OpenRequest("m"), FrameRequest(huge)});
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kResourceExhausted));

  // The good frames of a failed stream were answered and their landmarks committed.
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("m");
  ASSERT_TRUE(stats.ok());
  EXPECT_GE(stats->landmarks(), 1u);
  // And the server still serves.
  auto session = client_->OpenSession(Open("m", "after"));
  ASSERT_THAT(session, IsOk());
}

// A second server on the first one's database cleared its scratch folder (its uploads in
// progress) and ended its open sessions as abandoned. It is refused before it touches
// either, and the first goes on as if nothing happened.
TEST_F(ServerTest, ASecondServerOnTheSameDatabaseIsRefused) {
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  auto session = client_->OpenSession(Open("m", "robot"));
  ASSERT_THAT(session, IsOk());
  ASSERT_EQ(StreamFrames(**session, 0, 20, nullptr, /*close=*/false).size(), 20u);
  const std::string left = Path("maps.db.tmp/upload-in-progress");
  std::ofstream(left) << "an upload";

  absl::StatusOr<std::unique_ptr<Server>> second = Server::Start(config_);
  EXPECT_THAT(second.status(), StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("another ratslam-server")));
  EXPECT_TRUE(std::filesystem::exists(left));
  EXPECT_EQ(StreamFrames(**session, 20, 40).size(), 20u);  // the session was not ended, and ends cleanly
  // Once the first has stopped, the database is free again.
  client_.reset();
  server_.reset();
  StartServer();
  EXPECT_FALSE(std::filesystem::exists(left));  // what a stopped server left is cleared
}

// The scratch folder beside the database goes with the server that made it: a stopped
// server leaves no empty maps.db.tmp/ behind (a refused second server never removes the
// first's).
TEST_F(ServerTest, AStoppedServerLeavesNoScratchFolder) {
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  ASSERT_TRUE(std::filesystem::is_directory(Path("maps.db.tmp")));
  EXPECT_FALSE(Server::Start(config_).ok());
  EXPECT_TRUE(std::filesystem::is_directory(Path("maps.db.tmp"))) << "a refused server removed the first's folder";
  client_.reset();
  server_.reset();
  EXPECT_FALSE(std::filesystem::exists(Path("maps.db.tmp")));
}

// A stored map that no longer loads is damage to the server's data, not a bad request: it
// was INVALID_ARGUMENT, which tells a client to change what it sent. Each way a stored map
// can be broken behind the server's back is DATA_LOSS on every call that loads it.
TEST_F(ServerTest, AStoredMapThatCannotBeLoadedIsDataLoss) {
  StartServer();
  RatSlamOptions out_of_range = LoopOptions();
  out_of_range.mutable_local_view()->set_vt_match_threshold(5);
  const std::vector<std::pair<std::string, std::string>> damage = {
      {"options", absl::StrCat("UPDATE maps SET options = X'", absl::BytesToHexString(out_of_range.SerializeAsString()),
                               "' WHERE name = 'options'")},
      {"cells", "UPDATE templates SET cells = X'00' WHERE map_id = (SELECT id FROM maps WHERE name = 'cells')"},
      {"links", "UPDATE links SET id = id + 5 WHERE map_id = (SELECT id FROM maps WHERE name = 'links')"},
      {"reference",
       "UPDATE experiences SET template_id = 999 WHERE map_id = (SELECT id FROM maps WHERE name = "
       "'reference')"},
  };
  for (const auto& [map, sql] : damage) {
    SCOPED_TRACE(map);
    ASSERT_TRUE(client_->CreateMap(map, LoopOptions()).ok());
    {
      auto session = client_->OpenSession(Open(map, "robot"));
      ASSERT_THAT(session, IsOk());
      ASSERT_EQ(StreamFrames(**session, 0, 30).size(), 30u);
    }
    // Unloaded, then broken where it is kept.
    server_.reset();
    storage::testing::RawSql(Path("maps.db"), sql);
    StartServer();
    EXPECT_THAT(client_->OpenSession(Open(map, "robot")).status(), StatusIs(absl::StatusCode::kDataLoss));
    EXPECT_THAT(client_->GetMapGraph(map).status(), StatusIs(absl::StatusCode::kDataLoss));
  }
}

TEST_F(ServerTest, MapRpcsValidateAndReport) {
  StartServer();
  EXPECT_THAT(client_->CreateMap("bad/name", LoopOptions()), StatusIs(absl::StatusCode::kInvalidArgument));
  RatSlamOptions bad;
  bad.mutable_local_view()->set_template_x_size(0);
  absl::Status s = client_->CreateMap("x", bad).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("template_x_size"));
  // Omitted options take the server's defaults.
  RatSlamOptions partial;
  partial.mutable_local_view()->set_vt_create_threshold(0.08);
  absl::StatusOr<v1::MapInfo> info = client_->CreateMap("x", partial);
  ASSERT_THAT(info, IsOk());
  EXPECT_EQ(info->options().local_view().template_x_size(), LoopOptions().local_view().template_x_size());
  EXPECT_EQ(info->options().local_view().vt_create_threshold(), 0.08);
  EXPECT_THAT(client_->CreateMap("x", partial), StatusIs(absl::StatusCode::kAlreadyExists));
  EXPECT_THAT(client_->GetMap("y"), StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(client_->GetMapStats("y"), StatusIs(absl::StatusCode::kNotFound));
  absl::StatusOr<std::vector<v1::MapInfo>> maps = client_->ListMaps();
  ASSERT_TRUE(maps.ok());
  ASSERT_EQ(maps->size(), 1u);

  auto session = client_->OpenSession(Open("x", "robot"));
  ASSERT_TRUE(session.ok());
  s = client_->DeleteMap("x");
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(s.message(), HasSubstr("in use"));
  (*session)->CloseSend();
  v1::PoseUpdate ignored;
  while ((*session)->Receive(&ignored)) {
  }
  EXPECT_TRUE((*session)->Finish().ok());
  EXPECT_TRUE(client_->DeleteMap("x").ok());
  EXPECT_THAT(client_->GetMap("x"), StatusIs(absl::StatusCode::kNotFound));
}

TEST_F(ServerTest, ExportsImportsAndLocalisesOneImage) {
  StartServer();
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  {
    auto session = client_->OpenSession(Open("loop", "robot"));
    ASSERT_TRUE(session.ok());
    ASSERT_EQ(StreamFrames(**session, 0, 200).size(), 200u);
  }
  absl::StatusOr<std::string> bytes = client_->ExportMap("loop");
  ASSERT_THAT(bytes, IsOk());
  EXPECT_EQ(bytes->substr(0, 15), "SQLite format 3");
  absl::StatusOr<v1::MapInfo> copy = client_->ImportMap(*bytes, "copy", false);
  ASSERT_THAT(copy, IsOk());
  EXPECT_THAT(client_->ImportMap(*bytes, "copy", false), StatusIs(absl::StatusCode::kAlreadyExists));
  EXPECT_TRUE(client_->ImportMap(*bytes, "copy", true).ok());
  EXPECT_EQ(client_->ImportMap("not a database at all", "junk", false).status().code(),
            absl::StatusCode::kInvalidArgument);
  auto original = client_->GetMapStats("loop");
  auto imported = client_->GetMapStats("copy");
  ASSERT_TRUE(original.ok() && imported.ok());
  EXPECT_EQ(imported->landmarks(), original->landmarks());
  EXPECT_EQ(imported->links(), original->links());

  // One image of the mapped route: its landmark, and where it was seen.
  const StoredFrame& f = LoopFrames()[60];
  v1::Image image;
  image.set_encoding(v1::Image::ENCODING_GRAY8);
  image.set_width(static_cast<uint32_t>(f.width));
  image.set_height(static_cast<uint32_t>(f.height));
  image.set_data(f.pixels.data(), f.pixels.size());
  absl::StatusOr<v1::LocalizeResponse> found = client_->Localize("copy", image);
  ASSERT_THAT(found, IsOk());
  EXPECT_EQ(found->status(), v1::LocalizeResponse::STATUS_FOUND);
  EXPECT_LT(found->distance(), LoopOptions().local_view().vt_recognize_threshold());
  EXPECT_FALSE(found->experiences().empty());
  if (found->rival_landmark_id() >= 0) {
    EXPECT_GT(found->distance(), 0);
    EXPECT_GT(found->rival_distance(), found->distance());
  } else {
    EXPECT_EQ(found->rival_distance(), -1);
  }
  for (double bad : {-0.5, 1.5, std::nan("")}) {
    absl::Status refused = client_->Localize("copy", image, bad).status();
    EXPECT_THAT(refused, StatusIs(absl::StatusCode::kInvalidArgument)) << bad;
    EXPECT_THAT(refused.message(), HasSubstr("rival_ratio")) << bad;
  }
  // Noise is nowhere.
  std::string noise(f.pixels.size(), '\0');
  for (size_t i = 0; i < noise.size(); ++i) noise[i] = static_cast<char>((i * 7919) % 251);
  image.set_data(noise);
  found = client_->Localize("copy", image);
  ASSERT_TRUE(found.ok());
  EXPECT_EQ(found->status(), v1::LocalizeResponse::STATUS_NOT_FOUND);
  EXPECT_THAT(client_->Localize("none", image), StatusIs(absl::StatusCode::kNotFound));
  image.set_width(3);
  absl::Status bad = client_->Localize("copy", image).status();
  EXPECT_THAT(bad, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(bad.message(), HasSubstr("image"));
}

TEST_F(ServerTest, TokenIsCheckedOnEveryCall) {
  std::ofstream(Path("token")) << "s3cret-token\n";
  config_.set_access_token_file(Path("token"));
  StartServer();
  EXPECT_THAT(client_->ListMaps(), StatusIs(absl::StatusCode::kUnauthenticated));
  EXPECT_THAT(client_->CreateMap("m", LoopOptions()), StatusIs(absl::StatusCode::kUnauthenticated));
  EXPECT_THAT(client_->OpenSession(Open("m", "r")), StatusIs(absl::StatusCode::kUnauthenticated));
  client::ClientOptions wrong;
  wrong.access_token = "s3cret-tokeN";
  EXPECT_THAT(Connect(wrong)->ListMaps(), StatusIs(absl::StatusCode::kUnauthenticated));
  client::ClientOptions right;
  right.access_token = "s3cret-token";
  auto authorised = Connect(right);
  EXPECT_TRUE(authorised->CreateMap("m", LoopOptions()).ok());
  auto session = authorised->OpenSession(Open("m", "r"));
  EXPECT_THAT(session, IsOk());
}

TEST_F(ServerTest, AReadOnlyTokenMayReadAndLocaliseButNotWrite) {
  auto [writer, reader] = StartServerWithTwoTokens();
  ASSERT_TRUE(writer->CreateMap("m", LoopOptions()).ok());
  {
    auto mapper = writer->OpenSession(Open("m", "mapper"));
    ASSERT_THAT(mapper, IsOk());
    EXPECT_EQ(StreamFrames(**mapper, 0, 60).size(), 60u);
    (*mapper)->CloseSend();
    EXPECT_TRUE((*mapper)->Finish().ok());
  }
  absl::StatusOr<std::string> exported = writer->ExportMap("m");
  ASSERT_TRUE(exported.ok());

  EXPECT_TRUE(reader->ListMaps().ok());
  EXPECT_TRUE(reader->GetMap("m").ok());
  EXPECT_TRUE(reader->GetMapStats("m").ok());
  EXPECT_TRUE(reader->ExportMap("m").ok());
  auto localiser = reader->OpenSession(Open("m", "viewer", v1::OpenSession::MODE_LOCALIZATION));
  ASSERT_THAT(localiser, IsOk());
  EXPECT_EQ(StreamFrames(**localiser, 0, 10).size(), 10u);
  (*localiser)->CloseSend();
  EXPECT_TRUE((*localiser)->Finish().ok());

  auto denied = [](const absl::Status& s, const char* what) {
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kPermissionDenied)) << what << ": " << s;
    EXPECT_THAT(s.message(), HasSubstr("read")) << what;
  };
  denied(reader->CreateMap("n", LoopOptions()).status(), "CreateMap");
  denied(reader->DeleteMap("m"), "DeleteMap");
  denied(reader->ImportMap(*exported, "copy", false).status(), "ImportMap");
  denied(reader->OpenSession(Open("m", "intruder")).status(), "mapping stream");
  // Nothing was changed by the refused calls.
  auto maps = writer->ListMaps();
  ASSERT_TRUE(maps.ok());
  EXPECT_EQ(maps->size(), 1u);
  absl::StatusOr<std::vector<storage::SessionInfo>> sessions;
  {
    auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), ReadOnlyStore()));
    sessions = store->ListSessions("m");
  }
  ASSERT_TRUE(sessions.ok());
  for (const storage::SessionInfo& s : *sessions) EXPECT_NE(s.client_name, "intruder");
}

// A certificate the test makes for 127.0.0.1 with openssl; true when it could.
bool MakeCertificate(const std::string& dir, const std::string& name) {
  const std::string command = absl::StrCat(
      "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost -addext "
      "subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout ",
      dir, "/", name, ".key -out ", dir, "/", name, ".crt 2>/dev/null");
  return std::system(command.c_str()) == 0;
}

TEST_F(ServerTest, TlsServesVerifiedClientsOnly) {
  ASSERT_TRUE(MakeCertificate(Path(""), "server")) << "openssl could not make a certificate";
  ASSERT_TRUE(MakeCertificate(Path(""), "other"));
  config_.mutable_tls()->set_cert_file(Path("server.crt"));
  config_.mutable_tls()->set_key_file(Path("server.key"));
  absl::StatusOr<std::unique_ptr<Server>> server = Server::Start(config_);
  ASSERT_THAT(server, IsOk());
  server_ = std::move(*server);

  client::ClientOptions verified;
  verified.tls_ca_file = Path("server.crt");
  auto tls = Connect(verified);
  EXPECT_TRUE(tls->CreateMap("m", LoopOptions()).ok());
  auto session = tls->OpenSession(Open("m", "robot"));
  ASSERT_THAT(session, IsOk());
  EXPECT_EQ(StreamFrames(**session, 0, 20).size(), 20u);

  // Plaintext, or a certificate signed by someone else, gets nowhere.
  EXPECT_THAT(Connect({})->ListMaps(), StatusIs(absl::StatusCode::kUnavailable));
  client::ClientOptions wrong_ca;
  wrong_ca.tls_ca_file = Path("other.crt");
  EXPECT_THAT(Connect(wrong_ca)->ListMaps(), StatusIs(absl::StatusCode::kUnavailable));

  config_.mutable_tls()->set_key_file(Path("missing.key"));
  absl::Status s = Server::Start(config_).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kFailedPrecondition));
  EXPECT_THAT(s.message(), HasSubstr("missing.key"));
}

TEST_F(ServerTest, AClientThatDoesNotReadIsPushedBack) {
  config_.mutable_limits()->set_queue_depth(4);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  // A client whose receive window stays small (no BDP growth), so that unread replies back
  // up into the server quickly instead of into the client's transport.
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, 16 * 1024);
  auto stub =
      v1::SlamService::NewStub(grpc::CreateCustomChannel(server_->address(), grpc::InsecureChannelCredentials(), args));
  grpc::ClientContext context;
  auto stream = stub->Stream(&context);
  v1::StreamRequest request;
  *request.mutable_open() = Open("m", "slow");
  ASSERT_TRUE(stream->Write(request));
  v1::StreamResponse response;
  ASSERT_TRUE(stream->Read(&response));
  ASSERT_TRUE(response.has_opened());
  // Frames round and round the loop, replies never read: the server must stop taking them.
  // Its transport still takes some (the HTTP/2 windows, which grow as they are used): 900-3000
  // frames here, more under a sanitizer; a server that did not push back would take all.
  // Once the sender is seen stuck it stops after the frame it is stuck on, so that the frames
  // mapped are those the test needs, not all kFrames (minutes under a sanitizer).
  constexpr size_t kFrames = 12000;
  std::atomic<size_t> sent{0};
  std::atomic<bool> stop{false};
  std::thread sender([&] {
    v1::StreamRequest r;
    for (size_t i = 0; i < kFrames && !stop.load(); ++i) {
      StoredFrame f = LoopFrames()[i % LoopFrames().size()];
      f.timestamp = 0.2 * static_cast<double>(i + 1);
      *r.mutable_frame() = WireFrame(i, f);
      if (!stream->Write(r)) break;
      ++sent;
    }
    stream->WritesDone();
  });
  // Until the sender is stuck: how soon depends on how fast the map's worker gets through
  // the frames before the replies back up (far slower under a sanitizer), how many frames
  // it takes before that does not.
  std::this_thread::sleep_for(std::chrono::milliseconds(2500));
  size_t sent_unread = sent.load();
  for (const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(30);
       std::chrono::steady_clock::now() < give_up;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    const size_t now = sent.load();
    if (now == sent_unread) break;
    sent_unread = now;
  }
  stop = true;
  EXPECT_LT(sent_unread, kFrames / 2) << "the server kept reading from a client that reads nothing";
  // Reading now, every reply comes, in order, and the stuck sender moves again.
  size_t received = 0;
  while (stream->Read(&response)) {
    ASSERT_TRUE(response.has_pose());
    ASSERT_EQ(response.pose().seq(), received);
    ++received;
  }
  sender.join();
  EXPECT_TRUE(stream->Finish().ok());
  EXPECT_GT(sent.load(), sent_unread) << "the sender was never let go";
  EXPECT_EQ(received, sent.load());
  std::printf("sent before reading: %zu of %zu\n", sent_unread, kFrames);
}

// Large frames in flight must reuse the memory of those before them, not fault it back in
// (common/frame_memory.h): counted in page faults, which are what made pipelined streams
// slower than lock step, not in time.
TEST_F(ServerTest, PipelinedLargeFramesReuseTheirMemory) {
  if (!KeepFrameMemory()) GTEST_SKIP() << "the allocator is not glibc's (a sanitizer's?)";
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  auto session = client_->OpenSession(Open("m", "viewer", v1::OpenSession::MODE_LOCALIZATION));
  ASSERT_THAT(session, IsOk());
  constexpr size_t kWarmUp = 100, kCounted = 300, kWindow = 8;
  constexpr int kWidth = 640, kHeight = 480;
  std::counting_semaphore<> window(kWindow);  // a frame unanswered holds one
  std::thread sender([&] {
    v1::Frame frame;
    frame.mutable_image()->set_encoding(v1::Image::ENCODING_GRAY8);
    frame.mutable_image()->set_width(kWidth);
    frame.mutable_image()->set_height(kHeight);
    std::string pixels(static_cast<size_t>(kWidth) * kHeight, '\0');
    for (size_t i = 0; i < kWarmUp + kCounted; ++i) {
      window.acquire();
      for (size_t p = 0; p < pixels.size(); ++p) pixels[p] = static_cast<char>((p / 7 + i * 3) % 251);
      frame.set_seq(i);
      frame.set_timestamp(0.1 * static_cast<double>(i + 1));
      frame.mutable_image()->set_data(pixels);
      frame.mutable_odometry()->set_v_trans(0.5);
      if (!(*session)->Send(&frame)) break;
    }
    (*session)->CloseSend();
  });
  auto faults = [] {
    rusage usage{};
    getrusage(RUSAGE_SELF, &usage);
    return usage.ru_minflt + usage.ru_majflt;
  };
  long before = 0;
  size_t received = 0;
  v1::PoseUpdate update;
  while ((*session)->Receive(&update)) {
    if (received++ == kWarmUp) before = faults();
    window.release();
  }
  const long counted = faults() - before;
  sender.join();
  ASSERT_TRUE((*session)->Finish().ok());
  ASSERT_EQ(received, kWarmUp + kCounted);
  // A 640x480 frame spans 75 pages; without the policy each one faulted about 50.
  const double per_frame = static_cast<double>(counted) / kCounted;
  std::printf("page faults per 640x480 frame, %zu in flight: %.1f\n", kWindow, per_frame);
  EXPECT_LT(per_frame, 10.0);
}

TEST_F(ServerTest, AVanishedClientsSessionEndsNotCleanly) {
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  {
    auto polite = client_->OpenSession(Open("m", "polite"));
    ASSERT_TRUE(polite.ok());
    ASSERT_EQ(StreamFrames(**polite, 0, 10).size(), 10u);
  }
  {
    auto rude = client_->OpenSession(Open("m", "rude"));
    ASSERT_TRUE(rude.ok());
    for (size_t i = 10; i < 20; ++i) ASSERT_TRUE((*rude)->Send(WireFrame(i, LoopFrames()[i])));
    v1::PoseUpdate update;
    ASSERT_TRUE((*rude)->Receive(&update));
  }  // gone without closing: the stream is cancelled
  // The server ends the session on its own; the store says how.
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), ReadOnlyStore()));
  std::vector<storage::SessionInfo> sessions;
  for (int i = 0; i < 100; ++i) {
    sessions = *store->ListSessions("m");
    if (sessions.size() == 2 && sessions[1].ended_at) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_EQ(sessions.size(), 2u);
  EXPECT_TRUE(sessions[0].closed_cleanly);
  ASSERT_TRUE(sessions[1].ended_at.has_value()) << "the vanished client's session was never ended";
  EXPECT_FALSE(sessions[1].closed_cleanly);
  EXPECT_TRUE(sessions[1].has_agent_state);  // it can still be resumed
  // The map keeps serving.
  EXPECT_TRUE(client_->OpenSession(Open("m", "next")).ok());
}

TEST_F(ServerTest, OneHostCannotTakeEverySession) {
  config_.mutable_limits()->set_max_sessions_per_host(2);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  auto first = client_->OpenSession(Open("m", "a"));
  auto second = client_->OpenSession(Open("m", "b", v1::OpenSession::MODE_LOCALIZATION));
  ASSERT_TRUE(first.ok() && second.ok());
  absl::StatusOr<std::unique_ptr<client::Session>> third = client_->OpenSession(Open("m", "c"));
  EXPECT_THAT(third, StatusIs(absl::StatusCode::kResourceExhausted));
  EXPECT_THAT(third.status().message(), HasSubstr("max_sessions_per_host"));
  EXPECT_THAT(third.status().message(), HasSubstr("127.0.0.1"));
  (*first)->CloseSend();
  v1::PoseUpdate ignored;
  while ((*first)->Receive(&ignored)) {
  }
  EXPECT_TRUE((*first)->Finish().ok());
  EXPECT_TRUE(client_->OpenSession(Open("m", "c")).ok()) << "a closed session frees its place";
}

// Threads of this process (the server runs in it).
int ThreadCount() {
  int count = 0;
  for ([[maybe_unused]] const auto& entry : fs::directory_iterator("/proc/self/task")) ++count;
  return count;
}

TEST_F(ServerTest, ManyAbandonedStreamsLeaveNoSessionOrThreadBehind) {
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  {  // warm up: the map loaded, gRPC's pools started
    auto session = client_->OpenSession(Open("m", "warm"));
    ASSERT_TRUE(session.ok());
    ASSERT_EQ(StreamFrames(**session, 0, 5).size(), 5u);
  }
  const int threads_before = ThreadCount();
  for (int round = 0; round < 5; ++round) {
    std::vector<std::unique_ptr<client::Session>> sessions;
    for (int i = 0; i < 12; ++i) {
      auto session =
          client_->OpenSession(Open("m", absl::StrCat("r", round, "c", i),
                                    i % 2 ? v1::OpenSession::MODE_LOCALIZATION : v1::OpenSession::MODE_MAPPING));
      ASSERT_THAT(session, IsOk());
      // Frames sent and never read, or nothing at all; then the client is gone.
      for (size_t f = 0; f < static_cast<size_t>(i); ++f) (*session)->Send(WireFrame(f, LoopFrames()[f]));
      sessions.push_back(std::move(*session));
    }
  }  // every stream cancelled
  absl::StatusOr<v1::MapInfo> info;
  for (int i = 0; i < 200; ++i) {
    info = client_->GetMap("m");
    if (info.ok() && info->open_session_count() == 0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(25));
  }
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->open_session_count(), 0u) << "abandoned sessions are still open";
  // gRPC may keep a few pool threads; a thread per abandoned stream would be 60 more.
  EXPECT_LE(ThreadCount(), threads_before + 4);
  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), ReadOnlyStore()));
  absl::StatusOr<std::vector<storage::SessionInfo>> sessions = store->ListSessions("m");
  ASSERT_TRUE(sessions.ok());
  EXPECT_EQ(sessions->size(), 61u);
  for (const storage::SessionInfo& s : *sessions) EXPECT_TRUE(s.ended_at.has_value()) << s.id;
  EXPECT_TRUE(client_->OpenSession(Open("m", "after")).ok());
}

// A database at its size cap (store.max_size_mib behaves as a full disk): the stream that
// cannot commit ends RESOURCE_EXHAUSTED, having been told only of what was committed;
// reading and localising go on; freeing space (deleting a map) lets mapping resume; the
// file checks throughout.
TEST_F(ServerTest, AFullDatabaseEndsTheWritingStreamAndRecoversWhenSpaceReturns) {
  config_.mutable_store()->set_max_size_mib(1);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("noise", LoopOptions()).ok());
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  {
    auto mapper = client_->OpenSession(Open("loop", "mapper"));
    ASSERT_TRUE(mapper.ok());
    ASSERT_EQ(StreamFrames(**mapper, 0, 100).size(), 100u);
  }
  // Every noise frame is a new landmark: the file fills.
  const auto [full, max_reported] = FillWithNoise("noise", 5);
  ASSERT_THAT(full, StatusIs(absl::StatusCode::kResourceExhausted)) << full;
  EXPECT_THAT(full.message(), HasSubstr("full"));
  EXPECT_GT(max_reported, 100);

  ExpectReadsWhileUnwritable("loop");
  {
    auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), ReadOnlyStore()));
    absl::StatusOr<storage::CheckReport> report = store->Check();
    ASSERT_TRUE(report.ok());
    EXPECT_TRUE(report->ok()) << report->problems.front();
    absl::StatusOr<std::unique_ptr<Map>> stored = store->LoadMap("noise");
    ASSERT_TRUE(stored.ok());
    EXPECT_GT(static_cast<int64_t>((*stored)->templates().size()), max_reported) << "a reported landmark is missing";
  }

  // Space returns: the noise map goes, and mapping the loop carries on from where it was.
  ASSERT_TRUE(client_->DeleteMap("noise").ok());
  {
    auto mapper = client_->OpenSession(Open("loop", "mapper", v1::OpenSession::MODE_MAPPING, /*resume=*/true));
    ASSERT_THAT(mapper, IsOk());
    absl::Status finished;
    EXPECT_EQ(StreamFrames(**mapper, 100, 400, &finished).size(), 300u);
    EXPECT_THAT(finished, IsOk());
  }
  ExpectTheFileChecks(Path("maps.db"));
}

// A small tmpfs mounted for the test, unmounted at the end (root with CAP_SYS_ADMIN only).
class ScopedTmpfs {
 public:
  ScopedTmpfs(const std::string& dir, const std::string& size) : dir_(dir) {
    fs::create_directories(dir);
    mounted_ = std::system(("mount -t tmpfs -o size=" + size + " tmpfs " + dir + " 2>/dev/null").c_str()) == 0;
  }
  ~ScopedTmpfs() {
    if (mounted_) std::system(("umount -l " + dir_).c_str());
  }
  bool mounted() const { return mounted_; }
  bool Remount(const std::string& options) {
    return std::system(("mount -o remount," + options + " " + dir_).c_str()) == 0;
  }

 private:
  std::string dir_;
  bool mounted_ = false;
};

// The disk itself: a 2 MiB file system that fills under the running server and then grows.
// The writing stream ends RESOURCE_EXHAUSTED; localisation goes on; mapping resumes when
// there is room.
TEST_F(ServerTest, ARealDiskThatFillsIsSurvived) {
  // Room for the loop's first 100 frames with their write-ahead log whatever the commits'
  // grouping (1 MiB was not, once places came), not for the noise map's 4000.
  ScopedTmpfs disk(Path("disk"), "2m");
  if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs here (needs root with CAP_SYS_ADMIN)";
  config_.set_db(Path("disk/maps.db"));
  StartServer();
  ASSERT_TRUE(client_->CreateMap("noise", LoopOptions()).ok());
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  ASSERT_TRUE(MapLoop(0, 100).ok());

  // Full.
  const absl::Status full = FillWithNoise("noise", 9).first;
  EXPECT_THAT(full, StatusIs(absl::StatusCode::kResourceExhausted)) << full;

  ExpectReadsWhileUnwritable("loop");

  // Grown: mapping goes on.
  ASSERT_TRUE(disk.Remount("size=32m"));
  EXPECT_TRUE(MapLoop(100, 200).ok());

  const absl::Status more = MapLoop(200, 300);
  EXPECT_THAT(more, IsOk());
  server_->Shutdown();
  ExpectTheFileChecks(Path("disk/maps.db"));
}

// Files made immutable (`chattr +i`) for the test: the kernel then refuses writes even
// through descriptors the server already holds, which is what an operator freezing the
// database, or a file system turning read-only under a running server, looks like. Needs
// CAP_LINUX_IMMUTABLE and a file system with the flag (ext4, xfs, btrfs; not tmpfs).
class ScopedImmutable {
 public:
  explicit ScopedImmutable(std::vector<std::string> paths) : paths_(std::move(paths)) {
    for (const std::string& path : paths_) {
      if (!Set(path, true)) {
        Undo();
        return;
      }
      done_.push_back(path);
    }
    ok_ = true;
  }
  ~ScopedImmutable() { Undo(); }
  bool ok() const { return ok_; }
  void Undo() {
    for (const std::string& path : done_) Set(path, false);
    done_.clear();
  }

 private:
  static bool Set(const std::string& path, bool immutable) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) return false;
    int flags = 0;
    bool ok = ::ioctl(fd, FS_IOC_GETFLAGS, &flags) == 0;
    if (ok) {
      flags = immutable ? (flags | FS_IMMUTABLE_FL) : (flags & ~FS_IMMUTABLE_FL);
      ok = ::ioctl(fd, FS_IOC_SETFLAGS, &flags) == 0;
    }
    ::close(fd);
    return ok;
  }

  std::vector<std::string> paths_;
  std::vector<std::string> done_;
  bool ok_ = false;
};

// The database turns read-only under the running server. Writing streams end UNAVAILABLE
// (or are refused at their open) with a message that names the disk, statistics and
// localisation still answer, and once the files are writable again mapping resumes
// without a restart and the file checks.
TEST_F(ServerTest, ADatabaseMadeReadOnlyWhileServingIsSurvived) {
  StartServer();
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  ASSERT_TRUE(MapLoop(0, 100).ok());

  // A mapping stream is under way when the files freeze.
  auto mapper = client_->OpenSession(Open("loop", "mapper", v1::OpenSession::MODE_MAPPING, /*resume=*/true));
  ASSERT_THAT(mapper, IsOk());
  ASSERT_EQ(StreamFrames(**mapper, 100, 120, nullptr, /*close=*/false).size(), 20u);
  absl::StatusOr<v1::MapStats> stored = client_->GetMapStats("loop");
  ASSERT_THAT(stored, IsOk());
  {
    // The -shm index is memory-mapped and left alone: freezing a mapped file would turn
    // SQLite's stores into SIGBUS, which no real read-only file system does either.
    ScopedImmutable frozen({Path("maps.db"), Path("maps.db-wal")});
    if (!frozen.ok()) GTEST_SKIP() << "cannot make files immutable here (needs root and ext4, xfs or btrfs)";

    // After the freeze, only frames that add nothing to the map (no write to make) may be
    // answered: nothing reported may be missing from the file.
    absl::Status ended;
    const std::vector<v1::PoseUpdate> replies = StreamFrames(**mapper, 120, 200, &ended);
    EXPECT_LT(replies.size(), 80u);
    for (const v1::PoseUpdate& reply : replies) {
      EXPECT_NE(reply.landmark().kind(), v1::LandmarkEvent::KIND_CREATED) << reply.seq();
      EXPECT_FALSE(reply.loop_closure()) << reply.seq();
      if (reply.has_experience_id()) {
        EXPECT_LT(reply.experience_id(), stored->experiences()) << reply.seq();
      }
    }
    EXPECT_THAT(ended, StatusIs(absl::StatusCode::kUnavailable)) << ended;
    EXPECT_THAT(ended.message(), HasSubstr("storing the map"));
    EXPECT_THAT(ended.message(), HasSubstr("the disk refused a read or write"));
    // New writers are refused at the open.
    const absl::Status refused = MapLoop(120, 200);
    EXPECT_THAT(refused, StatusIs(absl::StatusCode::kUnavailable)) << refused;
    const absl::Status create = client_->CreateMap("other", LoopOptions()).status();
    EXPECT_THAT(create, StatusIs(absl::StatusCode::kUnavailable)) << create;
    ExpectReadsWhileUnwritable("loop", absl::StatusCode::kUnavailable);
    absl::StatusOr<v1::MapStats> during = client_->GetMapStats("loop");
    ASSERT_THAT(during, IsOk());
    EXPECT_EQ(during->landmarks(), stored->landmarks());
  }

  // Writable again: the same map goes on, and a new one can be made.
  const absl::Status resumed = MapLoop(120, 200);
  EXPECT_THAT(resumed, IsOk());
  EXPECT_TRUE(client_->CreateMap("other", LoopOptions()).ok());
  const absl::Status more = MapLoop(200, 300);
  EXPECT_THAT(more, IsOk());
  server_->Shutdown();
  ExpectTheFileChecks(Path("maps.db"));
}

TEST_F(ServerTest, HealthServiceSaysServing) {
  // (Reflection is checked against the ratslam-server program: tests/server/server_cli_test.sh.)
  StartServer();
  absl::StatusOr<bool> healthy = client_->Healthy();
  ASSERT_THAT(healthy, IsOk());
  EXPECT_TRUE(*healthy);
}

TEST_F(ServerTest, ShutdownAnswersQueuedFramesAndClosesSessions) {
  StartServer();
  ASSERT_TRUE(client_->CreateMap("m", LoopOptions()).ok());
  auto session = client_->OpenSession(Open("m", "robot"));
  ASSERT_TRUE(session.ok());
  // Frames in flight, then the server is told to stop.
  for (size_t i = 0; i < 8; ++i) ASSERT_TRUE((*session)->Send(WireFrame(i, LoopFrames()[i])));
  std::thread stopper([&] { server_->Shutdown(); });
  std::vector<v1::PoseUpdate> replies;
  v1::PoseUpdate update;
  while ((*session)->Receive(&update)) replies.push_back(update);
  const absl::Status status = (*session)->Finish();
  stopper.join();
  EXPECT_THAT(status, StatusIs(absl::StatusCode::kUnavailable)) << status;
  EXPECT_THAT(status.message(), HasSubstr("shutting down"));
  for (size_t i = 0; i < replies.size(); ++i) EXPECT_EQ(replies[i].seq(), i);
  server_.reset();

  auto store = std::move(*storage::OpenSqliteMapStore(Path("maps.db"), {}));
  absl::StatusOr<std::vector<storage::SessionInfo>> sessions = store->ListSessions("m");
  ASSERT_TRUE(sessions.ok());
  ASSERT_EQ(sessions->size(), 1u);
  EXPECT_TRUE((*sessions)[0].closed_cleanly);
  EXPECT_EQ((*sessions)[0].frames, replies.size());
  absl::StatusOr<storage::CheckReport> report = store->Check();
  ASSERT_TRUE(report.ok());
  EXPECT_TRUE(report->ok());
}

}  // namespace
}  // namespace ratslam::server

namespace ratslam::server {
namespace {

TEST(ServerConfigTest, ShippedConfigsLoadAndBadOnesNameTheKey) {
  for (const char* path : {"config/server.pbtxt", "docker/server.pbtxt"}) {
    absl::StatusOr<ServerConfig> config = LoadServerConfig(ratslam::testing::SourcePath(path));
    ASSERT_TRUE(config.ok()) << path << ": " << config.status();
    EXPECT_TRUE(ValidateServerConfig(*config).ok()) << path;
  }
  ServerConfig config;
  config.set_listen("localhost");
  EXPECT_THAT(ValidateServerConfig(config).message(), HasSubstr("listen must be HOST:PORT"));
  config.set_listen("127.0.0.1:0");
  config.mutable_limits()->set_queue_depth(0);
  EXPECT_THAT(ValidateServerConfig(config).message(), HasSubstr("limits.queue_depth"));
  config.mutable_limits()->clear_queue_depth();
  config.mutable_tls()->set_cert_file("x.crt");
  EXPECT_THAT(ValidateServerConfig(config).message(), HasSubstr("tls.cert_file and tls.key_file"));
  config.clear_tls();
  config.mutable_default_options()->mutable_local_view()->set_vt_shift_match(-2);
  EXPECT_THAT(ValidateServerConfig(config).message(), HasSubstr("default_options.local_view.vt_shift_match"));
  EXPECT_THAT(Server::Start(config), StatusIs(absl::StatusCode::kInvalidArgument));
}

TEST(ServerConfigTest, TokenFilesAreChecked) {
  const std::string dir = ::testing::TempDir();
  std::ofstream(dir + "/rw") << "alpha\n";
  std::ofstream(dir + "/ro") << "beta\n";
  std::ofstream(dir + "/same") << "alpha";
  std::ofstream(dir + "/empty") << "  \n";
  ServerConfig config;
  config.set_read_only_token_file(dir + "/ro");
  EXPECT_THAT(ReadAccessTokens(config).status().message(), HasSubstr("needs access_token_file"));
  config.set_access_token_file(dir + "/rw");
  absl::StatusOr<AccessTokens> tokens = ReadAccessTokens(config);
  ASSERT_THAT(tokens, IsOk());
  EXPECT_EQ(tokens->read_write, "alpha");
  EXPECT_EQ(tokens->read_only, "beta");
  config.set_read_only_token_file(dir + "/same");
  EXPECT_THAT(ReadAccessTokens(config).status().message(), HasSubstr("same token"));
  config.set_read_only_token_file(dir + "/empty");
  EXPECT_THAT(ReadAccessTokens(config).status().message(), HasSubstr("is empty"));
  config.set_read_only_token_file(dir + "/missing");
  EXPECT_THAT(ReadAccessTokens(config), StatusIs(absl::StatusCode::kFailedPrecondition));
}

}  // namespace
}  // namespace ratslam::server

namespace ratslam::server {
namespace {

// A localisation session on the second lap of the loop says, from its last frames, where
// it is on the map the first lap made, and Localize ranks the places a short sequence
// shows; neither changes the map.
TEST_F(ServerTest, LocalisationFromSequencesSaysWhereTheRobotIs) {
  // Room for a sequence of twelve of the loop's frames in all, not for twenty.
  const uint64_t frame_pixels = static_cast<uint64_t>(LoopFrames()[0].width) * LoopFrames()[0].height;
  config_.mutable_limits()->set_max_image_pixels(static_cast<uint32_t>(12 * frame_pixels));
  StartServer();
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  constexpr size_t kLap = 375;  // the loop's frames per lap, to within one
  {
    auto mapper = client_->OpenSession(Open("loop", "mapper"));
    ASSERT_THAT(mapper, IsOk());
    for (const v1::PoseUpdate& u : StreamFrames(**mapper, 0, kLap)) {
      EXPECT_EQ(u.localisation(), v1::LOCALISATION_UNSPECIFIED) << "a mapping session does not localise";
    }
  }
  absl::StatusOr<v1::MapStats> stats = client_->GetMapStats("loop");
  ASSERT_THAT(stats, IsOk());
  EXPECT_GE(stats->places(), kLap - 2);  // one for every frame that moved
  EXPECT_GT(stats->place_bytes(), 0u);

  auto localiser = client_->OpenSession(Open("loop", "robot", v1::OpenSession::MODE_LOCALIZATION));
  ASSERT_THAT(localiser, IsOk());
  const std::vector<v1::PoseUpdate> replies = StreamFrames(**localiser, kLap + 40, kLap + 80);
  ASSERT_EQ(replies.size(), 40u);
  size_t localised = 0;
  for (size_t k = 0; k < replies.size(); ++k) {
    const v1::PoseUpdate& u = replies[k];
    EXPECT_NE(u.localisation(), v1::LOCALISATION_UNSPECIFIED) << k;
    if (k + 1 < static_cast<size_t>(LoopOptions().place_recognition().localised_frames())) {
      EXPECT_NE(u.localisation(), v1::LOCALISATION_LOCALISED) << "localised from " << k + 1 << " frames";
    }
    if (u.localisation() != v1::LOCALISATION_LOCALISED) continue;
    ++localised;
    ASSERT_TRUE(u.has_place_id());
    EXPECT_TRUE(u.has_experience_id());
    EXPECT_GE(u.confidence(), LoopOptions().place_recognition().localised_confidence());
    // The first lap's frame at the same place laid it (every frame lays one).
    const int64_t expected = static_cast<int64_t>(kLap + 40 + k - kLap);
    EXPECT_LE(std::abs(static_cast<int64_t>(u.place_id()) - expected), 5) << k;
  }
  EXPECT_GE(localised, 20u);

  // Localize: one image is at most tentative; with the ten frames before it, localised, and
  // the best candidate is the right place.
  auto image_of = [](size_t i) { return WireFrame(i, LoopFrames()[i]).image(); };
  const size_t at = kLap + 100;
  absl::StatusOr<v1::LocalizeResponse> one = client_->Localize("loop", image_of(at), {}, 3);
  ASSERT_THAT(one, IsOk());
  EXPECT_NE(one->localisation(), v1::LOCALISATION_LOCALISED);
  EXPECT_EQ(one->sequence_frames(), 1u);
  EXPECT_LE(one->candidates_size(), 3);
  std::vector<v1::SequenceFrame> previous;
  for (size_t i = at - 9; i < at; ++i) {
    v1::SequenceFrame& f = previous.emplace_back();
    *f.mutable_image() = image_of(i);
    f.set_travelled_m(LoopFrames()[i + 1].odometry.v_trans *
                      (LoopFrames()[i + 1].timestamp - LoopFrames()[i].timestamp));
  }
  absl::StatusOr<v1::LocalizeResponse> seq = client_->Localize("loop", image_of(at), previous, 0);
  ASSERT_THAT(seq, IsOk());
  EXPECT_EQ(seq->localisation(), v1::LOCALISATION_LOCALISED) << seq->confidence();
  EXPECT_EQ(seq->sequence_frames(), 10u);
  ASSERT_EQ(seq->candidates_size(), 5);
  EXPECT_LE(std::abs(static_cast<int64_t>(seq->candidates(0).place_id()) - static_cast<int64_t>(at - kLap)), 5);
  for (int c = 1; c < seq->candidates_size(); ++c) {
    EXPECT_GE(seq->candidates(c).score(), seq->candidates(c - 1).score());
    EXPECT_GT(std::abs(static_cast<int64_t>(seq->candidates(c).place_id()) -
                       static_cast<int64_t>(seq->candidates(0).place_id())),
              LoopOptions().place_recognition().neighbourhood());
  }
  absl::StatusOr<v1::MapStats> after = client_->GetMapStats("loop");
  ASSERT_THAT(after, IsOk());
  EXPECT_EQ(after->places(), stats->places()) << "localisation wrote to the map";

  // Bad sequences are refused, naming the field.
  std::vector<v1::SequenceFrame> bad = previous;
  bad[2].set_travelled_m(std::nan(""));
  absl::Status s = client_->Localize("loop", image_of(at), bad, 0).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("previous[2].travelled_m"));
  bad = previous;
  bad[4].mutable_image()->set_data("not pixels");
  s = client_->Localize("loop", image_of(at), bad, 0).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("previous[4]"));
  std::vector<v1::SequenceFrame> long_sequence = previous;
  long_sequence.insert(long_sequence.end(), previous.begin(), previous.end());
  s = client_->Localize("loop", image_of(at), long_sequence, 0).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kResourceExhausted));
  EXPECT_THAT(s.message(), HasSubstr("for a whole sequence"));
  s = client_->Localize("loop", image_of(at), previous, 51).status();
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(s.message(), HasSubstr("max_candidates"));

  // A map without places answers one image by its landmarks and refuses a sequence.
  RatSlamOptions without = LoopOptions();
  without.mutable_place_recognition()->set_enabled(false);
  ASSERT_TRUE(client_->CreateMap("landmarks", without).ok());
  {
    auto mapper = client_->OpenSession(Open("landmarks", "mapper"));
    ASSERT_THAT(mapper, IsOk());
    StreamFrames(**mapper, 0, 60);
  }
  one = client_->Localize("landmarks", image_of(30), {}, 0);
  ASSERT_THAT(one, IsOk());
  EXPECT_EQ(one->localisation(), v1::LOCALISATION_UNSPECIFIED);
  EXPECT_EQ(one->candidates_size(), 0);
  EXPECT_THAT(client_->Localize("landmarks", image_of(30), previous, 0),
              StatusIs(absl::StatusCode::kFailedPrecondition));
}

}  // namespace
}  // namespace ratslam::server
