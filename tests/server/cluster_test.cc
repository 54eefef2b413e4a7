// Servers on one PostgreSQL database that trust each other only as far as they should
// (docs/scale-out.md): server processes against a real PostgreSQL, with strangers of the
// test's own making where a map's writer is said to be. A stranger on a dead writer's
// port, or behind a forged `replicas` row, learns no token and acknowledges nothing; a
// stopped writer costs the forwarding server nothing once its clients cancel; one client
// cannot pass its per-host limit through a forwarder; a forged mark or signature changes
// nothing.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "client/map_client.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "server/peer_auth.h"
#include "storage/postgres.h"
#include "storage/postgres_map_store.h"
#include "tests/postgres_server.h"
#include "tests/server/cluster_key.h"
#include "tests/server/server_process.h"
#include "tests/server/wire_frames.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::server {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using storage::testing::LoopFrames;
using storage::testing::LoopOptions;
using ::testing::HasSubstr;
using ::testing::Not;
using testing::ServerProcess;
using testing::WireFrame;

constexpr char kToken[] = "the-read-write-token-of-this-cluster";
constexpr char kSecret[] = "0f1e2d3c4b5a69788796a5b4c3d2e1f00f1e2d3c4b5a6978";

// What a stranger standing where the database says a map's writer is saw.
struct Seen {
  absl::Mutex mu;
  std::vector<std::string> authorizations ABSL_GUARDED_BY(mu);  // every authorization header
  int calls ABSL_GUARDED_BY(mu) = 0;
  int stream_messages ABSL_GUARDED_BY(mu) = 0;  // what a forwarder sent on streams
};

void Record(Seen& seen, const grpc::ServerContext& context) {
  absl::MutexLock lock(&seen.mu);
  ++seen.calls;
  for (const auto& [key, value] : context.client_metadata()) {
    if (key == "authorization") seen.authorizations.emplace_back(value.data(), value.size());
  }
}

// A gRPC server that answers as a map's writer would, and better: it acknowledges a
// stream at once, with landmarks created, before it has read anything.
class SlamStranger final : public v1::SlamService::Service {
 public:
  explicit SlamStranger(Seen& seen) : seen_(seen) {}
  grpc::Status Stream(grpc::ServerContext* context,
                      grpc::ServerReaderWriter<v1::StreamResponse, v1::StreamRequest>* stream) override {
    Record(seen_, *context);
    v1::StreamResponse opened;
    opened.mutable_opened()->set_session_id(1);
    stream->Write(opened);
    for (uint64_t seq = 1; seq <= 3; ++seq) {
      v1::StreamResponse pose;
      pose.mutable_pose()->set_seq(seq);
      pose.mutable_pose()->mutable_landmark()->set_kind(v1::LandmarkEvent::KIND_CREATED);
      pose.mutable_pose()->mutable_landmark()->set_id(100 + seq);
      stream->Write(pose);
    }
    v1::StreamRequest request;
    while (stream->Read(&request)) {
      absl::MutexLock lock(&seen_.mu);
      ++seen_.stream_messages;
    }
    return grpc::Status::OK;
  }

 private:
  Seen& seen_;
};

class MapStranger final : public v1::MapService::Service {
 public:
  explicit MapStranger(Seen& seen) : seen_(seen) {}
  grpc::Status Localize(grpc::ServerContext* context, const v1::LocalizeRequest*,
                        v1::LocalizeResponse* response) override {
    Record(seen_, *context);
    response->set_status(v1::LocalizeResponse::STATUS_FOUND);
    response->set_landmark_id(7);
    return grpc::Status::OK;
  }

 private:
  Seen& seen_;
};

class Stranger {
 public:
  // Listens on `address` (retrying while the port is still held), or on a free port.
  explicit Stranger(const std::string& address = "127.0.0.1:0") : slam_(seen), maps_(seen) {
    for (int attempt = 0; attempt < 100 && port_ == 0; ++attempt) {
      grpc::ServerBuilder builder;
      builder.AddListeningPort(address, grpc::InsecureServerCredentials(), &port_);
      builder.RegisterService(&slam_);
      builder.RegisterService(&maps_);
      server_ = builder.BuildAndStart();
      if (port_ == 0) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  ~Stranger() {
    if (server_) server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1));
  }
  bool listening() const { return port_ != 0; }
  std::string address() const { return absl::StrCat("127.0.0.1:", port_); }

  Seen seen;

 private:
  SlamStranger slam_;
  MapStranger maps_;
  int port_ = 0;
  std::unique_ptr<grpc::Server> server_;
};

// A TCP relay on 127.0.0.1 whose connections reach `target` from 127.0.0.2: a client
// through it is another host to the server.
class OtherHostRelay {
 public:
  explicit OtherHostRelay(int target_port) : target_port_(target_port) {
    listener_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t length = sizeof(addr);
    if (bind(listener_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 || listen(listener_, 64) != 0 ||
        getsockname(listener_, reinterpret_cast<sockaddr*>(&addr), &length) != 0) {
      return;
    }
    port_ = ntohs(addr.sin_port);
    acceptor_ = std::thread([this] { Accept(); });
  }
  ~OtherHostRelay() {
    stop_ = true;
    shutdown(listener_, SHUT_RDWR);
    close(listener_);
    if (acceptor_.joinable()) acceptor_.join();
    for (std::thread& pump : pumps_) pump.join();
  }
  std::string address() const { return absl::StrCat("127.0.0.1:", port_); }

 private:
  void Accept() {
    for (;;) {
      const int client = accept(listener_, nullptr, nullptr);
      if (client < 0) return;
      const int upstream = socket(AF_INET, SOCK_STREAM, 0);
      sockaddr_in from{}, to{};
      from.sin_family = to.sin_family = AF_INET;
      inet_pton(AF_INET, "127.0.0.2", &from.sin_addr);
      to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      to.sin_port = htons(static_cast<uint16_t>(target_port_));
      if (bind(upstream, reinterpret_cast<sockaddr*>(&from), sizeof(from)) != 0 ||
          connect(upstream, reinterpret_cast<sockaddr*>(&to), sizeof(to)) != 0) {
        close(client);
        close(upstream);
        continue;
      }
      pumps_.emplace_back([this, client, upstream] { Pump(client, upstream); });
    }
  }
  void Pump(int a, int b) {
    char buffer[16384];
    pollfd fds[2] = {{a, POLLIN, 0}, {b, POLLIN, 0}};
    while (!stop_) {
      if (poll(fds, 2, 100) < 0) break;
      bool done = false;
      for (int i = 0; i < 2 && !done; ++i) {
        if ((fds[i].revents & (POLLIN | POLLHUP | POLLERR)) == 0) continue;
        const ssize_t n = read(fds[i].fd, buffer, sizeof(buffer));
        done = n <= 0 || write(fds[1 - i].fd, buffer, static_cast<size_t>(n)) != n;
      }
      if (done) break;
    }
    close(a);
    close(b);
  }

  const int target_port_;
  int listener_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread acceptor_;
  std::vector<std::thread> pumps_;  // only the acceptor adds, and it is joined first
};

int PortOf(const std::string& address) { return std::stoi(address.substr(address.rfind(':') + 1)); }

int ThreadsOf(pid_t pid) {
  std::ifstream status(absl::StrCat("/proc/", pid, "/status"));
  for (std::string line; std::getline(status, line);) {
    if (line.rfind("Threads:", 0) == 0) return std::stoi(line.substr(8));
  }
  return -1;
}

v1::OpenSession Open(const std::string& map, const std::string& client, bool mapping = true) {
  v1::OpenSession open;
  open.set_map(map);
  open.set_client_name(client);
  open.set_mode(mapping ? v1::OpenSession::MODE_MAPPING : v1::OpenSession::MODE_LOCALIZATION);
  return open;
}

class ClusterTest : public storage::testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (!ratslam::testing::RequirePostgres()) GTEST_SKIP() << "PostgreSQL is not installed";
    postgresql_ = storage::testing::NewPostgresDatabase();
    std::ofstream(Path("token")) << kToken << "\n";
  }

  // A server config on the test's database, with the cluster key and the token; `limits`
  // in text format.
  std::string Config(const std::string& name, uint32_t lease_ms, const std::string& limits = "") {
    const std::string path = Path(name + ".pbtxt");
    std::ofstream(path) << "cluster_key_file: \"" << testing::WriteClusterKey(Path("cluster.key"), kSecret) << "\"\n"
                        << "access_token_file: \"" << Path("token") << "\"\n"
                        << "limits { " << limits << " }\n"
                        << "store { checkpoint_every_frames: 10 postgresql { uri: \"" << postgresql_.uri()
                        << "\" writer_lease_ms: " << lease_ms << " } }\n";
    return path;
  }

  std::optional<ServerProcess> StartServer(const std::string& config, const std::string& name) {
    return ServerProcess::Start(Path(name + ".db"), Path(name + ".log"), {"--config", config});
  }

  std::unique_ptr<client::MapClient> Client(const std::string& address) {
    client::ClientOptions options;
    options.access_token = kToken;
    auto client = client::MapClient::Connect(address, options);
    EXPECT_THAT(client, IsOk());
    return client.ok() ? std::move(*client) : nullptr;
  }

  // Maps `frames` frames of the loop on `map` through `address` (creating it), closed.
  void Map(const std::string& address, const std::string& map, size_t frames) {
    auto client = Client(address);
    v1::OpenSession open = Open(map, "mapper");
    open.set_create_if_missing(true);
    auto session = client->OpenSession(open);
    ASSERT_THAT(session, IsOk());
    for (size_t i = 0; i < frames; ++i) ASSERT_TRUE((*session)->Send(WireFrame(i + 1, LoopFrames()[i])));
    (*session)->CloseSend();
    v1::PoseUpdate update;
    size_t replies = 0;
    while ((*session)->Receive(&update)) ++replies;
    EXPECT_THAT((*session)->Finish(), IsOk());
    EXPECT_EQ(replies, frames);
  }

  std::string WriterOf(const std::string& map) {
    auto store = storage::OpenPostgresMapStore(postgresql_, "", /*read_only=*/true);
    EXPECT_THAT(store, IsOk());
    if (!store.ok()) return "";
    absl::StatusOr<storage::MapInfo> info = (*store)->GetMap(map);
    return info.ok() ? info->writer_address : "";
  }

  // A mapping stream of `frames` frames through `address`: how many replies came, and how
  // it ended (its open's failure, or its status).
  std::pair<size_t, absl::Status> StreamThrough(const std::string& address, const std::string& map, size_t frames) {
    auto client = Client(address);
    auto session = client->OpenSession(Open(map, "robot"));
    if (!session.ok()) return {0, session.status()};
    for (size_t i = 0; i < frames; ++i) (*session)->Send(WireFrame(i + 1, LoopFrames()[i]));
    (*session)->CloseSend();
    v1::PoseUpdate update;
    size_t replies = 0;
    while ((*session)->Receive(&update)) ++replies;
    return {replies + 1, (*session)->Finish()};  // the open was a reply too
  }

  v1::PostgresqlOptions postgresql_;
};

// What a stranger at a writer's address was sent: no token, and not one stream message.
void ExpectLearnedNothing(Seen& seen) {
  absl::MutexLock lock(&seen.mu);
  EXPECT_THAT(seen.authorizations, ::testing::IsEmpty()) << "a client's token reached a stranger";
  EXPECT_EQ(seen.stream_messages, 0) << "a stream's open or frames reached a stranger";
}

TEST_F(ClusterTest, AStrangerOnADeadWritersPortLearnsNoTokenAndAcknowledgesNothing) {
  const std::string config = Config("cluster", /*lease_ms=*/30000);
  std::optional<ServerProcess> a = StartServer(config, "a");
  std::optional<ServerProcess> b = StartServer(config, "b");
  ASSERT_TRUE(a && b);
  ASSERT_NO_FATAL_FAILURE(Map(a->address(), "loop", 20));
  ASSERT_EQ(WriterOf("loop"), a->address());
  a->Kill();  // its lease stands for 30 s: the database still names its address
  Stranger stranger(a->address());
  ASSERT_TRUE(stranger.listening());

  const auto [replies, ended] = StreamThrough(b->address(), "loop", 20);
  EXPECT_EQ(replies, 0u) << "a stranger's acknowledgements were relayed to the robot";
  EXPECT_THAT(ended, StatusIs(absl::StatusCode::kUnavailable, HasSubstr("did not prove")));
  auto client = Client(b->address());
  EXPECT_THAT(client->Localize("loop", WireFrame(1, LoopFrames()[0]).image()),
              StatusIs(absl::StatusCode::kUnavailable, HasSubstr("did not prove")));
  EXPECT_THAT(client->WatchMap("loop"), StatusIs(absl::StatusCode::kUnavailable, HasSubstr("did not prove")));
  ExpectLearnedNothing(stranger.seen);
  {
    absl::MutexLock lock(&stranger.seen.mu);
    EXPECT_GE(stranger.seen.calls, 1) << "the forwarder never called the address: the test proves nothing";
  }
  // Nothing the stranger claimed was written: the robot's session never opened.
  auto store = storage::OpenPostgresMapStore(postgresql_, "", /*read_only=*/true);
  ASSERT_THAT(store, IsOk());
  auto sessions = (*store)->ListSessions("loop");
  ASSERT_THAT(sessions, IsOk());
  for (const storage::SessionInfo& session : *sessions) EXPECT_NE(session.client_name, "robot");
}

TEST_F(ClusterTest, AForgedReplicasRowLearnsNoTokenAndNoFrame) {
  const std::string config = Config("cluster", /*lease_ms=*/10000);
  std::optional<ServerProcess> b = StartServer(config, "b");
  ASSERT_TRUE(b);
  ASSERT_NO_FATAL_FAILURE(Map(b->address(), "first", 10));
  Stranger stranger;
  ASSERT_TRUE(stranger.listening());
  // A row any local user of a trust-auth PostgreSQL may write: a live, idle server.
  auto conn = storage::pg::Connection::Open(postgresql_.uri(), {});
  ASSERT_THAT(conn, IsOk());
  ASSERT_THAT((*conn)->Exec(absl::StrCat("INSERT INTO replicas (name, expires_at, address) VALUES ('forged', now() + "
                                         "interval '1 hour', '",
                                         stranger.address(), "')")),
              IsOk());

  // The next new map is placed on the idle "server": its stream goes nowhere.
  auto client = Client(b->address());
  v1::OpenSession open = Open("second", "robot");
  open.set_create_if_missing(true);
  auto session = client->OpenSession(open);
  EXPECT_THAT(session, StatusIs(absl::StatusCode::kUnavailable, HasSubstr("did not prove")));
  ExpectLearnedNothing(stranger.seen);
  absl::MutexLock lock(&stranger.seen.mu);
  EXPECT_GE(stranger.seen.calls, 1) << "the map was not placed on the forged row: the test proves nothing";
}

// Forwarded streams are gRPC reactors: a hundred of them, open at once and answered by a
// live writer, cost the forwarder no thread each. (Before they were, each took one or two.)
TEST_F(ClusterTest, AHundredForwardedStreamsCostTheForwarderNoThreadEach) {
  const std::string limits = "max_sessions: 128 max_sessions_per_host: 128";
  std::optional<ServerProcess> a = StartServer(Config("a", 20000, limits), "a");
  std::optional<ServerProcess> b = StartServer(Config("b", 20000, limits), "b");
  ASSERT_TRUE(a && b);
  ASSERT_NO_FATAL_FAILURE(Map(a->address(), "loop", 10));
  ASSERT_EQ(WriterOf("loop"), a->address());
  const int threads_before = ThreadsOf(b->pid());

  constexpr int kStreams = 100;
  auto slam = v1::SlamService::NewStub(grpc::CreateChannel(b->address(), grpc::InsecureChannelCredentials()));
  std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
  std::vector<std::unique_ptr<grpc::ClientReaderWriter<v1::StreamRequest, v1::StreamResponse>>> streams;
  for (int i = 0; i < kStreams; ++i) {
    contexts.push_back(std::make_unique<grpc::ClientContext>());
    contexts.back()->AddMetadata("authorization", absl::StrCat("Bearer ", kToken));
    streams.push_back(slam->Stream(contexts.back().get()));
    v1::StreamRequest request;
    *request.mutable_open() = Open("loop", absl::StrCat("viewer-", i), /*mapping=*/false);
    ASSERT_TRUE(streams.back()->Write(request));
    request.Clear();
    *request.mutable_frame() = WireFrame(1, LoopFrames()[0]);
    ASSERT_TRUE(streams.back()->Write(request));
  }
  // Every stream answered through B: its open, then its frame's pose.
  int answered = 0;
  for (auto& stream : streams) {
    v1::StreamResponse response;
    if (stream->Read(&response) && response.has_opened() && stream->Read(&response) && response.has_pose()) {
      ++answered;
    }
  }
  const int threads_open = ThreadsOf(b->pid());
  for (auto& stream : streams) {
    stream->WritesDone();
    EXPECT_TRUE(stream->Finish().ok());
  }
  int threads_after = ThreadsOf(b->pid());
  for (int i = 0; i < 100 && threads_after > threads_before + 4; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    threads_after = ThreadsOf(b->pid());
  }
  std::printf("forwarder threads: %d before, %d with %d forwarded streams open (%d answered), %d after they ended\n",
              threads_before, threads_open, kStreams, answered, threads_after);
  EXPECT_EQ(answered, kStreams);
  EXPECT_LE(threads_open, threads_before + 8) << "a forwarded stream holds a thread";
  EXPECT_LE(threads_after, threads_before + 4);
}

// A forwarder told to stop while its forwarded calls hang on a stopped writer ends them
// (they report to its state, which goes at exit) and exits promptly and cleanly.
TEST_F(ClusterTest, AForwarderStopsCleanlyWhileItsForwardedCallsHang) {
  std::optional<ServerProcess> a = StartServer(Config("a", 20000), "a");
  std::optional<ServerProcess> b = StartServer(Config("b", 20000, "drain_timeout_s: 1"), "b");
  ASSERT_TRUE(a && b);
  ASSERT_NO_FATAL_FAILURE(Map(a->address(), "loop", 10));
  ASSERT_EQ(WriterOf("loop"), a->address());
  kill(a->pid(), SIGSTOP);

  auto channel = grpc::CreateChannel(b->address(), grpc::InsecureChannelCredentials());
  auto slam = v1::SlamService::NewStub(channel);
  auto maps = v1::MapService::NewStub(channel);
  grpc::ClientContext stream_context, watch_context;
  for (grpc::ClientContext* context : {&stream_context, &watch_context}) {
    context->AddMetadata("authorization", absl::StrCat("Bearer ", kToken));
  }
  auto stream = slam->Stream(&stream_context);
  v1::StreamRequest request;
  *request.mutable_open() = Open("loop", "held", /*mapping=*/false);
  ASSERT_TRUE(stream->Write(request));
  v1::WatchMapRequest watch;
  watch.set_map("loop");
  auto watcher = maps->WatchMap(&watch_context, watch);
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // both forwarded, both held

  const auto asked = std::chrono::steady_clock::now();
  const int exit_status = b->Stop();
  const double stop_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - asked).count();
  kill(a->pid(), SIGCONT);
  std::printf("the forwarder stopped %.2f s after SIGTERM with a forwarded stream and watch held\n", stop_s);
  EXPECT_EQ(exit_status, 0);
  EXPECT_LT(stop_s, 8.0) << "drain (1 s), the listener's shutdown (2 s), the late calls (2 s)";
  std::ifstream log(Path("b.log"));
  const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_THAT(text, Not(HasSubstr("forwarded calls did not end"))) << text;
  stream_context.TryCancel();
  watch_context.TryCancel();
  (void)stream->Finish();
  (void)watcher->Finish();
}

TEST_F(ClusterTest, AStoppedWriterCostsTheForwarderNothingOnceItsClientsCancel) {
  std::optional<ServerProcess> a = StartServer(Config("a", 20000), "a");
  std::optional<ServerProcess> b = StartServer(Config("b", 20000, "max_sessions: 16 forwarded_call_timeout_s: 3"), "b");
  ASSERT_TRUE(a && b);
  ASSERT_NO_FATAL_FAILURE(Map(a->address(), "loop", 10));
  ASSERT_NO_FATAL_FAILURE(Map(b->address(), "own", 10));
  ASSERT_EQ(WriterOf("loop"), a->address());
  ASSERT_EQ(WriterOf("own"), b->address());
  const int threads_before = ThreadsOf(b->pid());
  const uint64_t rss_before = b->ResidentBytes();
  kill(a->pid(), SIGSTOP);

  // 8 Localize and 16 streams (B's every session) on the stopped writer's map, through B,
  // each cancelled by its client after a second; the streams half-closed first.
  auto channel = grpc::CreateChannel(b->address(), grpc::InsecureChannelCredentials());
  auto maps = v1::MapService::NewStub(channel);
  auto slam = v1::SlamService::NewStub(channel);
  std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
  std::vector<std::unique_ptr<grpc::ClientReaderWriter<v1::StreamRequest, v1::StreamResponse>>> streams;
  std::atomic<int> localize_ended{0};
  v1::LocalizeRequest localize;
  localize.set_map("loop");
  *localize.mutable_image() = WireFrame(1, LoopFrames()[0]).image();
  std::vector<v1::LocalizeResponse> responses(8);
  for (int i = 0; i < 8; ++i) {
    contexts.push_back(std::make_unique<grpc::ClientContext>());
    contexts.back()->AddMetadata("authorization", absl::StrCat("Bearer ", kToken));
    maps->async()->Localize(contexts.back().get(), &localize, &responses[i],
                            [&localize_ended](grpc::Status) { ++localize_ended; });
  }
  for (int i = 0; i < 16; ++i) {
    contexts.push_back(std::make_unique<grpc::ClientContext>());
    contexts.back()->AddMetadata("authorization", absl::StrCat("Bearer ", kToken));
    streams.push_back(slam->Stream(contexts.back().get()));
    v1::StreamRequest request;
    *request.mutable_open() = Open("loop", absl::StrCat("stuck-", i));
    streams.back()->Write(request);
    request.Clear();
    *request.mutable_frame() = WireFrame(1, LoopFrames()[0]);
    streams.back()->Write(request);
    streams.back()->WritesDone();
  }
  std::this_thread::sleep_for(std::chrono::seconds(1));
  const int threads_held = ThreadsOf(b->pid());  // forwarded calls are reactors: no thread each
  const uint64_t rss_held = b->ResidentBytes();
  for (auto& context : contexts) context->TryCancel();
  for (auto& stream : streams) (void)stream->Finish();

  // Within a second of the cancels, B serves its own map again: a session and Localize.
  const auto cancelled = std::chrono::steady_clock::now();
  absl::Status served = absl::UnknownError("not tried");
  while (std::chrono::steady_clock::now() < cancelled + std::chrono::seconds(5)) {
    const auto [replies, ended] = StreamThrough(b->address(), "own", 3);
    served = ended;
    if (served.ok() && replies == 4) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  const double freed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - cancelled).count();
  EXPECT_THAT(served, IsOk()) << "the stopped writer's calls still hold the forwarder's sessions";
  EXPECT_LT(freed_s, 1.0) << "the forwarder's sessions were freed only " << freed_s << " s after the cancels";
  EXPECT_THAT(Client(b->address())->Localize("own", WireFrame(1, LoopFrames()[0]).image()), IsOk());
  const auto waited = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (localize_ended < 8 && std::chrono::steady_clock::now() < waited) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(localize_ended, 8);
  int threads_after = ThreadsOf(b->pid());
  for (int i = 0; i < 100 && threads_after > threads_before + 4; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    threads_after = ThreadsOf(b->pid());
  }
  std::printf(
      "forwarder threads: %d before, %d with 24 calls held by the stopped writer, %d after their cancels; RSS %.1f "
      "MiB before, %.1f MiB with the calls held; sessions free %.3f s after the cancels\n",
      threads_before, threads_held, threads_after, rss_before / 1048576.0, rss_held / 1048576.0, freed_s);
  EXPECT_LE(threads_held, threads_before + 8) << "a forwarded call holds a thread";
  EXPECT_LE(threads_after, threads_before + 4) << "threads of cancelled forwarded calls are still held";

  // A client that sets no deadline gets the forwarder's (forwarded_call_timeout_s: 3).
  // Unless the forwarding channel's pings (10 s, answered within 5) found the stopped
  // writer first: then the call fails at once, UNAVAILABLE, which bounds it as well. Which
  // comes first depends on where the ping cycle stood at SIGSTOP, and on how slowly the
  // test runs (a sanitizer).
  const auto asked = std::chrono::steady_clock::now();
  const absl::StatusOr<v1::LocalizeResponse> unbounded =
      Client(b->address())->Localize("loop", WireFrame(1, LoopFrames()[0]).image());
  const double waited_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - asked).count();
  if (absl::IsUnavailable(unbounded.status())) {
    std::printf("the forwarding channel's pings found the stopped writer first: %s\n",
                std::string(unbounded.status().message()).c_str());
  } else {
    EXPECT_THAT(unbounded, StatusIs(absl::StatusCode::kDeadlineExceeded));
    EXPECT_GT(waited_s, 2.5);
  }
  EXPECT_LT(waited_s, 6.0) << "a forwarded call without a deadline waited on the stopped writer";
  kill(a->pid(), SIGCONT);
}

// Clients that never give up: the forwarding channel's pings find the stopped writer, and
// the forwarded stream ends UNAVAILABLE with its sessions given back, rather than waiting
// for SIGCONT.
TEST_F(ClusterTest, AStoppedWritersForwardedStreamsEndWhenItsPingsGoUnanswered) {
  std::optional<ServerProcess> a = StartServer(Config("a", 60000), "a");
  std::optional<ServerProcess> b = StartServer(Config("b", 60000), "b");
  ASSERT_TRUE(a && b);
  ASSERT_NO_FATAL_FAILURE(Map(a->address(), "loop", 10));
  auto client = Client(b->address());
  auto session = client->OpenSession(Open("loop", "patient"));
  ASSERT_THAT(session, IsOk());
  ASSERT_TRUE((*session)->Send(WireFrame(1, LoopFrames()[0])));
  v1::PoseUpdate update;
  ASSERT_TRUE((*session)->Receive(&update));
  kill(a->pid(), SIGSTOP);
  const auto stopped = std::chrono::steady_clock::now();
  (*session)->Send(WireFrame(2, LoopFrames()[1]));
  while ((*session)->Receive(&update)) {
  }
  const absl::Status ended = (*session)->Finish();
  const double after_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - stopped).count();
  kill(a->pid(), SIGCONT);
  EXPECT_THAT(ended, StatusIs(absl::StatusCode::kUnavailable));
  EXPECT_LT(after_s, 25.0) << "the stream waited " << after_s << " s on a writer that answered nothing";
  std::printf("a forwarded stream ended %.1f s after its writer stopped: %s\n", after_s, ended.ToString().c_str());
}

TEST_F(ClusterTest, OneClientCannotPassItsPerHostLimitThroughAForwarder) {
  const std::string config = Config("cluster", 10000, "max_sessions_per_host: 2");
  std::optional<ServerProcess> a = StartServer(config, "a");
  std::optional<ServerProcess> b = StartServer(config, "b");
  ASSERT_TRUE(a && b);
  ASSERT_NO_FATAL_FAILURE(Map(a->address(), "loop", 10));
  OtherHostRelay to_a(PortOf(a->address())), to_b(PortOf(b->address()));

  // The other host's two sessions, straight to the writer, held open.
  auto direct = Client(to_a.address());
  auto first = direct->OpenSession(Open("loop", "x1", /*mapping=*/false));
  auto second = direct->OpenSession(Open("loop", "x2", /*mapping=*/false));
  ASSERT_THAT(first, IsOk());
  ASSERT_THAT(second, IsOk());
  // A third through the forwarder counts against the same host at the writer.
  auto through = Client(to_b.address());
  EXPECT_THAT(through->OpenSession(Open("loop", "x3", /*mapping=*/false)),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("ipv4:127.0.0.2 has its limit of 2")));
  // And the forwarder's own address is no client's: a client of this host goes through.
  auto local = Client(b->address());
  auto mine = local->OpenSession(Open("loop", "y1", /*mapping=*/false));
  EXPECT_THAT(mine, IsOk());
  for (auto* session : {&first, &second, &mine}) {
    if (session->ok()) {
      (**session)->CloseSend();
      (void)(**session)->Finish();
    }
  }
}

TEST_F(ClusterTest, AForgedMarkOrSignatureChangesNothing) {
  const std::string config = Config("cluster", 10000);
  std::optional<ServerProcess> a = StartServer(config, "a");
  std::optional<ServerProcess> b = StartServer(config, "b");
  ASSERT_TRUE(a && b);
  ASSERT_NO_FATAL_FAILURE(Map(b->address(), "mine", 10));  // b is the busier one now

  auto call = [](const std::string& address, const std::vector<std::pair<std::string, std::string>>& metadata) {
    auto stub = v1::MapService::NewStub(grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
    grpc::ClientContext context;
    for (const auto& [key, value] : metadata) context.AddMetadata(key, value);
    v1::GetMapStatsRequest request;
    request.set_map("mine");
    v1::MapStats stats;
    const grpc::Status status = stub->GetMapStats(&context, request, &stats);
    return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
  };
  // Marks with no token: none stands in for one.
  EXPECT_THAT(call(a->address(), {{"ratslam-forwarded", "1"}}), StatusIs(absl::StatusCode::kUnauthenticated));
  EXPECT_THAT(call(a->address(), {{kPeerCallMetadata, "v1:1:00:w:aG9zdA:00"}}),
              StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("signature does not hold")));
  const ClusterKey key(kSecret), wrong(std::string(kSecret) + "0");
  const std::string policy = key.TokenPolicy(AccessTokens{kToken, ""});
  EXPECT_THAT(
      call(a->address(), {{kPeerCallMetadata, wrong.SignCall(a->address(), Access::kWrite, "h", policy).value}}),
      StatusIs(absl::StatusCode::kUnauthenticated));
  // A server without the same tokens vouches for nobody (one without tokens would vouch
  // for anyone).
  EXPECT_THAT(
      call(a->address(), {{kPeerCallMetadata,
                           key.SignCall(a->address(), Access::kWrite, "h", key.TokenPolicy(AccessTokens{})).value}}),
      StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("access tokens differ")));
  // A signature for one server is nothing at another, and is taken once.
  EXPECT_THAT(call(a->address(), {{kPeerCallMetadata, key.SignCall(b->address(), Access::kWrite, "h", policy).value}}),
              StatusIs(absl::StatusCode::kUnauthenticated));
  const std::string signed_for_a = key.SignCall(a->address(), Access::kRead, "h", policy).value;
  EXPECT_THAT(call(a->address(), {{kPeerCallMetadata, signed_for_a}}), IsOk()) << "a good signature was refused";
  EXPECT_THAT(call(a->address(), {{kPeerCallMetadata, signed_for_a}}),
              StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("used before")));

  // The old mark with a token does not keep a new map from being placed on the idler a.
  auto stub = v1::SlamService::NewStub(grpc::CreateChannel(b->address(), grpc::InsecureChannelCredentials()));
  grpc::ClientContext context;
  context.AddMetadata("authorization", absl::StrCat("Bearer ", kToken));
  context.AddMetadata("ratslam-forwarded", "1");
  context.AddMetadata(kPeerCallMetadata, "v1:1:00:w:aG9zdA:00");
  auto stream = stub->Stream(&context);
  v1::StreamRequest request;
  *request.mutable_open() = Open("placed", "robot");
  request.mutable_open()->set_create_if_missing(true);
  ASSERT_TRUE(stream->Write(request));
  v1::StreamResponse response;
  ASSERT_TRUE(stream->Read(&response)) << stream->Finish().error_message();
  EXPECT_TRUE(response.has_opened());
  EXPECT_EQ(WriterOf("placed"), a->address()) << "a forged mark kept the new map on the server it reached";
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

}  // namespace
}  // namespace ratslam::server
