#include "eval/sweep.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <thread>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/engine.h"
#include "core/view_preprocessor.h"
#include "core/visual_odometry.h"

namespace ratslam::eval {

absl::StatusOr<CachedFrames> CacheFrames(const RatSlamOptions& options, Dataset& dataset, bool progress) {
  ViewPreprocessor preprocessor(options.local_view());
  VisualOdometry visual_odometry(options.visual_odometry());
  VisualOdometryState vo_state;
  CachedFrames cache;
  cache.cells = static_cast<size_t>(preprocessor.cell_count());
  cache.views.resize(cache.cells * dataset.size());
  const bool tty = isatty(STDERR_FILENO);
  DatasetFrame frame;
  for (size_t i = 0; i < dataset.size(); ++i) {
    if (absl::Status s = dataset.Read(i, &frame); !s.ok()) return s;
    const ImageView image = frame.view();
    std::span<uint8_t> cells(cache.views.data() + i * cache.cells, cache.cells);
    if (absl::Status s = preprocessor.Process(image, cells); !s.ok()) {
      return absl::Status(s.code(), absl::StrCat(frame.name, ": ", s.message()));
    }
    if (frame.odometry) {
      cache.odometry.push_back(*frame.odometry);
    } else {
      if (absl::Status s = visual_odometry.CheckImage(image); !s.ok()) {
        return absl::Status(s.code(), absl::StrCat(frame.name, ": ", s.message()));
      }
      const double dt = i == 0 ? 0.0 : frame.timestamp - cache.stamps.back();
      cache.odometry.push_back(visual_odometry.Process(image, dt, vo_state));
    }
    cache.stamps.push_back(frame.timestamp);
    cache.truth.push_back(frame.truth);
    if (progress && (i + 1) % 100 == 0) {
      std::fprintf(stderr, tty ? "\rdecoding %zu/%zu frames" : "decoding %zu/%zu frames\n", i + 1, dataset.size());
    }
  }
  if (progress && tty) std::fprintf(stderr, "\r%60s\r", "");
  return cache;
}

absl::StatusOr<RunResult> RunCached(const RatSlamOptions& options, const CachedFrames& frames) {
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(options);
  if (!engine.ok()) return engine.status();
  std::unique_ptr<Map> map = (*engine)->NewMap();
  Agent agent = (*engine)->NewAgent();
  RunResult run;
  run.frames.reserve(frames.stamps.size());
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 0; i < frames.stamps.size(); ++i) {
    Frame input;
    input.timestamp = frames.stamps[i];
    input.view = std::span<const uint8_t>(frames.views.data() + i * frames.cells, frames.cells);
    input.odometry = frames.odometry[i];
    FrameRecord record;
    record.index = i;
    record.timestamp = frames.stamps[i];
    record.truth = frames.truth[i];
    if (absl::Status s = (*engine)->Step(*map, agent, input, &record.result); !s.ok()) return s;
    if (record.result.new_experience) {
      run.experience_truth.resize(*record.result.new_experience + 1);
      run.experience_truth[*record.result.new_experience] = frames.truth[i];
    }
    run.frames.push_back(std::move(record));
  }
  run.engine_seconds = run.wall_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  run.map = std::move(map);
  return run;
}

absl::StatusOr<std::vector<double>> ParseRange(const std::string& text) {
  std::vector<std::string> parts = absl::StrSplit(text, ':');
  std::vector<double> numbers;
  for (const std::string& p : parts) {
    double v;
    if (!absl::SimpleAtod(p, &v) || !std::isfinite(v)) {
      return absl::InvalidArgumentError(absl::StrCat("\"", text, "\" is not a number or a range A:B:STEP"));
    }
    numbers.push_back(v);
  }
  if (numbers.size() == 1) return numbers;
  if (numbers.size() != 3 || !(numbers[2] > 0) || numbers[1] < numbers[0]) {
    return absl::InvalidArgumentError(absl::StrCat("\"", text, "\" is not a range A:B:STEP with A <= B and STEP > 0"));
  }
  std::vector<double> values;
  for (int k = 0;; ++k) {
    const double v = std::round((numbers[0] + k * numbers[2]) * 1e9) / 1e9;  // no 0.30000000000000004
    if (v > numbers[1] + numbers[2] * 1e-6) break;
    values.push_back(v);
    if (values.size() > 10000) return absl::InvalidArgumentError(absl::StrCat("\"", text, "\" has too many steps"));
  }
  return values;
}

absl::StatusOr<std::vector<SweepPoint>> RunSweep(const RatSlamOptions& base, const CachedFrames& frames,
                                                 const SweepOptions& options) {
  std::vector<SweepPoint> points;
  for (double s_c : options.s_c) {
    for (double s_m : options.s_m) {
      if (s_m <= s_c + 1e-12) points.push_back({s_c, std::min(s_m, s_c), {}});
    }
  }
  if (points.empty()) return absl::InvalidArgumentError("no pair of thresholds with s_m <= s_c");
  for (const SweepPoint& p : points) {
    RatSlamOptions o = base;
    o.mutable_local_view()->set_vt_create_threshold(p.s_c);
    o.mutable_local_view()->set_vt_recognize_threshold(p.s_m);
    if (absl::Status s = ValidateOptions(o); !s.ok()) return s;
  }
  const int threads =
      options.threads > 0 ? options.threads : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  std::atomic<size_t> next{0}, done{0};
  std::mutex mutex;
  absl::Status failure;
  const bool tty = isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  auto worker = [&] {
    for (size_t k = next++; k < points.size(); k = next++) {
      RatSlamOptions o = base;
      o.mutable_local_view()->set_vt_create_threshold(points[k].s_c);
      o.mutable_local_view()->set_vt_recognize_threshold(points[k].s_m);
      absl::StatusOr<RunResult> run = RunCached(o, frames);
      if (run.ok()) points[k].summary = Summarise(*run->map, *run, options.alignment);  // each k by one thread
      std::lock_guard<std::mutex> lock(mutex);
      if (!run.ok()) {
        failure = run.status();
        next = points.size();
        return;
      }
      const size_t finished = ++done;
      if (options.progress) {
        const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        const double left = elapsed / static_cast<double>(finished) * static_cast<double>(points.size() - finished);
        std::fprintf(stderr, tty ? "\rsweep %zu/%zu runs, %.0f s left   " : "sweep %zu/%zu runs, %.0f s left\n",
                     finished, points.size(), left);
        if (tty && finished == points.size()) std::fprintf(stderr, "\n");
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(worker);
  for (std::thread& t : pool) t.join();
  if (!failure.ok()) return failure;
  return points;
}

absl::Status WriteSweepCsv(const std::vector<SweepPoint>& points, const std::string& path) {
  std::ofstream out(path);
  if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path));
  out << "s_c,s_m,landmarks,experiences,links,loop_closures,frames_without_landmark,map_bytes,"
         "ate_rmse,ate_mean,ate_median,ate_max,map_ate_mean,odometry_ate_mean,seconds\n";
  auto ate = [](const std::optional<AteResult>& a, double AteResult::*field) {
    return a ? absl::StrFormat("%.6f", (*a).*field) : std::string();
  };
  for (const SweepPoint& p : points) {
    const RunSummary& s = p.summary;
    out << absl::StrFormat("%.6g,%.6g,%zu,%zu,%zu,%zu,%zu,%zu,", p.s_c, p.s_m, s.landmarks, s.experiences, s.links,
                           s.loop_closures, s.frames_without_landmark, s.map_bytes)
        << ate(s.ate, &AteResult::rmse) << ',' << ate(s.ate, &AteResult::mean) << ','
        << ate(s.ate, &AteResult::median) << ',' << ate(s.ate, &AteResult::max) << ','
        << ate(s.map_ate, &AteResult::mean) << ',' << ate(s.odometry_ate, &AteResult::mean) << ','
        << absl::StrFormat("%.3f", s.engine_seconds) << '\n';
  }
  out.flush();
  if (!out) return absl::DataLossError(absl::StrCat("writing ", path, " failed"));
  return absl::OkStatus();
}

}  // namespace ratslam::eval
