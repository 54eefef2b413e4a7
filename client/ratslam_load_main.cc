// ratslam-load: a load test against a running ratslam-server.
//
//   ratslam-load --server ADDR [--maps 4] [--streams 16] [--seconds 10] [--slow 1]
//                [--window 16] [--config FILE] [--token-file FILE] [--map-prefix load-] [--json]
//
// Streams the simulated loop (lap after lap) from --streams concurrent sessions spread over
// --maps maps (load-0, load-1, ... or --map-prefix's; created when missing, with --config's options or the
// server's defaults). Half of each map's streams map, the others localise. A stream keeps
// at most --window frames unanswered, as a robot sending at its camera's pace does
// (without it, frames pile up in the transport's buffers and latency measures those).
// The first --slow streams are congested clients instead: they send as fast as the server
// lets them, with no window, and read each reply 10 ms apart, so only the server's own
// bounds keep them from slowing the streams that share their map. Every stream runs for
// --seconds, then closes and must get every reply (the slow ones then read at full speed).
//
// Prints frames/s over the streams that are not slow, their reply latency p50/p99, and
// each stream's rate. Exit status 0 when every stream ended cleanly with every reply, no
// stream starved (below a quarter of the median rate of the fast streams), and the fast
// streams that share a map with a slow one were not slowed (their median rate at least
// half that of the streams on the other maps); 1 otherwise, 2 a usage error.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "client/map_client.h"
#include "common/file_util.h"
#include "common/frame_memory.h"
#include "common/mutex.h"
#include "core/options.h"
#include "sim/sim.h"

namespace ratslam::client {
namespace {

using Clock = std::chrono::steady_clock;

struct StreamReport {
  std::string map;
  bool mapping = false;
  bool slow = false;
  uint64_t sent = 0;
  uint64_t answered = 0;
  double seconds = 0;
  std::vector<double> latency_ms;
  absl::Status status;
  double fps() const { return static_cast<double>(answered) / std::max(seconds, 1e-9); }
};

// The loop's frames, rendered once and shared by every stream.
struct Route {
  std::vector<v1::Frame> frames;
  double lap_seconds = 0;
};

Route RenderRoute() {
  sim::LoopSequenceOptions options;
  options.laps = 1;
  const sim::Simulation simulation = sim::MakeLoopSimulation(options);
  Route route;
  std::vector<uint8_t> image;
  for (size_t i = 0; i < simulation.size(); ++i) {
    simulation.Render(i, image);
    v1::Frame frame;
    frame.set_timestamp(simulation.truth(i).t);
    frame.mutable_image()->set_encoding(v1::Image::ENCODING_GRAY8);
    frame.mutable_image()->set_width(static_cast<uint32_t>(simulation.camera().width));
    frame.mutable_image()->set_height(static_cast<uint32_t>(simulation.camera().height));
    frame.mutable_image()->set_data(image.data(), image.size());
    frame.mutable_odometry()->set_v_trans(simulation.odometry(i).v_trans);
    frame.mutable_odometry()->set_v_rot(simulation.odometry(i).v_rot);
    route.frames.push_back(std::move(frame));
  }
  route.lap_seconds = simulation.truth(simulation.size() - 1).t + 0.2;
  return route;
}

void RunStream(MapClient& client, const Route& route, const std::string& map, int index, bool mapping, bool slow,
               double seconds, uint64_t window, StreamReport* report) {
  report->map = map;
  report->mapping = mapping;
  report->slow = slow;
  v1::OpenSession open;
  open.set_map(map);
  open.set_mode(mapping ? v1::OpenSession::MODE_MAPPING : v1::OpenSession::MODE_LOCALIZATION);
  open.set_client_name(absl::StrCat("load-", index));
  absl::StatusOr<std::unique_ptr<Session>> session = client.OpenSession(open);
  if (!session.ok()) {
    report->status = session.status();
    return;
  }
  // Send times by seq; the sender never gets further ahead than the server's queue and
  // the transport's buffers allow (about a thousand frames), so the ring is ample.
  constexpr size_t kRing = 1 << 14;
  std::vector<Clock::time_point> sent_at(kRing);
  std::atomic<uint64_t> sent{0};
  Mutex mu;
  CondVar replied;
  uint64_t answered = 0;  // guarded by mu: the sender waits on it
  const Clock::time_point start = Clock::now();
  const auto until = start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  std::thread sender([&] {
    v1::Frame frame;
    for (uint64_t seq = 1; Clock::now() < until; ++seq) {
      bool room = true;
      {
        MutexLock lock(&mu);
        while (!slow && seq - 1 - answered >= window) {
          const Clock::duration left = until - Clock::now();
          if (left <= Clock::duration::zero()) {
            room = false;
            break;
          }
          replied.WaitWithTimeout(&mu, absl::FromChrono(left));
        }
      }
      if (!room) break;
      const uint64_t i = seq - 1;
      frame = route.frames[i % route.frames.size()];
      frame.set_seq(seq);
      frame.set_timestamp(frame.timestamp() + static_cast<double>(i / route.frames.size()) * route.lap_seconds);
      sent_at[seq % kRing] = Clock::now();
      if (!(*session)->Send(&frame)) break;
      sent.store(seq, std::memory_order_release);
    }
    (*session)->CloseSend();
  });
  v1::PoseUpdate update;
  uint64_t expected = 1;
  while ((*session)->Receive(&update)) {
    if (update.seq() != expected) {
      report->status = absl::DataLossError(
          absl::StrCat("reply for seq ", update.seq(), " where ", expected, " was due: a reply was lost or reordered"));
    }
    report->latency_ms.push_back(
        std::chrono::duration<double, std::milli>(Clock::now() - sent_at[update.seq() % kRing]).count());
    ++expected;
    ++report->answered;
    {
      MutexLock lock(&mu);
      ++answered;
    }
    replied.Signal();
    if (slow && Clock::now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  sender.join();
  report->seconds = std::chrono::duration<double>(Clock::now() - start).count();
  report->sent = sent.load();
  absl::Status finished = (*session)->Finish();
  if (report->status.ok()) report->status = finished;
  if (report->status.ok() && report->answered != report->sent) {
    report->status = absl::DataLossError(absl::StrCat(report->sent, " frames sent, ", report->answered, " answered"));
  }
}

double Percentile(std::vector<double>& values, double q) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  return values[std::min(values.size() - 1, static_cast<size_t>(q * static_cast<double>(values.size())))];
}

int Main(int argc, char** argv) {
  CLI::App app{"ratslam-load: concurrent streams against a ratslam-server"};
  app.set_version_flag("--version", "ratslam-load " RATSLAM_VERSION);
  std::string server = "127.0.0.1:50051", config, token_file, map_prefix = "load-";
  int maps = 4, streams = 16, slow = 1, window = 16;
  double seconds = 10;
  bool json = false;
  app.add_option("--server", server, "HOST:PORT of the server");
  app.add_option("--maps", maps, "maps to spread the streams over")->check(CLI::Range(1, 1000));
  // The server checks the names (CreateMap): a bad prefix fails there, saying why.
  app.add_option("--map-prefix", map_prefix, "the maps' names: PREFIX0, PREFIX1, ... (default load-)");
  app.add_option("--streams", streams, "concurrent streams")->check(CLI::Range(1, 1000));
  app.add_option("--slow", slow, "streams that read their replies slowly")->check(CLI::Range(0, 1000));
  app.add_option("--window", window, "unanswered frames a stream may have")->check(CLI::Range(1, 4096));
  app.add_option("--seconds", seconds, "how long every stream sends")->check(CLI::Range(0.1, 86400.0));
  app.add_option("--config", config, "options of maps created (default: the server's)")->check(CLI::ExistingFile);
  app.add_option("--token-file", token_file, "a file holding the server's access token")->check(CLI::ExistingFile);
  app.add_flag("--json", json, "print the summary as JSON");
  CLI11_PARSE(app, argc, argv);
  if (slow > streams) {
    std::fprintf(stderr, "ratslam-load: --slow %d is more than --streams %d\n", slow, streams);
    return 2;
  }

  ClientOptions options;
  if (!token_file.empty()) {
    absl::StatusOr<std::string> token = ReadFileToString(token_file);
    if (!token.ok()) {
      std::fprintf(stderr, "ratslam-load: --token-file: %s\n", std::string(token.status().message()).c_str());
      return 2;
    }
    options.access_token = std::string(absl::StripTrailingAsciiWhitespace(*token));
  }
  v1::RatSlamOptions map_options;
  if (!config.empty()) {
    absl::StatusOr<RatSlamOptions> loaded = LoadOptionsFile(config);
    if (!loaded.ok()) {
      std::fprintf(stderr, "ratslam-load: %s\n", std::string(loaded.status().message()).c_str());
      return 2;
    }
    map_options = *loaded;
  }
  absl::StatusOr<std::unique_ptr<MapClient>> admin = MapClient::Connect(server, options);
  if (!admin.ok()) {
    std::fprintf(stderr, "ratslam-load: %s\n", StatusText(admin.status()).c_str());
    return 1;
  }
  for (int m = 0; m < maps; ++m) {
    const std::string name = absl::StrCat(map_prefix, m);
    absl::StatusOr<v1::MapInfo> created = (*admin)->CreateMap(name, map_options);
    if (!created.ok() && created.status().code() != absl::StatusCode::kAlreadyExists) {
      std::fprintf(stderr, "ratslam-load: creating %s: %s\n", name.c_str(), StatusText(created.status()).c_str());
      return 1;
    }
  }
  const Route route = RenderRoute();

  // One channel per stream, as separate robots would have.
  std::vector<std::unique_ptr<MapClient>> clients;
  for (int s = 0; s < streams; ++s) {
    absl::StatusOr<std::unique_ptr<MapClient>> client = MapClient::Connect(server, options);
    if (!client.ok()) {
      std::fprintf(stderr, "ratslam-load: %s\n", StatusText(client.status()).c_str());
      return 1;
    }
    clients.push_back(std::move(*client));
  }
  std::vector<StreamReport> reports(static_cast<size_t>(streams));
  std::vector<std::thread> threads;
  const Clock::time_point start = Clock::now();
  for (int s = 0; s < streams; ++s) {
    const int map = s % maps;
    const bool mapping = (s / maps) % 2 == 0;  // each map's first stream maps, the next localises, ...
    threads.emplace_back([&, s, map, mapping] {
      RunStream(*clients[static_cast<size_t>(s)], route, absl::StrCat(map_prefix, map), s, mapping, s < slow, seconds,
                static_cast<uint64_t>(window), &reports[static_cast<size_t>(s)]);
    });
  }
  for (std::thread& t : threads) t.join();
  const double wall = std::chrono::duration<double>(Clock::now() - start).count();

  // Throughput and latency of the streams that keep up; a slow stream's latency is its own
  // reading's.
  uint64_t answered = 0;
  double fast_seconds = 0;
  std::vector<double> latencies, fast_rates, neighbour_rates, other_rates;
  std::vector<bool> map_has_slow(static_cast<size_t>(maps), false);
  for (int s = 0; s < slow; ++s) map_has_slow[static_cast<size_t>(s % maps)] = true;
  int failed = 0;
  for (const StreamReport& r : reports) {
    if (!r.status.ok()) ++failed;
    if (r.slow) continue;
    answered += r.answered;
    fast_seconds = std::max(fast_seconds, r.seconds);
    latencies.insert(latencies.end(), r.latency_ms.begin(), r.latency_ms.end());
    fast_rates.push_back(r.fps());
    (map_has_slow[static_cast<size_t>(&r - reports.data()) % static_cast<size_t>(maps)] ? neighbour_rates : other_rates)
        .push_back(r.fps());
  }
  const double neighbour_median = Percentile(neighbour_rates, 0.5);
  const double other_median = Percentile(other_rates, 0.5);
  // Only measurable when both kinds of map exist.
  const bool slowed = !neighbour_rates.empty() && !other_rates.empty() && neighbour_median < 0.5 * other_median;
  std::vector<double> sorted_rates = fast_rates;
  const double median_rate = Percentile(sorted_rates, 0.5);
  int starved = 0;
  for (const StreamReport& r : reports) {
    if (!r.slow && r.fps() < 0.25 * median_rate) ++starved;
  }
  const double fps = static_cast<double>(answered) / std::max(fast_seconds, 1e-9);
  const double p50 = Percentile(latencies, 0.5), p99 = Percentile(latencies, 0.99);
  const double min_rate = fast_rates.empty() ? 0 : *std::min_element(fast_rates.begin(), fast_rates.end());
  const double max_rate = fast_rates.empty() ? 0 : *std::max_element(fast_rates.begin(), fast_rates.end());
  if (json) {
    std::printf(
        "{\"streams\": %d, \"maps\": %d, \"slow\": %d, \"seconds\": %.2f, \"frames\": %llu, \"frames_per_second\": "
        "%.1f, "
        "\"p50_ms\": %.3f, \"p99_ms\": %.3f, \"stream_fps_min\": %.1f, \"stream_fps_median\": %.1f, "
        "\"stream_fps_max\": %.1f, \"slow_neighbours_fps_median\": %.1f, \"other_maps_fps_median\": %.1f, "
        "\"failed\": %d, \"starved\": %d, \"slowed\": %s}\n",
        streams, maps, slow, wall, static_cast<unsigned long long>(answered), fps, p50, p99, min_rate, median_rate,
        max_rate, neighbour_median, other_median, failed, starved, slowed ? "true" : "false");
  } else {
    for (size_t s = 0; s < reports.size(); ++s) {
      const StreamReport& r = reports[s];
      std::printf("  stream %2zu  %-8s %-9s%s %7llu frames %8.1f frames/s  %s\n", s, r.map.c_str(),
                  r.mapping ? "mapping" : "localise", r.slow ? " (slow)" : "       ",
                  static_cast<unsigned long long>(r.answered), r.fps(),
                  r.status.ok() ? "ok" : StatusText(r.status).c_str());
    }
    std::printf(
        "%d streams on %d maps (%d slow), %.1f s in all: %llu frames, %.0f frames/s; reply latency p50 %.2f ms, "
        "p99 %.2f ms\n",
        streams, maps, slow, wall, static_cast<unsigned long long>(answered), fps, p50, p99);
    std::printf("per stream (not slow): %.0f min, %.0f median, %.0f max frames/s; %d failed, %d starved\n", min_rate,
                median_rate, max_rate, failed, starved);
    if (!neighbour_rates.empty() && !other_rates.empty()) {
      std::printf("beside a slow stream: %.0f median frames/s, on the other maps: %.0f%s\n", neighbour_median,
                  other_median, slowed ? " (SLOWED: under half)" : "");
    }
  }
  return failed == 0 && starved == 0 && !slowed ? 0 : 1;
}

}  // namespace
}  // namespace ratslam::client

int main(int argc, char** argv) {
  ratslam::KeepFrameMemory();
  return ratslam::client::Main(argc, argv);
}
