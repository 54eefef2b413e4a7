// ratslam-bench: Google Benchmark programs for the engine's hot paths.
//
//   build/bench/ratslam-bench [--benchmark_filter=REGEX]
//
// Speed targets live here, never in unit tests (docs/performance.md will collect them).
#include <random>
#include <vector>

#include "absl/strings/str_cat.h"
#include "benchmark/benchmark.h"
#include "core/adaptive_thresholds.h"
#include "core/angles.h"
#include "core/engine.h"
#include "core/experience_cursor.h"
#include "core/experience_map.h"
#include "core/local_view.h"
#include "core/pose_cells.h"
#include "core/sad_scan.h"
#include "core/scan_pool.h"
#include "core/view_preprocessor.h"
#include "hwy/targets.h"
#include "sim/sim.h"

namespace ratslam {
namespace {

LocalViewOptions StLucia() {
  LocalViewOptions o;
  o.set_template_x_size(60);
  o.set_template_y_size(10);
  o.set_vt_shift_match(5);
  o.set_vt_step_match(1);
  o.set_vt_match_threshold(0.085);
  return o;
}

LocalViewOptions IRat() {
  LocalViewOptions o;
  o.set_template_x_size(60);
  o.set_template_y_size(20);
  o.set_vt_shift_match(4);
  o.set_vt_step_match(1);
  o.set_vt_match_threshold(0.03);
  return o;
}

LocalViewOptions Oxford() {
  LocalViewOptions o;
  o.set_template_x_size(60);
  o.set_template_y_size(10);
  o.set_vt_panoramic(true);
  o.set_vt_shift_match(25);
  o.set_vt_step_match(5);
  o.set_vt_match_threshold(0.054);
  return o;
}

// `count` templates of uniform noise, and a view of the same.
struct NoiseTemplates {
  TemplateStore store;
  std::vector<uint8_t> view;
};
NoiseTemplates MakeNoiseTemplates(const LocalViewMatcher& matcher, int64_t count) {
  NoiseTemplates out{TemplateStore(matcher.cell_count()),
                     std::vector<uint8_t>(static_cast<size_t>(matcher.cell_count()))};
  std::mt19937 rng(1);
  out.store.Reserve(static_cast<uint32_t>(count));
  for (int64_t i = 0; i < count; ++i) {
    for (auto& c : out.view) c = static_cast<uint8_t>(rng() % 256);
    out.store.Add(out.view, matcher.Bounds(out.view));
  }
  for (auto& c : out.view) c = static_cast<uint8_t>(rng() % 256);
  return out;
}

// Inverted rate of (templates x frames) / 1e9: nanoseconds per template per frame.
void CountNsPerTemplate(benchmark::State& state) {
  state.counters["ns_per_template"] =
      benchmark::Counter(static_cast<double>(state.range(0)) * static_cast<double>(state.iterations()) * 1e-9,
                         benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.SetLabel(ScanTarget());
}

// The worst case: a novel view that passes every template's pre-filter, so each template
// is compared at every offset until its sum passes the threshold. Templates and the view
// are uniform noise (equal means). The settings are those of config/stlucia.pbtxt,
// config/irat.pbtxt and config/oxford_newcollege.pbtxt.
void BM_LocalViewMatch(benchmark::State& state, LocalViewOptions options) {
  const LocalViewMatcher matcher(options);
  const NoiseTemplates noise = MakeNoiseTemplates(matcher, state.range(0));
  for (auto _ : state) {
    BestMatch best = matcher.FindBest(noise.store, noise.view);
    benchmark::DoNotOptimize(best);
  }
  CountNsPerTemplate(state);
}

// The same search split over threads (local_view.vt_scan_threads): the same result; on
// this 2-core machine the gain for large maps is bounded by the second core.
void BM_LocalViewScanPool(benchmark::State& state, LocalViewOptions options) {
  const LocalViewMatcher matcher(options);
  const NoiseTemplates noise = MakeNoiseTemplates(matcher, state.range(0));
  ScanPool pool(static_cast<int>(state.range(1)));
  for (auto _ : state) {
    BestMatch best = matcher.FindBest(noise.store, noise.view, &pool);
    benchmark::DoNotOptimize(best);
  }
  CountNsPerTemplate(state);
}
BENCHMARK_CAPTURE(BM_LocalViewScanPool, stlucia, StLucia())
    ->Args({10000, 2})
    ->Args({100000, 2})
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime();

BENCHMARK_CAPTURE(BM_LocalViewMatch, stlucia, StLucia())
    ->Arg(1000)
    ->Arg(10000)
    ->Arg(100000)
    ->Unit(benchmark::kMicrosecond);
// The worst case on every instruction set Highway built and this machine runs, not only on
// the best one that dispatch picks: the label names the one measured.
const bool kLocalViewOnEveryTargetRegistered = [] {
  for (const int64_t target : hwy::SupportedAndGeneratedTargets()) {
    for (const auto& [name, options] : {std::pair{"stlucia", StLucia()}, std::pair{"oxford", Oxford()}}) {
      benchmark::RegisterBenchmark(
          absl::StrCat("BM_LocalViewMatchOnTarget/", name, "/", hwy::TargetName(target)).c_str(),
          [target, options = options](benchmark::State& state) {
            hwy::SetSupportedTargetsForTest(target);
            BM_LocalViewMatch(state, options);
            hwy::SetSupportedTargetsForTest(0);
          })
          ->Arg(10000)
          ->Unit(benchmark::kMicrosecond);
    }
  }
  return true;
}();

BENCHMARK_CAPTURE(BM_LocalViewMatch, irat, IRat())->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_LocalViewMatch, oxford, Oxford())
    ->Arg(1000)
    ->Arg(10000)
    ->Arg(100000)
    ->Unit(benchmark::kMicrosecond);

// What adaptive thresholds add to a mapping frame: the view compared with
// vt_adaptive.samples_per_frame landmarks (exactly, every offset), the histogram updated and
// the thresholds recomputed. It does not grow with the map.
void BM_AdaptiveObserve(benchmark::State& state, LocalViewOptions options) {
  options.clear_vt_match_threshold();
  options.set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_ADAPTIVE);
  const LocalViewMatcher matcher(options);
  const NoiseTemplates noise = MakeNoiseTemplates(matcher, state.range(0));
  AdaptiveThresholds thresholds(options);
  for (auto _ : state) {
    thresholds.Observe(matcher, noise.store, noise.view);
    benchmark::DoNotOptimize(thresholds.thresholds());
  }
}
BENCHMARK_CAPTURE(BM_AdaptiveObserve, stlucia, StLucia())->Arg(1000)->Arg(100000)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_AdaptiveObserve, oxford, Oxford())->Arg(1000)->Unit(benchmark::kMicrosecond);

void BM_PoseCellStep(benchmark::State& state) {
  PoseCellOptions o;
  o.set_pc_dim_xy(static_cast<int>(state.range(0)));
  PoseCellNetwork net(o);
  PoseCellState s = net.InitialState();
  for (int i = 0; i < 20; ++i) net.Step(s, 0.3, 0.02);  // a settled packet
  for (auto _ : state) {
    net.Step(s, 0.3, 0.02);
    benchmark::DoNotOptimize(s.best_x);
  }
}
BENCHMARK(BM_PoseCellStep)->Arg(21)->Arg(30)->Unit(benchmark::kMicrosecond);

// A chain of `count` experiences 1 m apart, turning slightly, with a loop closure back
// 498 experiences every 500.
ExperienceGraph ChainWithLoops(int64_t count) {
  ExperienceGraph graph;
  ExperienceCursor cursor;
  std::optional<uint32_t> link;
  for (int64_t i = 0; i < count; ++i) {
    cursor.Integrate({1.0, 0.0126}, 1.0);
    CreateExperienceAtCursor(graph, cursor, 0, 0, 0, 0, &link);
    if (i % 500 == 499) LinkCursorTo(graph, cursor, static_cast<uint32_t>(i - 498), 0);
  }
  return graph;
}

// One full relaxation (exp_loops passes) of the chain.
void BM_Relax(benchmark::State& state) {
  ExperienceGraph graph = ChainWithLoops(state.range(0));
  for (auto _ : state) {
    graph.Relax(20, 0.5);
    benchmark::DoNotOptimize(graph.experience(0).x);
  }
}
BENCHMARK(BM_Relax)->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMillisecond);

// A survey of an area, row after row (each row 500 experiences, driven the other way from
// the last), with a closure link every 37 experiences (KITTI 00's rate: 48 closure links
// in 1,755 experiences) to the experience beside it in the row before: loops that share
// sides, as on a street grid, where the chain above has separate ones.
ExperienceGraph SurveyRows(int64_t count) {
  constexpr uint32_t kRow = 500;
  ExperienceGraph graph;
  for (int64_t i = 0; i < count; ++i) {
    const auto id = static_cast<uint32_t>(i);
    const uint32_t row = id / kRow, along = id % kRow;
    Experience e;
    e.x = row % 2 == 0 ? along : kRow - 1 - along, e.y = 10.0 * row, e.th = row % 2 == 0 ? 0 : kPi;
    graph.AddExperience(e);
    auto link = [&](uint32_t from, double heading) {
      Link l;
      l.from = from, l.to = id, l.d = 1.0, l.heading = heading, l.facing = 0.002;
      graph.AddLink(l);
    };
    if (id > 0) link(id - 1, 0.01);
    if (row > 0 && along % 37 == 36) link((row - 1) * kRow + (kRow - 1 - along), kPi / 2);
  }
  return graph;
}

// The least-squares solve (experience_map.exp_solver: SOLVER_LEAST_SQUARES), which runs
// once per new closure link instead of relaxation after every experience: on the chain of
// separate loops and on the survey's shared ones.
void BM_SolveLeastSquares(benchmark::State& state) {
  ExperienceGraph graph = state.range(1) == 0 ? ChainWithLoops(state.range(0)) : SurveyRows(state.range(0));
  for (auto _ : state) {
    graph.SolveLeastSquares();
    benchmark::DoNotOptimize(graph.experience(0).x);
  }
}
BENCHMARK(BM_SolveLeastSquares)
    ->ArgNames({"experiences", "survey"})
    ->ArgsProduct({{1000, 10000, 100000}, {0, 1}})
    ->Unit(benchmark::kMillisecond);

// Relaxation of the region around the newest experience (experience_map.exp_relax_experiences),
// on the chain of separate loops and on the survey's shared ones: the same cost however
// large the graph.
void BM_RelaxAround(benchmark::State& state) {
  ExperienceGraph graph = state.range(1) == 0 ? ChainWithLoops(state.range(0)) : SurveyRows(state.range(0));
  const uint32_t newest = graph.size() - 1;
  for (auto _ : state) {
    graph.RelaxAround(newest, static_cast<uint32_t>(state.range(2)), 20, 0.5);
    benchmark::DoNotOptimize(graph.experience(newest).x);
  }
}
BENCHMARK(BM_RelaxAround)
    ->ArgNames({"experiences", "survey", "region"})
    ->ArgsProduct({{1000, 10000, 100000}, {0, 1}, {256, 1024}})
    ->Unit(benchmark::kMicrosecond);

void BM_Preprocess640x480(benchmark::State& state) {
  LocalViewOptions o = StLucia();
  o.set_vt_patch_normalise(static_cast<int>(state.range(0)));
  ViewPreprocessor p(o);
  std::vector<uint8_t> image(640 * 480);
  std::mt19937 rng(2);
  for (auto& v : image) v = static_cast<uint8_t>(rng() % 256);
  const ImageView view{image.data(), 640, 480, 640, PixelFormat::kGray8};
  std::vector<uint8_t> cells(600);
  for (auto _ : state) {
    benchmark::DoNotOptimize(p.Process(view, cells));
  }
}
BENCHMARK(BM_Preprocess640x480)->Arg(0)->Arg(2)->Unit(benchmark::kMicrosecond);

// The whole engine on the simulated loop route, images rendered beforehand.
void BM_EngineSimulatedLoop(benchmark::State& state) {
  sim::LoopSequenceOptions so;
  so.laps = 2;
  const sim::Simulation sequence = sim::MakeLoopSimulation(so);
  std::vector<std::vector<uint8_t>> images(sequence.size());
  for (size_t i = 0; i < sequence.size(); ++i) sequence.Render(i, images[i]);
  RatSlamOptions options;
  options.mutable_local_view()->set_template_x_size(40);
  options.mutable_local_view()->set_template_y_size(15);
  options.mutable_local_view()->set_vt_shift_match(4);
  options.mutable_pose_cells()->set_pc_dim_xy(30);
  options.mutable_pose_cells()->set_pc_cell_x_size(2);
  for (auto _ : state) {
    auto engine = std::move(*Engine::Create(options));
    auto map = engine->NewMap();
    Agent agent = engine->NewAgent();
    for (size_t i = 0; i < sequence.size(); ++i) {
      Frame f;
      f.timestamp = sequence.truth(i).t;
      f.image = ImageView{images[i].data(), 160, 60, 160, PixelFormat::kGray8};
      f.odometry = sequence.odometry(i);
      FrameResult r;
      benchmark::DoNotOptimize(engine->Step(*map, agent, f, &r));
    }
  }
  state.counters["frames_per_s"] = benchmark::Counter(
      static_cast<double>(sequence.size()) * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_EngineSimulatedLoop)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace ratslam

BENCHMARK_MAIN();
