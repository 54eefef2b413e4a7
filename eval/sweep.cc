#include "eval/sweep.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <thread>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "common/mutex.h"
#include "common/status_macros.h"
#include "core/engine.h"
#include "core/view_preprocessor.h"
#include "core/visual_odometry.h"

namespace ratslam::eval {

absl::StatusOr<CachedFrames> CacheFrames(const RatSlamOptions& options, dataset::Dataset& dataset, bool progress) {
  ViewPreprocessor preprocessor(options.local_view());
  VisualOdometry visual_odometry(options.visual_odometry());
  VisualOdometryState vo_state;
  CachedFrames cache;
  cache.truth_is_position = dataset.truth_is_position();
  cache.cells = static_cast<size_t>(preprocessor.cell_count());
  cache.views.resize(cache.cells * dataset.size());
  const bool tty = isatty(STDERR_FILENO);
  dataset::DatasetFrame frame;
  for (size_t i = 0; i < dataset.size(); ++i) {
    RATSLAM_RETURN_IF_ERROR(dataset.Read(i, &frame));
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
    // On a terminal, a line that counts up; in a log, one line at the end.
    if (progress && tty && (i + 1) % 100 == 0) std::fprintf(stderr, "\rdecoding %zu/%zu frames", i + 1, dataset.size());
  }
  if (progress && tty) std::fprintf(stderr, "\r%60s\r", "");
  if (progress && !tty) std::fprintf(stderr, "decoded %zu frames\n", dataset.size());
  return cache;
}

absl::StatusOr<RunResult> RunCached(const RatSlamOptions& options, const CachedFrames& frames,
                                    const std::vector<Odometry>* odometry) {
  if (odometry != nullptr && odometry->size() != frames.stamps.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("odometry for ", odometry->size(), " frames, not ", frames.stamps.size()));
  }
  const std::vector<Odometry>& velocities = odometry != nullptr ? *odometry : frames.odometry;
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(options);
  if (!engine.ok()) return engine.status();
  std::unique_ptr<Map> map = (*engine)->NewMap();
  Agent agent = (*engine)->NewAgent();
  RunResult run;
  run.truth_is_position = frames.truth_is_position;
  run.frames.reserve(frames.stamps.size());
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 0; i < frames.stamps.size(); ++i) {
    Frame input;
    input.timestamp = frames.stamps[i];
    input.view = std::span<const uint8_t>(frames.views.data() + i * frames.cells, frames.cells);
    input.odometry = velocities[i];
    FrameRecord record;
    record.index = i;
    record.timestamp = frames.stamps[i];
    record.truth = frames.truth[i];
    RATSLAM_RETURN_IF_ERROR((*engine)->Step(*map, agent, input, &record.result));
    if (record.result.new_experience) {
      run.experience_truth.resize(*record.result.new_experience + 1);
      run.experience_truth[*record.result.new_experience] = frames.truth[i];
    }
    run.frames.push_back(std::move(record));
  }
  run.engine_seconds = run.wall_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  map->SolveKeptPoses();  // the session is over: the map as kept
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

namespace {

// Runs job(k) for k in [0, count) on `threads` threads (0: every core), stopping at the
// first failure; with a progress line per finished job.
absl::Status ParallelFor(size_t count, int threads, bool progress, const char* what,
                         const std::function<absl::Status(size_t)>& job) {
  const int n = threads > 0 ? threads : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  std::atomic<size_t> next{0}, done{0};
  Mutex mutex;
  absl::Status failure;
  const bool tty = isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  auto worker = [&] {
    for (size_t k = next++; k < count; k = next++) {
      absl::Status s = job(k);
      MutexLock lock(&mutex);
      if (!s.ok()) {
        if (failure.ok()) failure = s;
        next = count;
        return;
      }
      const size_t finished = ++done;
      if (progress) {
        const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        const double left = elapsed / static_cast<double>(finished) * static_cast<double>(count - finished);
        std::fprintf(stderr, tty ? "\r%s %zu/%zu runs, %.0f s left   " : "%s %zu/%zu runs, %.0f s left\n", what,
                     finished, count, left);
        if (tty && finished == count) std::fprintf(stderr, "\n");
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < n; ++t) pool.emplace_back(worker);
  for (std::thread& t : pool) t.join();
  return failure;
}

}  // namespace

absl::StatusOr<std::vector<RepeatedRun>> RunRepeated(const RatSlamOptions& options, const CachedFrames& frames,
                                                     const std::vector<std::vector<Odometry>>& odometry_runs,
                                                     Alignment alignment, int threads) {
  const size_t repetitions = std::max<size_t>(1, odometry_runs.size());
  std::vector<RepeatedRun> runs(repetitions);
  absl::Status s = ParallelFor(repetitions, threads, /*progress=*/false, "", [&](size_t r) -> absl::Status {
    absl::StatusOr<RunResult> run = RunCached(options, frames, odometry_runs.empty() ? nullptr : &odometry_runs[r]);
    if (!run.ok()) return run.status();
    runs[r].summary = Summarise(*run->map, *run, alignment);  // each r by one thread
    runs[r].run = std::move(*run);
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  return runs;
}

Spread SpreadOf(const std::vector<RunSummary>& runs,
                const std::function<std::optional<double>(const RunSummary&)>& of) {
  if (runs.empty()) return {NAN, NAN};
  double sum = 0, squares = 0;
  for (const RunSummary& r : runs) {
    const std::optional<double> v = of(r);
    if (!v) return {NAN, NAN};
    sum += *v;
  }
  const double mean = sum / static_cast<double>(runs.size());
  for (const RunSummary& r : runs) squares += (*of(r) - mean) * (*of(r) - mean);
  return {mean, std::sqrt(squares / static_cast<double>(runs.size()))};
}

RatSlamOptions WithAdaptiveThresholds(const RatSlamOptions& options) {
  RatSlamOptions o = options;
  LocalViewOptions& lv = *o.mutable_local_view();
  const bool tuned = lv.has_vt_adaptive();
  const v1::AdaptiveThresholdOptions tuning = lv.vt_adaptive();
  ClearThresholdRule(lv);
  lv.set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_ADAPTIVE);
  if (tuned) *lv.mutable_vt_adaptive() = tuning;
  return o;
}

RatSlamOptions WithFixedThresholds(const RatSlamOptions& options, double s_c, double s_m) {
  RatSlamOptions o = options;
  LocalViewOptions& lv = *o.mutable_local_view();
  ClearThresholdRule(lv);
  lv.set_vt_create_threshold(s_c);
  lv.set_vt_recognize_threshold(s_m);
  return o;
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
    RATSLAM_RETURN_IF_ERROR(ValidateOptions(WithFixedThresholds(base, p.s_c, p.s_m)));
  }
  const size_t repetitions = std::max<size_t>(1, options.odometry_runs.size());
  for (SweepPoint& p : points) p.runs.resize(repetitions);
  absl::Status s =
      ParallelFor(points.size() * repetitions, options.threads, options.progress, "sweep", [&](size_t job) {
        SweepPoint& p = points[job / repetitions];
        const size_t r = job % repetitions;
        absl::StatusOr<RunResult> run = RunCached(WithFixedThresholds(base, p.s_c, p.s_m), frames,
                                                  options.odometry_runs.empty() ? nullptr : &options.odometry_runs[r]);
        if (!run.ok()) return run.status();
        p.runs[r] = Summarise(*run->map, *run, options.alignment);  // each job by one thread
        return absl::OkStatus();
      });
  if (!s.ok()) return s;
  return points;
}

std::optional<double> OnlineAteMean(const RunSummary& s) { return s.ate ? std::optional(s.ate->mean) : std::nullopt; }
std::optional<double> MapAteMean(const RunSummary& s) {
  return s.map_ate ? std::optional(s.map_ate->mean) : std::nullopt;
}
std::optional<double> OdometryAteMean(const RunSummary& s) {
  return s.odometry_ate ? std::optional(s.odometry_ate->mean) : std::nullopt;
}
std::optional<double> OnlineAteMax(const RunSummary& s) { return s.ate ? std::optional(s.ate->max) : std::nullopt; }

namespace {

std::string Number(double v) { return std::isfinite(v) ? absl::StrFormat("%.6f", v) : std::string(); }

}  // namespace

absl::Status WriteSweepCsv(const std::vector<SweepPoint>& points, const std::string& path) {
  std::ofstream out(path);
  if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path));
  out << "s_c,s_m,runs,landmarks,experiences,links,loop_closures,frames_without_landmark,map_bytes,"
         "ate_rmse,ate_mean,ate_mean_std,ate_median,ate_max,map_ate_mean,map_ate_mean_std,odometry_ate_mean,seconds\n";
  auto mean = [](const std::vector<RunSummary>& runs,
                 const std::function<std::optional<double>(const RunSummary&)>& of) {
    return Number(SpreadOf(runs, of).mean);
  };
  for (const SweepPoint& p : points) {
    // Counts are means over the repetitions: the landmarks do not depend on the odometry,
    // the graph does.
    auto count = [&](size_t RunSummary::*field) {
      return absl::StrFormat("%.6g", SpreadOf(p.runs, [&](const RunSummary& r) {
                                       return std::optional(static_cast<double>(r.*field));
                                     }).mean);
    };
    const Spread ate = SpreadOf(p.runs, OnlineAteMean), map_ate = SpreadOf(p.runs, MapAteMean);
    out << absl::StrFormat("%.6g,%.6g,%zu,", p.s_c, p.s_m, p.runs.size()) << count(&RunSummary::landmarks) << ','
        << count(&RunSummary::experiences) << ',' << count(&RunSummary::links) << ','
        << count(&RunSummary::loop_closures) << ',' << count(&RunSummary::frames_without_landmark) << ','
        << count(&RunSummary::map_bytes) << ','
        << mean(p.runs, [](const RunSummary& r) { return r.ate ? std::optional(r.ate->rmse) : std::nullopt; }) << ','
        << Number(ate.mean) << ',' << Number(ate.std) << ','
        << mean(p.runs, [](const RunSummary& r) { return r.ate ? std::optional(r.ate->median) : std::nullopt; }) << ','
        << mean(p.runs, [](const RunSummary& r) { return r.ate ? std::optional(r.ate->max) : std::nullopt; }) << ','
        << Number(map_ate.mean) << ',' << Number(map_ate.std) << ',' << mean(p.runs, OdometryAteMean) << ','
        << mean(p.runs, [](const RunSummary& r) { return std::optional(r.engine_seconds); }) << '\n';
  }
  out.flush();
  if (!out) return absl::DataLossError(absl::StrCat("writing ", path, " failed"));
  return absl::OkStatus();
}

absl::Status WriteSweepRunsCsv(const std::vector<SweepPoint>& points, const std::vector<uint64_t>& seeds,
                               const std::string& path) {
  std::ofstream out(path);
  if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path));
  out << "s_c,s_m,seed,landmarks,loop_closures,ate_mean,map_ate_mean,odometry_ate_mean\n";
  for (const SweepPoint& p : points) {
    for (size_t r = 0; r < p.runs.size(); ++r) {
      const RunSummary& s = p.runs[r];
      out << absl::StrFormat("%.6g,%.6g,%s,%zu,%zu,", p.s_c, p.s_m, r < seeds.size() ? absl::StrCat(seeds[r]) : "",
                             s.landmarks, s.loop_closures)
          << Number(OnlineAteMean(s).value_or(NAN)) << ',' << Number(MapAteMean(s).value_or(NAN)) << ','
          << Number(OdometryAteMean(s).value_or(NAN)) << '\n';
    }
  }
  out.flush();
  if (!out) return absl::DataLossError(absl::StrCat("writing ", path, " failed"));
  return absl::OkStatus();
}

}  // namespace ratslam::eval
