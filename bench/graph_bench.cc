// GetMapGraph on a large map: a whole paging of a map of N experiences over loopback.
//
//   build/bench/ratslam-bench --benchmark_filter=GetMapGraph
//
// The map is synthetic but shaped like a long drive: a lawnmower route of N experiences
// with an odometry link between consecutive ones, a loop closure every 50, and a landmark
// every 4 experiences (60x10 templates). Counters: the bytes of all pages, and the pages.
// RATSLAM_BENCH_KEEP_DB=PATH keeps the database there (tests/viewer/viewer_test.py
// --big-map measures the viewer's frame time on it).
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <random>

#include "benchmark/benchmark.h"
#include "client/map_client.h"
#include "core/map.h"
#include "server/server.h"
#include "storage/sqlite_map_store.h"

namespace ratslam {
namespace {

namespace fs = std::filesystem;

// Writes map "big" of `experiences` experiences into a new database at `db`.
void WriteBigMap(const std::string& db, uint32_t experiences) {
  const RatSlamOptions options;
  auto store = std::move(*storage::OpenSqliteMapStore(db, {}));
  (void)store->CreateMap("big", options);
  Map map(options);
  auto writer = std::move(*store->OpenWriter("big", map));
  std::mt19937 rng(5);
  std::vector<uint8_t> cells(static_cast<size_t>(options.local_view().template_x_size()) *
                             options.local_view().template_y_size());
  constexpr double kStep = 2.0, kRow = 400.0;  // metres
  uint32_t landmark = 0;
  for (uint32_t i = 0; i < experiences; ++i) {
    if (i % 4 == 0) {
      for (auto& c : cells) c = static_cast<uint8_t>(rng() % 256);
      landmark = map.AddTemplate(cells, 10, 10, 18);
    }
    // Rows of kRow metres, back and forth, kStep apart along the row.
    const auto per_row = static_cast<uint32_t>(kRow / kStep);
    const uint32_t row = i / per_row, along = i % per_row;
    Experience e;
    e.x = (row % 2 == 0 ? along : per_row - 1 - along) * kStep;
    e.y = row * 10.0;
    e.th = row % 2 == 0 ? 0 : M_PI;
    e.template_id = landmark;
    const uint32_t id = map.mutable_graph().AddExperience(e);
    map.AttachExperience(landmark, id);
    if (id > 0) {
      Link l;
      l.from = id - 1;
      l.to = id;
      l.d = kStep;
      map.mutable_graph().AddLink(l);
    }
    if (row >= 1 && id % 50 == 0) {
      Link l;  // to the experience beside it on the row before
      l.from = id;
      l.to = id - 2 * along - 1;
      l.kind = LinkKind::kLoopClosure;
      l.d = 10;
      map.mutable_graph().AddLink(l);
    }
  }
  (void)writer->Commit(map);
}

void BM_GetMapGraph(benchmark::State& state) {
  const auto experiences = static_cast<uint32_t>(state.range(0));
  const std::string dir = (fs::temp_directory_path() / ("ratslam_graph_bench_" + std::to_string(getpid()))).string();
  fs::remove_all(dir);
  fs::create_directories(dir);
  WriteBigMap(dir + "/maps.db", experiences);
  v1::ServerConfig config;
  config.set_listen("127.0.0.1:0");
  config.set_db(dir + "/maps.db");
  {
    auto server = std::move(*server::Server::Start(config));
    auto client = std::move(*client::MapClient::Connect(server->address(), {}));
    (void)client->GetMapGraphPage("big", "", 1);  // loads the map: the paging is what is timed
    size_t bytes = 0, pages = 0;
    for (auto _ : state) {
      bytes = pages = 0;
      std::string token;
      do {
        absl::StatusOr<v1::MapGraph> page = client->GetMapGraphPage("big", token, 20000);
        if (!page.ok()) {
          state.SkipWithError(std::string(page.status().message()).c_str());
          return;
        }
        bytes += page->ByteSizeLong();
        ++pages;
        token = page->next_page_token();
      } while (!token.empty());
    }
    state.counters["bytes"] = static_cast<double>(bytes);
    state.counters["pages"] = static_cast<double>(pages);
  }
  if (const char* keep = std::getenv("RATSLAM_BENCH_KEEP_DB")) {
    fs::copy_file(dir + "/maps.db", keep, fs::copy_options::overwrite_existing);
  }
  fs::remove_all(dir);
}
BENCHMARK(BM_GetMapGraph)->Arg(10000)->Arg(100000)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace ratslam
