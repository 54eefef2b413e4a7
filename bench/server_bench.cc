// The server's round trip: one stream over loopback, 640x480 GRAY8 frames, a map of 1,000
// landmarks.
//
//   build/bench/ratslam-bench --benchmark_filter=Server
//
// BM_ServerStream/W keeps at most W frames in flight (1: lock step, each frame sent when the
// previous reply arrived; larger: pipelined). Counters: frames/s and reply latency p50/p99
// (from Send to Receive, queueing included). The session localises: the frames' views are
// the map's last landmarks, so each frame is decoded, preprocessed, searched against all
// 1,000 templates, and runs the pose cells and the experience map, and nothing is written
// (the store's costs are BM_StoreCommitFrame's).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <random>
#include <semaphore>
#include <thread>
#include <vector>

#include "benchmark/benchmark.h"
#include "client/map_client.h"
#include "core/engine.h"
#include "core/view_preprocessor.h"
#include "server/peer_auth.h"
#include "server/server.h"
#include "storage/sqlite_map_store.h"

namespace ratslam {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr int kWidth = 640, kHeight = 480, kImages = 32, kLandmarks = 1000;

struct Fixture {
  std::string dir;
  std::vector<std::string> images;  // raw GRAY8
  std::unique_ptr<server::Server> server;
  std::unique_ptr<client::MapClient> client;
  double clock = 0;
  uint64_t seq = 0;
};

// A map whose templates include the views of the benchmark's images, served.
Fixture* Setup() {
  auto* f = new Fixture();
  f->dir = (fs::temp_directory_path() / ("ratslam_server_bench_" + std::to_string(getpid()))).string();
  fs::remove_all(f->dir);
  fs::create_directories(f->dir);
  std::mt19937 rng(3);
  for (int i = 0; i < kImages; ++i) {
    std::string image(static_cast<size_t>(kWidth) * kHeight, '\0');
    // Smooth random blobs: a view with structure, not noise.
    const int level = static_cast<int>(rng() % 128);
    for (int y = 0; y < kHeight; ++y) {
      for (int x = 0; x < kWidth; ++x) {
        image[static_cast<size_t>(y) * kWidth + x] =
            static_cast<char>(level + ((x / (16 + i)) * 37 + (y / 24) * 11) % 120);
      }
    }
    f->images.push_back(std::move(image));
  }
  const RatSlamOptions options;  // St Lucia's 60x10 templates
  {
    auto store = std::move(*storage::OpenSqliteMapStore(f->dir + "/maps.db", {}));
    (void)store->CreateMap("bench", options);
    Map map(options);
    auto writer = std::move(*store->OpenWriter("bench", map));
    ViewPreprocessor preprocessor(options.local_view());
    LocalViewMatcher matcher(options.local_view());
    std::vector<uint8_t> cells(static_cast<size_t>(preprocessor.cell_count()));
    for (int i = 0; i < kLandmarks; ++i) {
      if (i >= kLandmarks - kImages) {
        const auto* data =
            reinterpret_cast<const uint8_t*>(f->images[static_cast<size_t>(i - (kLandmarks - kImages))].data());
        (void)preprocessor.Process(ImageView{data, kWidth, kHeight, kWidth, PixelFormat::kGray8}, cells);
      } else {
        for (auto& c : cells) c = static_cast<uint8_t>(rng() % 256);
      }
      map.AddTemplate(cells, 15, 15, 18);
    }
    (void)writer->Commit(map);
  }
  v1::ServerConfig config;
  config.set_listen("127.0.0.1:0");
  config.set_db(f->dir + "/maps.db");
  config.mutable_limits()->set_queue_depth(64);
  f->server = std::move(*server::Server::Start(config));
  f->client = std::move(*client::MapClient::Connect(f->server->address(), {}));
  return f;
}

Fixture& Shared() {
  static Fixture* fixture = Setup();
  return *fixture;
}

void BM_ServerStream(benchmark::State& state) {
  Fixture& f = Shared();
  const size_t window = static_cast<size_t>(state.range(0));
  v1::OpenSession open;
  open.set_map("bench");
  open.set_mode(v1::OpenSession::MODE_LOCALIZATION);
  open.set_client_name("bench");
  auto session = f.client->OpenSession(open);
  f.clock = 0;
  if (!session.ok()) {
    state.SkipWithError(std::string(session.status().message()).c_str());
    return;
  }
  constexpr size_t kFramesPerIteration = 500;
  std::vector<double> latencies;
  size_t frames = 0;
  for (auto _ : state) {
    std::vector<Clock::time_point> sent(kFramesPerIteration);
    std::counting_semaphore<> unanswered(static_cast<std::ptrdiff_t>(window));  // a frame in flight holds one
    std::thread sender([&] {
      v1::Frame frame;
      frame.mutable_image()->set_encoding(v1::Image::ENCODING_GRAY8);
      frame.mutable_image()->set_width(kWidth);
      frame.mutable_image()->set_height(kHeight);
      for (size_t i = 0; i < kFramesPerIteration; ++i) {
        // (A new session per benchmark: timestamps restart with it.)
        unanswered.acquire();
        frame.set_seq(++f.seq);
        f.clock += 0.1;
        frame.set_timestamp(f.clock);
        frame.mutable_image()->set_data(f.images[i % kImages]);
        frame.mutable_odometry()->set_v_trans(0.5);
        frame.mutable_odometry()->set_v_rot(0.0);
        sent[i] = Clock::now();
        if (!(*session)->Send(&frame)) return;
      }
    });
    v1::PoseUpdate update;
    for (size_t i = 0; i < kFramesPerIteration && (*session)->Receive(&update); ++i) {
      latencies.push_back(std::chrono::duration<double, std::milli>(Clock::now() - sent[i]).count());
      unanswered.release();
    }
    sender.join();
    frames += kFramesPerIteration;
  }
  (*session)->CloseSend();
  v1::PoseUpdate ignored;
  while ((*session)->Receive(&ignored)) {
  }
  (void)(*session)->Finish();
  std::sort(latencies.begin(), latencies.end());
  auto at = [&](double q) {
    return latencies[std::min(latencies.size() - 1, static_cast<size_t>(q * latencies.size()))];
  };
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
  state.counters["p50_ms"] = at(0.50);
  state.counters["p99_ms"] = at(0.99);
}
BENCHMARK(BM_ServerStream)->Arg(1)->Arg(4)->Arg(16)->Unit(benchmark::kMillisecond)->UseRealTime();

// What the cluster key adds to one forwarded call (server/peer_auth.h), both sides: the
// forwarder signs, the writer verifies, checks the nonce and proves, the forwarder checks
// the proof.
void BM_PeerCallSignAndVerify(benchmark::State& state) {
  const server::ClusterKey key(std::string(64, 'k'));
  const std::string writer = "10.0.0.2:50051";
  const std::string policy = key.TokenPolicy(server::AccessTokens{"read-write-token", ""});
  const std::chrono::system_clock::time_point listening_since{};
  for (auto _ : state) {
    const server::SignedCall call = key.SignCall(writer, server::Access::kWrite, "ipv4:10.0.0.9", policy);
    const absl::StatusOr<server::PeerCall> peer =
        key.VerifyCall(call.value, writer, policy, std::chrono::system_clock::now(), listening_since);
    const bool first = key.FirstUse(peer->nonce).ok();
    const bool proven = key.CheckProof(key.Prove(peer->nonce, writer), call.nonce, writer);
    benchmark::DoNotOptimize(first && proven);
  }
}
BENCHMARK(BM_PeerCallSignAndVerify);

}  // namespace
}  // namespace ratslam
