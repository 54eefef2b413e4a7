// The server's metrics: the text Prometheus reads, what a real server counts while a
// stream runs, GET /metrics under the HTTP side's token rules, and Debian's Prometheus
// scraping it (docs/operations.md).
#include "server/metrics.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/raw_connection.h"
#include "tests/server/server_fixture.h"

namespace ratslam::server {
namespace {

using storage::testing::LoopFrames;
using storage::testing::LoopOptions;
using testing::Get;
using ::testing::HasSubstr;
using testing::RawConnection;
using ::testing::StartsWith;

// The value of the sample `series` (name and labels as rendered) in `text`; nullopt when
// it is not there.
std::optional<double> Sample(const std::string& text, const std::string& series) {
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    if (!absl::ConsumePrefix(&line, series) || !absl::ConsumePrefix(&line, " ")) continue;
    double value = 0;
    if (absl::SimpleAtod(line, &value)) return value;
  }
  return std::nullopt;
}

TEST(MetricsTest, RendersPrometheusTextWithHelpTypeAndEscapedLabels) {
  Metrics metrics;
  metrics.frames_received.With({"loop", "mapping"}).Increment(3);
  metrics.frames_received.With({"a\"b\\c\nd", "localization"}).Increment();
  metrics.AddGauge("ratslam_open_sessions", "Sessions open.", [] { return 2.0; });
  const std::string text = metrics.Render();
  EXPECT_THAT(text, HasSubstr("# HELP ratslam_frames_received_total "));
  EXPECT_THAT(text, HasSubstr("# TYPE ratslam_frames_received_total counter\n"));
  EXPECT_EQ(Sample(text, "ratslam_frames_received_total{map=\"loop\",mode=\"mapping\"}"), 3);
  // A map name cannot hold these, but a label value that did would not break the format.
  EXPECT_EQ(Sample(text, "ratslam_frames_received_total{map=\"a\\\"b\\\\c\\nd\",mode=\"localization\"}"), 1);
  EXPECT_THAT(text, HasSubstr("# TYPE ratslam_open_sessions gauge\nratslam_open_sessions 2\n"));
  // The counter without labels is there before anything is counted: a rate needs it.
  EXPECT_EQ(Sample(text, "ratslam_lease_takeovers_total"), 0);
  // Families sorted by name, each once.
  EXPECT_LT(text.find("ratslam_frames_received_total"), text.find("ratslam_lease_takeovers_total"));
  EXPECT_EQ(text.find("# TYPE ratslam_frames_received_total"), text.rfind("# TYPE ratslam_frames_received_total"));
}

TEST(MetricsTest, HistogramBucketsAreCumulativeAndCountEveryObservation) {
  Metrics metrics;
  Histogram& h = metrics.reply_seconds.With({"mapping"});
  for (double s : {0.00005, 0.0003, 0.0003, 0.002, 50.0, std::nan("")}) h.Observe(s);
  const std::string text = metrics.Render();
  const std::string name = "ratslam_reply_seconds_bucket{mode=\"mapping\",le=";
  EXPECT_EQ(Sample(text, name + "\"0.0001\"}"), 2);  // the NaN counts as 0
  EXPECT_EQ(Sample(text, name + "\"0.00025\"}"), 2);
  EXPECT_EQ(Sample(text, name + "\"0.0005\"}"), 4);
  EXPECT_EQ(Sample(text, name + "\"0.0025\"}"), 5);
  EXPECT_EQ(Sample(text, name + "\"10\"}"), 5);
  EXPECT_EQ(Sample(text, name + "\"+Inf\"}"), 6);
  EXPECT_EQ(Sample(text, "ratslam_reply_seconds_count{mode=\"mapping\"}"), 6);
  EXPECT_NEAR(*Sample(text, "ratslam_reply_seconds_sum{mode=\"mapping\"}"), 50.00265, 1e-6);
  for (size_t i = 0; i < Histogram::kBounds.size(); ++i) {
    double label = 0;
    EXPECT_TRUE(absl::SimpleAtod(Histogram::kBoundLabels[i], &label) && label == Histogram::kBounds[i]) << i;
  }
}

TEST(MetricsTest, OnlyRefusalsAreCountedAsRefusals) {
  Metrics metrics;
  metrics.CountRefusal(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED, ""));
  metrics.CountRefusal(grpc::Status(grpc::StatusCode::UNAUTHENTICATED, ""));
  metrics.CountRefusal(grpc::Status(grpc::StatusCode::PERMISSION_DENIED, ""));
  metrics.CountRefusal(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, ""));
  metrics.CountRefusal(grpc::Status(grpc::StatusCode::NOT_FOUND, ""));
  metrics.CountRefusal(grpc::Status::OK);
  const std::string text = metrics.Render();
  EXPECT_EQ(Sample(text, "ratslam_refusals_total{reason=\"limits\",code=\"RESOURCE_EXHAUSTED\"}"), 1);
  EXPECT_EQ(Sample(text, "ratslam_refusals_total{reason=\"auth\",code=\"UNAUTHENTICATED\"}"), 1);
  EXPECT_EQ(Sample(text, "ratslam_refusals_total{reason=\"auth\",code=\"PERMISSION_DENIED\"}"), 1);
  EXPECT_EQ(Sample(text, "ratslam_refusals_total{reason=\"bad_input\",code=\"INVALID_ARGUMENT\"}"), 1);
  EXPECT_THAT(text, ::testing::Not(HasSubstr("NOT_FOUND")));
}

class ServerMetricsTest : public testing::ServerTest {
 protected:
  void SetUp() override {
    ServerTest::SetUp();
    config_.set_http_listen("127.0.0.1:0");
  }
  int HttpPort() const {
    const std::string& url = server_->viewer_url();  // http://127.0.0.1:PORT/
    return std::stoi(url.substr(url.rfind(':') + 1));
  }
  // GET /metrics with `token`: the whole answer.
  std::string Scrape(const std::string& token) {
    RawConnection connection(HttpPort());
    if (!connection.ok() || !connection.Send(Get("/metrics", token))) return "";
    return connection.ReadAnswer(std::chrono::seconds(5));
  }
};

TEST_F(ServerMetricsTest, AStreamIsCountedAndEveryScrapeNeedsAToken) {
  auto [writer, reader] = StartServerWithTwoTokens();
  client_ = std::move(writer);
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  ASSERT_TRUE(MapLoop(0, 40).ok());

  absl::StatusOr<std::string> text = reader->GetMetrics();  // the read-only token may
  ASSERT_TRUE(text.ok()) << text.status();
  EXPECT_EQ(Sample(*text, "ratslam_frames_received_total{map=\"loop\",mode=\"mapping\"}"), 40) << *text;
  EXPECT_EQ(Sample(*text, "ratslam_frames_answered_total{map=\"loop\",mode=\"mapping\"}"), 40);
  EXPECT_EQ(Sample(*text, "ratslam_reply_seconds_count{mode=\"mapping\"}"), 40);
  EXPECT_GE(Sample(*text, "ratslam_commit_seconds_count{outcome=\"ok\"}").value_or(0), 1);
  EXPECT_EQ(Sample(*text, "ratslam_loaded_maps"), 1);
  EXPECT_EQ(Sample(*text, "ratslam_open_sessions"), 0);

  // Refusals, each counted once by its reason: a stream without a token, a frame of the
  // wrong size, a mapping session on the read-only token.
  auto nobody = Connect({});
  EXPECT_EQ(nobody->GetMetrics().status().code(), absl::StatusCode::kUnauthenticated);
  auto bad = client_->OpenSession(Open("loop", "bad", v1::OpenSession::MODE_MAPPING, true));
  ASSERT_TRUE(bad.ok()) << bad.status();
  v1::Frame frame = testing::WireFrame(100, LoopFrames()[0]);
  frame.mutable_image()->set_width(frame.image().width() + 1);
  ASSERT_TRUE((*bad)->Send(frame));
  (*bad)->CloseSend();
  v1::PoseUpdate update;
  while ((*bad)->Receive(&update)) {
  }
  EXPECT_EQ((*bad)->Finish().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(reader->OpenSession(Open("loop", "ro")).status().code(), absl::StatusCode::kPermissionDenied);

  text = reader->GetMetrics();
  ASSERT_TRUE(text.ok()) << text.status();
  EXPECT_EQ(Sample(*text, "ratslam_refusals_total{reason=\"auth\",code=\"UNAUTHENTICATED\"}"), 1) << *text;
  EXPECT_EQ(Sample(*text, "ratslam_refusals_total{reason=\"bad_input\",code=\"INVALID_ARGUMENT\"}"), 1);
  EXPECT_EQ(Sample(*text, "ratslam_refusals_total{reason=\"auth\",code=\"PERMISSION_DENIED\"}"), 1);
  // A refused frame was not counted as received: the counters say what was mapped.
  EXPECT_EQ(Sample(*text, "ratslam_frames_received_total{map=\"loop\",mode=\"mapping\"}"), 40);

  // Over HTTP, under the same tokens.
  EXPECT_THAT(Scrape(""), StartsWith("HTTP/1.1 401"));
  EXPECT_THAT(Scrape("not-a-token"), StartsWith("HTTP/1.1 401"));
  const std::string scraped = Scrape("read-only-token");
  EXPECT_THAT(scraped, StartsWith("HTTP/1.1 200"));
  EXPECT_THAT(scraped, HasSubstr("Content-Type: text/plain; version=0.0.4"));
  EXPECT_THAT(scraped, HasSubstr("ratslam_frames_received_total{map=\"loop\",mode=\"mapping\"} 40\n"));
}

// A map name the server never had makes no label: a client cannot grow the metrics by
// opening sessions on names it makes up.
TEST_F(ServerMetricsTest, SessionsOnMapsThatDoNotExistMakeNoLabels) {
  StartServer();
  for (int i = 0; i < 20; ++i) {
    v1::OpenSession open = Open(absl::StrCat("made-up-", i), "prober", v1::OpenSession::MODE_LOCALIZATION);
    EXPECT_FALSE(client_->OpenSession(open).ok());
  }
  absl::StatusOr<std::string> text = client_->GetMetrics();
  ASSERT_TRUE(text.ok()) << text.status();
  EXPECT_THAT(*text, ::testing::Not(HasSubstr("made-up-")));
}

// A map made and deleted again and again leaves no series behind: a writer cannot grow the
// metrics without end within limits.max_maps.
TEST_F(ServerMetricsTest, ADeletedMapsSeriesGo) {
  StartServer();
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
    ASSERT_TRUE(MapLoop(0, 10).ok());
    absl::StatusOr<std::string> text = client_->GetMetrics();
    ASSERT_TRUE(text.ok()) << text.status();
    EXPECT_EQ(Sample(*text, "ratslam_frames_received_total{map=\"loop\",mode=\"mapping\"}"), 10) << i;
    ASSERT_TRUE(client_->DeleteMap("loop").ok());
    text = client_->GetMetrics();
    ASSERT_TRUE(text.ok()) << text.status();
    EXPECT_THAT(*text, ::testing::Not(HasSubstr("map=\"loop\""))) << i;
  }
}

TEST_F(ServerMetricsTest, CallsOverAConcurrencyLimitAreRefusalsForTheLimits) {
  config_.mutable_limits()->set_max_concurrent_localize(1);
  StartServer();
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  ASSERT_TRUE(MapLoop(0, 50).ok());
  v1::Image image;  // large enough that calls overlap
  image.set_encoding(v1::Image::ENCODING_GRAY8);
  image.set_width(2048);
  image.set_height(2048);
  image.set_data(std::string(2048 * 2048, '\x40'));
  std::atomic<int> refused{0};
  std::vector<std::thread> flood;
  for (int t = 0; t < 8; ++t) {
    flood.emplace_back([&] {
      auto client = Connect({});
      for (int i = 0; i < 25 && refused == 0; ++i) {
        if (client->Localize("loop", image).status().code() == absl::StatusCode::kResourceExhausted) ++refused;
      }
    });
  }
  for (std::thread& t : flood) t.join();
  ASSERT_GT(refused, 0);
  absl::StatusOr<std::string> text = client_->GetMetrics();
  ASSERT_TRUE(text.ok()) << text.status();
  EXPECT_EQ(Sample(*text, "ratslam_refusals_total{reason=\"limits\",code=\"RESOURCE_EXHAUSTED\"}"), refused.load())
      << *text;
}

// Debian's Prometheus, started here, scrapes the server while a stream runs and answers a
// PromQL query that sees the frames (the package is in scripts/debian-packages-metrics.txt).
TEST_F(ServerMetricsTest, PrometheusScrapesTheServerAndAQuerySeesTheFrames) {
  const char* prometheus = "/usr/bin/prometheus";
  if (!std::filesystem::exists(prometheus)) GTEST_SKIP() << "prometheus is not installed";
  auto [writer, reader] = StartServerWithTwoTokens();
  client_ = std::move(writer);
  ASSERT_TRUE(client_->CreateMap("loop", LoopOptions()).ok());
  ASSERT_TRUE(MapLoop(0, 60).ok());

  // Its own port: one the kernel gives and Prometheus then takes (a race only with
  // another program taking the same port at the same moment).
  int port = 0;
  {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in at{};
    at.sin_family = AF_INET;
    at.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t size = sizeof at;
    ASSERT_EQ(bind(fd, reinterpret_cast<sockaddr*>(&at), sizeof at), 0);
    ASSERT_EQ(getsockname(fd, reinterpret_cast<sockaddr*>(&at), &size), 0);
    port = ntohs(at.sin_port);
    close(fd);
  }
  std::ofstream(Path("scrape-token")) << "read-only-token\n";
  std::ofstream(Path("prometheus.yml")) << "global:\n  scrape_interval: 1s\nscrape_configs:\n"
                                        << "  - job_name: ratslam\n    authorization:\n      credentials_file: "
                                        << Path("scrape-token")
                                        << "\n    static_configs:\n      - targets: ['127.0.0.1:" << HttpPort()
                                        << "']\n";
  const std::string web = absl::StrCat("--web.listen-address=127.0.0.1:", port);
  const std::string config = absl::StrCat("--config.file=", Path("prometheus.yml"));
  const std::string storage = absl::StrCat("--storage.tsdb.path=", Path("tsdb"));
  const std::string log = Path("prometheus.log");
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {  // only what is safe after a fork in a process with threads
    const int out = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (out >= 0) {
      dup2(out, STDOUT_FILENO);
      dup2(out, STDERR_FILENO);
    }
    execl(prometheus, prometheus, config.c_str(), storage.c_str(), web.c_str(), "--log.level=warn",
          static_cast<char*>(nullptr));
    _exit(127);
  }
  // A query until the scrape has been: frames mapped so far, then more while it runs.
  auto query = [&](const std::string& promql) -> std::string {
    RawConnection connection(port);
    if (!connection.ok()) return "";
    connection.Send(absl::StrCat("GET /api/v1/query?query=", promql, " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"));
    return connection.ReadAnswer(std::chrono::seconds(5));
  };
  const std::string frames = "ratslam_frames_received_total%7Bmap%3D%22loop%22%7D";
  std::string answer;
  bool seen = false;
  for (const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(60);
       !seen && std::chrono::steady_clock::now() < until;) {
    answer = query(frames);
    seen = absl::StrContains(answer, "\"60\"]");
    if (!seen) std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
  EXPECT_TRUE(seen) << answer << "\n" << storage::testing::FileBytes(log);
  ASSERT_TRUE(MapLoop(60, 100).ok());
  seen = false;
  for (const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
       !seen && std::chrono::steady_clock::now() < until;) {
    answer = query(frames);
    seen = absl::StrContains(answer, "\"100\"]");
    if (!seen) std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
  EXPECT_TRUE(seen) << answer;
  // The scrape itself is healthy: up is 1.
  EXPECT_THAT(query("up"), HasSubstr("\"1\"]"));
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
}

}  // namespace
}  // namespace ratslam::server
