// The (s_c, s_m) threshold sweep of Figs. 3-4: the same frames run under every pair of
// thresholds with s_m <= s_c (s_m == s_c being the one-threshold system), on every core.
#ifndef RATSLAM_EVAL_SWEEP_H_
#define RATSLAM_EVAL_SWEEP_H_

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/options.h"
#include "dataset/dataset.h"
#include "eval/ate.h"
#include "eval/offline_run.h"

namespace ratslam::eval {

// A dataset decoded once: every frame's view and odometry (the dataset's, or visual
// odometry computed here), which do not depend on the thresholds being swept.
struct CachedFrames {
  size_t cells = 0;
  std::vector<double> stamps;
  std::vector<uint8_t> views;
  std::vector<Odometry> odometry;
  std::vector<std::optional<Pose2D>> truth;
  bool truth_is_position = true;  // as RunResult's
};

absl::StatusOr<CachedFrames> CacheFrames(const RatSlamOptions& options, dataset::Dataset& dataset, bool progress);

// Runs `options` over cached frames, mapping from scratch, with the frames' odometry or
// `odometry` (one per frame) instead.
absl::StatusOr<RunResult> RunCached(const RatSlamOptions& options, const CachedFrames& frames,
                                    const std::vector<Odometry>* odometry = nullptr);

// "A:B:STEP" (B included, within rounding) or a single value "A".
absl::StatusOr<std::vector<double>> ParseRange(const std::string& text);

// One run of RunRepeated.
struct RepeatedRun {
  RunResult run;
  RunSummary summary;
};

// Runs `options` over cached frames once per odometry in `odometry_runs` (the frames' own
// when it is empty), on up to `threads` threads (0: every core); in the order of
// `odometry_runs`.
absl::StatusOr<std::vector<RepeatedRun>> RunRepeated(const RatSlamOptions& options, const CachedFrames& frames,
                                                     const std::vector<std::vector<Odometry>>& odometry_runs,
                                                     Alignment alignment, int threads = 0);

// The mean and population standard deviation of a figure over repeated runs; NaN when a
// run lacks it.
struct Spread {
  double mean = 0;
  double std = 0;
};
Spread SpreadOf(const std::vector<RunSummary>& runs, const std::function<std::optional<double>(const RunSummary&)>& of);

// The figures SpreadOf is mostly asked for: a run's mean ATE of the online poses, of the
// final map, of dead reckoning, and its largest online error.
std::optional<double> OnlineAteMean(const RunSummary& s);
std::optional<double> MapAteMean(const RunSummary& s);
std::optional<double> OdometryAteMean(const RunSummary& s);
std::optional<double> OnlineAteMax(const RunSummary& s);

// `options` with the thresholds left to the adaptive mode (its vt_adaptive kept when it
// already was adaptive).
RatSlamOptions WithAdaptiveThresholds(const RatSlamOptions& options);
// `options` with the fixed thresholds s_c and s_m (eq. 5; eq. 3 when equal).
RatSlamOptions WithFixedThresholds(const RatSlamOptions& options, double s_c, double s_m);

struct SweepPoint {
  double s_c = 0;
  double s_m = 0;
  std::vector<RunSummary> runs;  // one per odometry repetition
};

struct SweepOptions {
  std::vector<double> s_c;
  std::vector<double> s_m;
  // One odometry per repetition (seed); empty: the frames' own, once.
  std::vector<std::vector<Odometry>> odometry_runs;
  Alignment alignment = Alignment::kSe3;
  int threads = 0;  // 0: every core
  bool progress = true;
};

// Every pair with s_m <= s_c, in the order (s_c, s_m) ascending; the result does not
// depend on the number of threads.
absl::StatusOr<std::vector<SweepPoint>> RunSweep(const RatSlamOptions& base, const CachedFrames& frames,
                                                 const SweepOptions& options);

// sweep.csv: a row per pair, its figures the means over the repetitions (with the
// standard deviations of the ATEs).
absl::Status WriteSweepCsv(const std::vector<SweepPoint>& points, const std::string& path);
// A row per run: the pair, the repetition's seed and its figures.
absl::Status WriteSweepRunsCsv(const std::vector<SweepPoint>& points, const std::vector<uint64_t>& seeds,
                               const std::string& path);

}  // namespace ratslam::eval

#endif  // RATSLAM_EVAL_SWEEP_H_
