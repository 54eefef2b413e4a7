// Place recognition's cost as the map grows: one localisation frame with a sequence of
// history (describe, distances to every place, enhancement, the sequence over every run,
// the uniqueness test) at 1k, 10k and 100k places, and one Localize of ten images at
// 100k, of 32x16 descriptors; the bytes a place costs in memory are reported as a
// counter. The budget: a localisation stream at 10k places >= 1000 frames/s on
// one core.
#include <benchmark/benchmark.h>

#include <cstdint>
#include <random>
#include <vector>

#include "core/engine.h"
#include "core/place_index.h"
#include "core/place_sequence.h"

namespace ratslam {
namespace {

constexpr int kX = 32, kY = 16;

struct PlaceMap {
  PlaceIndex index{kX * kY};
  ExperienceGraph graph;
  std::vector<std::vector<uint8_t>> views;

  explicit PlaceMap(int places) {
    std::mt19937 rng(1);
    const int experiences = places / 10 + 1;
    for (int e = 0; e < experiences; ++e) graph.AddExperience(Experience{});
    std::vector<uint8_t> view(kX * kY), d(kX * kY);
    const PlaceDescriber describer(kX, kY, 8);
    index.Reserve(static_cast<uint32_t>(places));
    for (int i = 0; i < places; ++i) {
      for (uint8_t& c : view) c = static_cast<uint8_t>(rng() % 256);
      if (i % 997 == 0) views.push_back(view);  // some to be seen again
      describer.Describe(view, d);
      index.Add(d, Place{static_cast<uint32_t>(i / 10), static_cast<uint32_t>(i / 50000), static_cast<double>(i)});
    }
  }
};

void BM_PlaceLocaliseFrame(benchmark::State& state) {
  const PlaceMap map(static_cast<int>(state.range(0)));
  RatSlamOptions options;
  PlaceSequenceMatcher matcher(options.place_recognition());
  const PlaceDescriber describer(kX, kY, 8);
  PlaceHistory history;
  std::vector<uint8_t> d(kX * kY);
  PlaceMatch match;
  size_t k = 0;
  for (auto _ : state) {
    describer.Describe(map.views[k++ % map.views.size()], d);
    matcher.Observe(map.index, d, 1.0, history);
    matcher.Match(map.index, map.graph, history, &match);
    benchmark::DoNotOptimize(match.confidence);
  }
  state.counters["frames/s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["bytes/place"] = static_cast<double>(map.index.bytes()) / static_cast<double>(map.index.size());
}
BENCHMARK(BM_PlaceLocaliseFrame)->Arg(1000)->Arg(10000)->Arg(100000)->Unit(benchmark::kMicrosecond);

// A Localize call's work on the worker: ten views recognised as one sequence (the views
// are preprocessed already, as the handler does before it).
void BM_PlaceLocalizeCall(benchmark::State& state) {
  RatSlamOptions options;
  options.mutable_local_view()->set_template_x_size(kX);
  options.mutable_local_view()->set_template_y_size(kY);
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(options);
  if (!engine.ok()) {
    state.SkipWithError("engine");
    return;
  }
  // The places as mapping lays them, written straight into a map: the landmarks and the
  // graph's links do not enter a Localize's place work.
  std::unique_ptr<Map> map = (*engine)->NewMap();
  std::mt19937 rng(3);
  std::vector<uint8_t> view(kX * kY), d(kX * kY);
  const PlaceDescriber describer(kX, kY, 8);
  for (int64_t i = 0; i < state.range(0); ++i) {
    if (i % 10 == 0) map->mutable_graph().AddExperience(Experience{});
    for (uint8_t& c : view) c = static_cast<uint8_t>(rng() % 256);
    describer.Describe(view, d);
    map->AddPlace(d, Place{map->graph().size() - 1, 0, static_cast<double>(i)});
  }
  std::vector<std::vector<uint8_t>> views(10, std::vector<uint8_t>(kX * kY));
  for (auto& v : views)
    for (uint8_t& c : v) c = static_cast<uint8_t>(rng() % 256);
  std::vector<std::span<const uint8_t>> spans(views.begin(), views.end());
  std::vector<double> moved(10, 1.0);
  PlaceMatch match;
  for (auto _ : state) {
    benchmark::DoNotOptimize((*engine)->RecognizePlace(*map, spans, moved, &match).ok());
    benchmark::DoNotOptimize(RankPlaces(map->places(), (*engine)->place_scores(), 10, 5));
  }
  state.counters["places"] = static_cast<double>(map->places().size());
}
BENCHMARK(BM_PlaceLocalizeCall)->Arg(100000)->Unit(benchmark::kMillisecond)->Iterations(5);

}  // namespace
}  // namespace ratslam
