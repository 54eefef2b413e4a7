// The viewer's HTTP listener against clients that mean harm, each written as a raw socket
// (docs/reliability.md, "The web viewer's HTTP side"). Every case here broke a promise of
// the gateway before it was written on Boost.Beast: httplib read headers and chunked bodies
// without end, held a worker thread per slow client, and shared its port with a second
// server.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/asio/write.hpp>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "common/frame_memory.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "tests/server/raw_connection.h"
#include "tests/server/server_process.h"
#include "tests/storage/store_test_util.h"

namespace ratslam::server {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;
using ::testing::StartsWith;
using Clock = std::chrono::steady_clock;
using testing::Get;
using testing::RawConnection;

class HttpGatewayTest : public storage::testing::TempDirTest {
 protected:
  // The server program with the viewer on a port of its own, a token, and `config` (text
  // format) added to its config file.
  void StartServer(const std::string& config = "", rlim_t nofile = 0) {
    std::ofstream(Path("token")) << kToken << "\n";
    std::ofstream(Path("server.pbtxt")) << "http_listen: \"127.0.0.1:0\"\naccess_token_file: \"" << Path("token")
                                        << "\"\n"
                                        << config;
    server_ =
        testing::ServerProcess::Start(Path("maps.db"), Path("server.log"), {"--config", Path("server.pbtxt")}, nofile);
    ASSERT_TRUE(server_.has_value()) << Log();
    const std::string log = Log();
    const size_t at = log.find("://127.0.0.1:", log.find("viewer on "));
    ASSERT_NE(at, std::string::npos) << log;
    http_port_ = std::stoi(log.substr(at + std::strlen("://127.0.0.1:")));
  }
  void TearDown() override {
    if (server_) {
      EXPECT_EQ(server_->Stop(), 0) << Log();
    }
    storage::testing::TempDirTest::TearDown();
  }
  std::string Log() const { return storage::testing::FileBytes(Path("server.log")); }

  // An authorised request as a browser makes it: its whole answer.
  std::string Authorised(const std::string& path, std::chrono::milliseconds wait = std::chrono::seconds(5)) {
    RawConnection connection(http_port_);
    if (!connection.ok() || !connection.Send(Get(path, kToken))) return "";
    return connection.Receive(wait, "\r\n\r\n");
  }
  double ResidentMiB() const { return static_cast<double>(server_->ResidentBytes()) / (1 << 20); }

  std::unique_ptr<v1::MapService::Stub> MapStub() {
    return v1::MapService::NewStub(grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials()));
  }
  void CreateMap(const std::string& name) {
    grpc::ClientContext context;
    context.AddMetadata("authorization", absl::StrCat("Bearer ", kToken));
    v1::CreateMapRequest request;
    request.set_map(name);
    v1::MapInfo info;
    ASSERT_TRUE(MapStub()->CreateMap(&context, request, &info).ok());
  }

  static constexpr char kToken[] = "s3cret-token";
  std::optional<testing::ServerProcess> server_;
  int http_port_ = 0;
};

// One request with endless 8 KB header lines took the server from 67 to 672 MiB before it
// answered 401, and the memory stayed. Now headers stop at HttpGateway::kMaxHeaderBytes:
// sixteen such clients, before any token is checked, get 431 and cost no more than their
// read buffers.
TEST_F(HttpGatewayTest, HeadersWithoutEndAreCutAtTheirLimit) {
  StartServer();
  ASSERT_THAT(Authorised("/api/maps"), StartsWith("HTTP/1.1 200"));
  const double before = ResidentMiB();
  constexpr int kClients = 16;
  constexpr size_t kAttemptMiB = 64;
  std::atomic<size_t> sent_total{0};
  std::atomic<int> answered_431{0};
  std::vector<std::thread> clients;
  for (int c = 0; c < kClients; ++c) {
    clients.emplace_back([&] {
      RawConnection connection(http_port_);
      if (!connection.ok() || !connection.Send("GET /api/maps HTTP/1.1\r\nHost: 127.0.0.1\r\n")) return;
      const std::string line = absl::StrCat("X-Filler: ", std::string(8 << 10, 'a'), "\r\n");
      size_t sent = 0;
      while (sent < (kAttemptMiB << 20) && connection.Send(line)) sent += line.size();
      sent_total += sent;
      if (absl::StartsWith(connection.Receive(std::chrono::seconds(5), "\r\n\r\n"), "HTTP/1.1 431")) ++answered_431;
    });
  }
  for (std::thread& t : clients) t.join();
  const double after = ResidentMiB();
  std::printf("endless headers: %d clients sent %.1f MiB of %zu MiB tried; server RSS %.1f -> %.1f MiB\n", kClients,
              static_cast<double>(sent_total) / (1 << 20), kClients * kAttemptMiB, before, after);
  EXPECT_EQ(answered_431, kClients);
  // Each sends what the socket buffers take before the server closes: a few MiB, not 64.
  EXPECT_LT(sent_total, kClients * (kAttemptMiB << 20) / 4);
  if (KeepFrameMemory()) {
    EXPECT_LT(after - before, 32.0) << "headers are held in memory";
  }
  EXPECT_THAT(Authorised("/api/maps"), StartsWith("HTTP/1.1 200"));
}

// The header limit's edges: 30 KiB of headers are served, 33 KiB are not, nor are 200
// tiny fields (parsed fields cost many times their bytes, and are not kept).
TEST_F(HttpGatewayTest, TheHeaderLimitIsWhereItSays) {
  StartServer();
  const auto with = [&](const std::string& headers) {
    RawConnection connection(http_port_);
    connection.Send(absl::StrCat("GET /api/maps HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer ", kToken, "\r\n",
                                 headers, "\r\n"));
    return connection.ReadAnswer(std::chrono::seconds(5));
  };
  EXPECT_THAT(with(absl::StrCat("X-Big: ", std::string(30 << 10, 'a'), "\r\n")), StartsWith("HTTP/1.1 200"));
  EXPECT_THAT(with(absl::StrCat("X-Big: ", std::string(33 << 10, 'a'), "\r\n")), StartsWith("HTTP/1.1 431"));
  std::string fields;
  for (int i = 0; i < 200; ++i) absl::StrAppend(&fields, "a", i, ":\r\n");
  EXPECT_THAT(with(fields), StartsWith("HTTP/1.1 431"));
}

// Two chunked POST bodies of 200 MiB took the server from 65 to 588 MiB, every byte read
// before a 404. A request's body is never read now: a POST is answered 405, a GET with a
// body 413, at once.
TEST_F(HttpGatewayTest, BodiesAreRefusedUnread) {
  StartServer();
  const double before = ResidentMiB();
  std::vector<std::thread> clients;
  std::atomic<size_t> sent_total{0};
  std::atomic<int> refused{0};
  for (int c = 0; c < 2; ++c) {
    clients.emplace_back([&] {
      RawConnection connection(http_port_);
      if (!connection.Send("POST /api/maps HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n")) {
        return;
      }
      const std::string chunk = absl::StrCat("100000\r\n", std::string(1 << 20, 'b'), "\r\n");
      size_t sent = 0;
      while (sent < (size_t{200} << 20) && connection.Send(chunk)) sent += chunk.size();
      sent_total += sent;
      if (absl::StartsWith(connection.Receive(std::chrono::seconds(5), "\r\n\r\n"), "HTTP/1.1 405")) ++refused;
    });
  }
  for (std::thread& t : clients) t.join();
  const double after = ResidentMiB();
  std::printf("chunked bodies: 2 clients sent %.1f MiB of 400 MiB tried; server RSS %.1f -> %.1f MiB\n",
              static_cast<double>(sent_total) / (1 << 20), before, after);
  EXPECT_EQ(refused, 2);
  EXPECT_LT(sent_total, size_t{100} << 20);
  if (KeepFrameMemory()) {
    EXPECT_LT(after - before, 16.0) << "bodies are held in memory";
  }

  RawConnection large(http_port_);
  ASSERT_TRUE(large.Send("GET /api/maps HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 1000000000\r\n\r\n"));
  EXPECT_THAT(large.Receive(std::chrono::seconds(5), "\r\n\r\n"), StartsWith("HTTP/1.1 413"));
  RawConnection chunked(http_port_);
  ASSERT_TRUE(chunked.Send("GET /api/maps HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n"));
  EXPECT_THAT(chunked.Receive(std::chrono::seconds(5), "\r\n\r\n"), StartsWith("HTTP/1.1 413"));
  RawConnection garbage(http_port_);
  ASSERT_TRUE(garbage.Send("\x16\x03\x01 not http at all\r\n\r\n"));
  EXPECT_THAT(garbage.Receive(std::chrono::seconds(5), "\r\n\r\n"), StartsWith("HTTP/1.1 400"));
}

// 80 connections sending a byte every 4 s held every worker of httplib's pool, and every
// authorised request timed out meanwhile. Now a slow client holds a connection, not a
// thread, one host holds at most limits.max_http_connections_per_host of them (the rest
// are refused 503 at once), and a request must be whole within
// limits.http_request_timeout_s however it trickles.
TEST_F(HttpGatewayTest, SlowClientsHoldNoWorkerAndAreCutAtTheRequestDeadline) {
  StartServer("limits { http_request_timeout_s: 4 max_http_connections_per_host: 32 }\n");
  std::vector<RawConnection> slow;
  for (int i = 0; i < 80; ++i) {
    slow.emplace_back(http_port_, "127.0.0.2");
    ASSERT_TRUE(slow.back().ok());
    slow.back().Send("GET /api/maps HTTP/1.1\r\n");
  }
  std::atomic<bool> trickling{true};
  std::vector<bool> refused(slow.size(), false);
  // Every connection gets many looks within a second: a loaded machine answers late.
  for (const auto until = Clock::now() + std::chrono::seconds(1); Clock::now() < until;) {
    for (size_t i = 0; i < slow.size(); ++i) {
      if (!refused[i]) {
        refused[i] = absl::StartsWith(slow[i].Receive(std::chrono::milliseconds(1), "\r\n\r\n"), "HTTP/1.1 503");
      }
    }
  }
  EXPECT_EQ(std::count(refused.begin(), refused.end(), true), 80 - 32);
  std::thread trickle([&] {
    const auto end = Clock::now() + std::chrono::seconds(8);
    while (trickling && Clock::now() < end) {
      for (size_t i = 0; i < slow.size(); ++i) {
        if (!refused[i]) slow[i].Send("X");
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
    }
  });
  // Meanwhile a browser on another host is answered.
  double worst_ms = 0;
  for (int i = 0; i < 5; ++i) {
    const auto start = Clock::now();
    EXPECT_THAT(Authorised("/api/maps"), StartsWith("HTTP/1.1 200")) << i;
    worst_ms = std::max(worst_ms, std::chrono::duration<double, std::milli>(Clock::now() - start).count());
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  // The trickling ones are cut at their deadline.
  int cut = 0;
  for (size_t i = 0; i < slow.size(); ++i) {
    if (!refused[i] && slow[i].ClosedWithin(std::chrono::seconds(6))) ++cut;
  }
  trickling = false;
  trickle.join();
  std::printf(
      "slow clients: 48 of 80 refused at once, %d of 32 cut at the deadline; an authorised GET meanwhile "
      "took at most %.1f ms\n",
      cut, worst_ms);
  EXPECT_EQ(cut, 32);
}

// Idle connections to the viewer took every descriptor under `nofile` 1024 and new gRPC
// channels failed. The viewer now takes at most a quarter of the descriptors (here 64 of
// 256); what comes beyond is closed at once, and gRPC goes on answering.
TEST_F(HttpGatewayTest, IdleConnectionsLeaveDescriptorsForGrpc) {
  if (!KeepFrameMemory()) GTEST_SKIP() << "a sanitizer's runtime needs more descriptors than this test leaves";
  StartServer("limits { http_request_timeout_s: 3 }\n", /*nofile=*/256);
  EXPECT_THAT(Log(), HasSubstr("the viewer takes at most 64 connections"));
  std::vector<RawConnection> idle;
  for (int host = 2; host < 22; ++host) {
    for (int i = 0; i < 20; ++i) {
      idle.emplace_back(http_port_, absl::StrCat("127.0.0.", host));
      ASSERT_TRUE(idle.back().ok()) << host << " " << i;
    }
  }
  int answered = 0;
  for (int i = 0; i < 5; ++i) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(2));
    context.AddMetadata("authorization", absl::StrCat("Bearer ", kToken));
    v1::ListMapsResponse maps;
    if (MapStub()->ListMaps(&context, {}, &maps).ok()) ++answered;
  }
  EXPECT_EQ(answered, 5) << Log();
  // Those refused are closed at once; each gets many looks within 1.5 s, well before the
  // request deadline (3 s) closes the rest.
  std::vector<bool> gone(idle.size(), false);
  for (const auto until = Clock::now() + std::chrono::milliseconds(1500); Clock::now() < until;) {
    for (size_t i = 0; i < idle.size(); ++i) {
      if (!gone[i]) gone[i] = idle[i].ClosedWithin(std::chrono::milliseconds(1));
    }
  }
  const int closed = static_cast<int>(std::count(gone.begin(), gone.end(), true));
  std::printf("idle connections: 400 opened, %d closed at once; gRPC answered %d of 5\n", closed, answered);
  EXPECT_GE(closed, 400 - 64);
  // Those kept are cut at the request deadline, and the viewer answers again.
  for (RawConnection& connection : idle) EXPECT_TRUE(connection.ClosedWithin(std::chrono::seconds(5)));
  EXPECT_THAT(Authorised("/api/maps"), StartsWith("HTTP/1.1 200"));
}

// 64 closed event streams kept their watch places until the next keep-alive 15 s later,
// and read-only browsers could take every place from gRPC watchers. Now a closed stream
// gives its place back at once, one host holds at most limits.max_watchers_per_host, and
// the viewer at most half of limits.max_watchers.
TEST_F(HttpGatewayTest, EventStreamsKeepToTheirShareAndGiveItBackAtOnce) {
  StartServer("limits { max_watchers: 8 max_watchers_per_host: 3 }\n");
  CreateMap("m");
  auto watch = [&](const std::string& host) {
    RawConnection connection(http_port_, host);
    connection.Send(Get("/api/maps/m/watch", kToken));
    const std::string got = connection.ReadAnswer(std::chrono::seconds(5));
    return std::pair(std::move(connection), got);
  };
  std::vector<RawConnection> streams;
  for (int i = 0; i < 3; ++i) {
    auto [connection, got] = watch("127.0.0.2");
    EXPECT_THAT(got, HasSubstr("text/event-stream")) << i << got;
    streams.push_back(std::move(connection));
  }
  EXPECT_THAT(watch("127.0.0.2").second, AllOf(StartsWith("HTTP/1.1 429"), HasSubstr("max_watchers_per_host")));
  {
    auto [connection, got] = watch("127.0.0.3");
    EXPECT_THAT(got, HasSubstr("text/event-stream")) << got;
    streams.push_back(std::move(connection));
  }
  EXPECT_THAT(watch("127.0.0.4").second, AllOf(StartsWith("HTTP/1.1 429"), HasSubstr("half of limits.max_watchers")));

  // gRPC's watchers still have their half: this host's share of it.
  std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
  std::vector<std::unique_ptr<grpc::ClientReader<v1::MapEvent>>> readers;
  auto stub = MapStub();
  auto grpc_watch = [&] {
    contexts.push_back(std::make_unique<grpc::ClientContext>());
    contexts.back()->AddMetadata("authorization", absl::StrCat("Bearer ", kToken));
    v1::WatchMapRequest request;
    request.set_map("m");
    readers.push_back(stub->WatchMap(contexts.back().get(), request));
    v1::MapEvent event;
    return readers.back()->Read(&event);
  };
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(grpc_watch()) << i;
  EXPECT_FALSE(grpc_watch());
  EXPECT_THAT(readers.back()->Finish().error_message(), HasSubstr("max_watchers_per_host"));
  readers.pop_back();
  contexts.pop_back();

  // The browsers close: their places are free again at once.
  const auto closed = Clock::now();
  streams.clear();
  int reopened = 0;
  while (reopened < 3 && Clock::now() - closed < std::chrono::seconds(2)) {
    auto [connection, got] = watch("127.0.0.2");
    if (absl::StrContains(got, "text/event-stream")) {
      streams.push_back(std::move(connection));
      ++reopened;
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  std::printf("event streams: closed, their places were free again after %.0f ms\n",
              std::chrono::duration<double, std::milli>(Clock::now() - closed).count());
  EXPECT_EQ(reopened, 3);
  for (auto& context : contexts) context->TryCancel();
  for (auto& reader : readers) reader->Finish().IgnoreError();
}

// The viewer names a browser's host to the services in metadata they trust only with the
// process's own secret: a network client that sends the same names is a client of its own
// host, counted as such, and no viewer.
TEST_F(HttpGatewayTest, AClientCannotPassForTheViewerOrAnotherHost) {
  StartServer("limits { max_watchers: 8 max_watchers_per_host: 1 }\n");
  CreateMap("m");
  auto stub = MapStub();
  std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
  std::vector<std::unique_ptr<grpc::ClientReader<v1::MapEvent>>> readers;
  auto forged = [&](const std::string& host) {
    contexts.push_back(std::make_unique<grpc::ClientContext>());
    contexts.back()->AddMetadata("authorization", absl::StrCat("Bearer ", kToken));
    contexts.back()->AddMetadata("x-ratslam-http-peer", host);
    contexts.back()->AddMetadata("x-ratslam-in-process", "0123456789abcdef0123456789abcdef");
    v1::WatchMapRequest request;
    request.set_map("m");
    readers.push_back(stub->WatchMap(contexts.back().get(), request));
    v1::MapEvent event;
    return readers.back()->Read(&event);
  };
  EXPECT_TRUE(forged("10.0.0.1"));
  EXPECT_FALSE(forged("10.0.0.2")) << "a forged host got a place of its own";
  EXPECT_THAT(readers.back()->Finish().error_message(), HasSubstr("max_watchers_per_host"));
  readers.pop_back();
  contexts.pop_back();
  for (auto& context : contexts) context->TryCancel();
  for (auto& reader : readers) reader->Finish().IgnoreError();
}

// A second server given the viewer's port started, said "viewer on ...", and answered the
// browsers (and took their tokens) with another database's maps. Now it refuses to start.
TEST_F(HttpGatewayTest, ASecondServerCannotTakeTheViewersPort) {
  StartServer();
  const std::string command = absl::StrCat(RATSLAM_SERVER_BINARY, " --listen 127.0.0.1:0 --db ", Path("other.db"),
                                           " --http-listen 127.0.0.1:", http_port_, " > ", Path("other.log"), " 2>&1");
  const int status = std::system(command.c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) != 0) << status;
  const std::string log = storage::testing::FileBytes(Path("other.log"));
  EXPECT_THAT(log, HasSubstr(absl::StrCat("the viewer cannot listen on 127.0.0.1:", http_port_)));
  EXPECT_THAT(log, Not(HasSubstr("viewer on")));
  EXPECT_THAT(Authorised("/api/maps"), StartsWith("HTTP/1.1 200"));
}

// Over HTTPS, a client that connects and never shakes hands is cut at the request
// deadline, and one that does is served.
TEST_F(HttpGatewayTest, HttpsServesAndCutsAHandshakeThatNeverComes) {
  const std::string make = absl::StrCat(
      "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost -addext "
      "subjectAltName=IP:127.0.0.1 -keyout ",
      Path("server.key"), " -out ", Path("server.crt"), " > /dev/null 2>&1");
  ASSERT_EQ(std::system(make.c_str()), 0) << "openssl could not make a certificate";
  StartServer(absl::StrCat("limits { http_request_timeout_s: 2 }\ntls { cert_file: \"", Path("server.crt"),
                           "\" key_file: \"", Path("server.key"), "\" }\n"));
  RawConnection silent(http_port_);
  const auto start = Clock::now();
  EXPECT_TRUE(silent.ClosedWithin(std::chrono::seconds(5)));
  EXPECT_LT(Clock::now() - start, std::chrono::milliseconds(4500));

  namespace net = boost::asio;
  net::io_context io;
  net::ssl::context tls(net::ssl::context::tls_client);
  tls.load_verify_file(Path("server.crt"));
  net::ssl::stream<net::ip::tcp::socket> stream(io, tls);
  stream.set_verify_mode(net::ssl::verify_peer);
  stream.next_layer().connect({net::ip::make_address("127.0.0.1"), static_cast<uint16_t>(http_port_)});
  stream.handshake(net::ssl::stream_base::client);
  net::write(stream, net::buffer(Get("/api/maps", kToken)));
  std::string answer(512, '\0');
  boost::system::error_code ec;
  answer.resize(stream.read_some(net::buffer(answer), ec));
  EXPECT_THAT(answer, StartsWith("HTTP/1.1 200")) << ec.message();
}

}  // namespace
}  // namespace ratslam::server
