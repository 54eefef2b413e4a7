// The map store's costs: committing frames as they are mapped, checkpointing moved poses,
// and opening a large map.
//
//   build/bench/ratslam-bench --benchmark_filter=Store
//
// Databases are written under $TMPDIR (or /tmp): results depend on that file system
// (docs/storage.md gives ours).
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>

#include "absl/strings/str_cat.h"
#include "benchmark/benchmark.h"
#include "core/engine.h"
#include "core/experience_cursor.h"
#include "storage/postgres_map_store.h"
#include "storage/sqlite_map_store.h"

namespace ratslam::storage {
namespace {

namespace fs = std::filesystem;

std::string BenchPath(const std::string& name) {
  return (fs::temp_directory_path() / ("ratslam_bench_" + std::to_string(getpid()) + "_" + name)).string();
}

void RemoveDatabase(const std::string& path) {
  for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(path + suffix);
}

RatSlamOptions StLuciaMap() {
  RatSlamOptions options;  // 60x10 templates by default
  return options;
}

// Adds what a frame that creates a landmark does: a template, an experience linked from
// the current one.
void GrowOneFrame(Map& map, ExperienceCursor& cursor, std::mt19937& rng, std::vector<uint8_t>& cells,
                  FrameResult& result) {
  for (auto& c : cells) c = static_cast<uint8_t>(rng() & 0xff);
  result.new_template = map.AddTemplate(cells, 1.0, 2.0, 3.0);
  cursor.Integrate(Odometry{1.0, 0.01}, 0.2);
  std::optional<uint32_t> link;
  result.new_experience = CreateExperienceAtCursor(map.mutable_graph(), cursor, *result.new_template, 1, 2, 3, &link);
  map.AttachExperience(*result.new_template, *result.new_experience);
  result.new_link = link;
}

// Adds `frames` such frames to `map`.
void GrowFrames(Map& map, int64_t frames) {
  ExperienceCursor cursor;
  std::mt19937 rng(1);
  std::vector<uint8_t> cells(600);
  FrameResult result;
  for (int64_t i = 0; i < frames; ++i) GrowOneFrame(map, cursor, rng, cells, result);
}

// A new database at `path` with map "bench" grown by `frames` frames in memory (not yet
// committed) and its writer; the files go when it does, unless `keep`.
struct BenchMap {
  BenchMap(const std::string& file, int64_t frames) : path(file) {
    RemoveDatabase(path);
    store = std::move(*OpenSqliteMapStore(path, {}));
    (void)store->CreateMap("bench", StLuciaMap());
    writer = std::move(*store->OpenWriter("bench", map));
    GrowFrames(map, frames);
  }
  ~BenchMap() {
    writer.reset();
    store.reset();
    if (!keep) RemoveDatabase(path);
  }
  std::string path;
  bool keep = false;
  std::unique_ptr<MapStore> store;
  Map map{StLuciaMap()};
  std::unique_ptr<MapWriter> writer;
};

// Grows map `name` of `store` by `batch` new-ground frames per iteration, committing each
// batch as `session`'s.
void CommitFrames(benchmark::State& state, MapStore& store, const std::string& name, uint32_t session, int64_t batch) {
  Map map(StLuciaMap());
  auto writer = std::move(*store.OpenWriter(name, map));
  ExperienceCursor cursor;
  std::mt19937 rng(1);
  std::vector<uint8_t> cells(600);
  FrameResult result;
  uint64_t frame = 0;
  for (auto _ : state) {
    for (int64_t i = 0; i < batch; ++i) {
      GrowOneFrame(map, cursor, rng, cells, result);
      writer->Record(session, frame++, result);
    }
    if (absl::Status s = writer->Commit(map); !s.ok()) {
      state.SkipWithError(std::string(s.message()).c_str());
      break;
    }
  }
  state.SetItemsProcessed(state.iterations() * batch);
}

// Write-through: every frame creates a landmark, an experience and a link; frames are
// committed one at a time (range 1 = 1) or in groups, as a server commits the frames queued
// behind one another before replying to them.
void BM_StoreCommitFrame(benchmark::State& state) {
  const std::string path = BenchPath("commit.db");
  RemoveDatabase(path);
  OpenOptions options;
  options.store.set_synchronous(state.range(0) == 0 ? StoreOptions::SYNCHRONOUS_NORMAL
                                                    : StoreOptions::SYNCHRONOUS_FULL);
  auto store = std::move(*OpenSqliteMapStore(path, options));
  (void)store->CreateMap("bench", StLuciaMap());
  const uint32_t session =
      store->OpenSession("bench", "bench", SessionMode::kMapping, false, /*write_access=*/true)->session.id;
  const int64_t batch = state.range(1);
  CommitFrames(state, *store, "bench", session, batch);
  state.SetLabel(
      absl::StrCat(state.range(0) == 0 ? "synchronous=NORMAL" : "synchronous=FULL", ", ", batch, " frames per commit"));
  store.reset();
  RemoveDatabase(path);
}
BENCHMARK(BM_StoreCommitFrame)->Args({0, 1})->Args({1, 1})->Args({0, 16})->Args({1, 16})->Unit(benchmark::kMicrosecond)->UseRealTime();

// The same on the PostgreSQL store, over TCP to the database that
// RATSLAM_BENCH_POSTGRES_URI names (scripts/scale-out-bench.sh starts one); skipped
// without it. Each commit also checks the writer's lease (docs/scale-out.md).
void BM_StoreCommitFramePostgres(benchmark::State& state) {
  const char* uri = std::getenv("RATSLAM_BENCH_POSTGRES_URI");
  if (uri == nullptr || *uri == '\0') {
    state.SkipWithError("set RATSLAM_BENCH_POSTGRES_URI to a PostgreSQL database to measure its store");
    return;
  }
  v1::PostgresqlOptions options;
  options.set_uri(uri);
  absl::StatusOr<std::unique_ptr<MapStore>> store = OpenPostgresMapStore(options);
  if (!store.ok()) {
    state.SkipWithError(std::string(store.status().message()).c_str());
    return;
  }
  const std::string name = absl::StrCat("bench-", getpid(), "-", state.range(0));
  (void)(*store)->CreateMap(name, StLuciaMap());
  const uint32_t session =
      (*store)->OpenSession(name, "bench", SessionMode::kMapping, false, /*write_access=*/true)->session.id;
  const int64_t batch = state.range(0);
  CommitFrames(state, **store, name, session, batch);
  state.SetLabel(absl::StrCat("synchronous_commit=on, ", batch, " frames per commit"));
  (void)(*store)->CloseSession(name, session, nullptr, true);
  (void)(*store)->DeleteMap(name);
}
BENCHMARK(BM_StoreCommitFramePostgres)->Arg(1)->Arg(16)->Unit(benchmark::kMicrosecond)->UseRealTime();

// A checkpoint after relaxation moved the poses: one UPDATE per moved experience. The
// graph is a chain closed into a loop with a link that disagrees by metres, so each
// relaxation moves every experience.
void BM_StoreCheckpointMovedPoses(benchmark::State& state) {
  const std::string path = BenchPath("checkpoint.db");
  BenchMap bench(path, state.range(0));
  Map& map = bench.map;
  auto& writer = bench.writer;
  Link closure;
  closure.from = map.graph().size() - 1;
  closure.to = 0;
  closure.d = 5;
  closure.kind = LinkKind::kLoopClosure;
  (void)map.mutable_graph().AddLink(closure);
  (void)writer->Commit(map);
  for (auto _ : state) {
    state.PauseTiming();
    map.mutable_graph().Relax(20, 0.5);
    state.ResumeTiming();
    if (absl::Status s = writer->Checkpoint(map, {}); !s.ok()) {
      state.SkipWithError(std::string(s.message()).c_str());
      break;
    }
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_StoreCheckpointMovedPoses)->Arg(1000)->Arg(10000)->Unit(benchmark::kMillisecond)->UseRealTime();

// Opening a map: from a closed database to the engine's Map in memory.
void BM_StoreOpenMap(benchmark::State& state) {
  const std::string path = BenchPath("open.db");
  RemoveDatabase(path);
  {
    BenchMap bench(path, state.range(0));
    bench.keep = true;
    if (absl::Status s = bench.writer->Commit(bench.map); !s.ok()) {
      state.SkipWithError(std::string(s.message()).c_str());
      return;
    }
  }
  size_t templates = 0;
  for (auto _ : state) {
    auto store = std::move(*OpenSqliteMapStore(path, {}));
    absl::StatusOr<std::unique_ptr<Map>> map = store->LoadMap("bench");
    if (!map.ok()) {
      state.SkipWithError(std::string(map.status().message()).c_str());
      break;
    }
    templates = (*map)->templates().size();
  }
  state.counters["templates"] = static_cast<double>(templates);
  state.counters["file_MiB"] = static_cast<double>(fs::file_size(path)) / (1024.0 * 1024.0);
  RemoveDatabase(path);
}
BENCHMARK(BM_StoreOpenMap)->Arg(10000)->Arg(100000)->Unit(benchmark::kMillisecond)->Iterations(3);

}  // namespace
}  // namespace ratslam::storage
