// Local view matching on real views: how the cost of a frame grows with the map.
//
//   build/bench/ratslam-bench --benchmark_filter=Nordland
//
// Templates are the views of Nordland frames seen through crops shifted by 1..14 image
// columns (the camera a little to the side: real texture, distinct templates), up to
// 100,000 (7,152 frames of both seasons per crop). Each iteration matches 64 views taken
// from across the route against the whole store,
// with the one-threshold Nordland settings (config/nordland_one_threshold.pbtxt). The
// exact pruning (region-sum bound, early exit) makes the cost grow far slower than the map
// on such data; compare BM_LocalViewMatch, where nothing can be pruned.
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_format.h"
#include "benchmark/benchmark.h"
#include "core/local_view.h"
#include "core/sad_scan.h"
#include "core/view_preprocessor.h"

#ifndef RATSLAM_SHARED_DATA_DIR
#define RATSLAM_SHARED_DATA_DIR "../shared/data"
#endif

namespace ratslam {
namespace {

constexpr int kFrames = 3576;  // per season
constexpr int kShifts = 15;    // crops 0..14 columns to the right

LocalViewOptions NordlandOptions(int crop_shift) {
  LocalViewOptions o;
  o.set_template_x_size(32);
  o.set_template_y_size(16);
  o.set_vt_shift_match(2);
  o.set_vt_step_match(1);
  o.set_vt_match_threshold(0.05);
  o.set_image_crop_x_min(crop_shift);
  o.set_image_crop_x_max(64 - kShifts + crop_shift);
  return o;
}

// Every view, lazily: [shift][season * kFrames + frame]; empty without the dataset.
const std::vector<std::vector<std::vector<uint8_t>>>& Views() {
  static const auto* views = [] {
    auto* out = new std::vector<std::vector<std::vector<uint8_t>>>();
    const std::string root = std::string(RATSLAM_SHARED_DATA_DIR) + "/nordland/";
    if (!std::filesystem::exists(root + "summer")) return out;
    std::vector<cv::Mat> images;
    for (const char* season : {"summer", "winter"}) {
      for (int i = 1; i <= kFrames; ++i) {
        images.push_back(cv::imread(absl::StrFormat("%s%s/images-%05d.png", root, season, i * 10), cv::IMREAD_COLOR));
      }
    }
    out->resize(kShifts);
    for (int s = 0; s < kShifts; ++s) {
      ViewPreprocessor p(NordlandOptions(s));
      for (const cv::Mat& m : images) {
        std::vector<uint8_t> cells(static_cast<size_t>(p.cell_count()));
        if (!m.empty()) {
          (void)p.Process(ImageView{m.data, m.cols, m.rows, static_cast<int>(m.step[0]), PixelFormat::kBgr8}, cells);
        }
        (*out)[static_cast<size_t>(s)].push_back(std::move(cells));
      }
    }
    return out;
  }();
  return *views;
}

// range(0) templates; range(1) 0: the queries' places are in the map (a revisit: the same
// frames through other crops), 1: they are not (summer templates only, winter queries:
// new ground, the harder case for pruning).
void BM_LocalViewNordland(benchmark::State& state) {
  const auto& views = Views();
  if (views.empty()) {
    state.SkipWithError("no Nordland data at " RATSLAM_SHARED_DATA_DIR "/nordland");
    return;
  }
  const LocalViewOptions options = NordlandOptions(0);
  LocalViewMatcher matcher(options);
  TemplateStore store(matcher.cell_count());
  const size_t per_shift = views[0].size();
  const size_t count = static_cast<size_t>(state.range(0));
  store.Reserve(static_cast<uint32_t>(count));
  const bool novel = state.range(1) != 0;
  // Revisits: every frame of both seasons per crop; new ground: summer frames only.
  const size_t per_crop = novel ? kFrames : per_shift;
  if (count > per_crop * (views.size() - 1)) {
    state.SkipWithError("more templates than the shifted crops of the dataset give");
    return;
  }
  for (size_t i = 0; i < count; ++i) {
    const auto& cells = views[1 + i / per_crop][i % per_crop];  // shifted crops: never the query itself
    store.Add(cells, matcher.Bounds(cells));
  }
  std::vector<const std::vector<uint8_t>*> queries;
  for (int q = 0; q < 64; ++q) {
    const size_t frame = static_cast<size_t>(q) * (kFrames / 64);
    queries.push_back(&views[0][novel ? kFrames + frame : frame]);
  }
  size_t matched = 0;
  for (auto _ : state) {
    for (const auto* view : queries) {
      const BestMatch best = matcher.FindBest(store, *view);
      matched += best.found;
      benchmark::DoNotOptimize(best);
    }
  }
  const double frames = static_cast<double>(state.iterations()) * static_cast<double>(queries.size());
  state.counters["us_per_frame"] =
      benchmark::Counter(frames * 1e-6, benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.counters["ns_per_template"] = benchmark::Counter(frames * static_cast<double>(count) * 1e-9,
                                                         benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.counters["matched"] = static_cast<double>(matched) / frames;
  state.SetLabel(ScanTarget());
}
BENCHMARK(BM_LocalViewNordland)
    ->ArgsProduct({{1000, 2000, 5000, 10000, 20000, 50000, 100000}, {0}})
    ->ArgsProduct({{1000, 2000, 5000, 10000, 20000, 50000}, {1}})
    ->ArgNames({"templates", "novel"})
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace ratslam
