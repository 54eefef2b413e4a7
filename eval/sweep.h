// The (s_c, s_m) threshold sweep of Figs. 3-4: the same frames run under every pair of
// thresholds with s_m <= s_c (s_m == s_c being the one-threshold system), on every core.
#ifndef RATSLAM_EVAL_SWEEP_H_
#define RATSLAM_EVAL_SWEEP_H_

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/options.h"
#include "eval/ate.h"
#include "eval/dataset.h"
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
};

absl::StatusOr<CachedFrames> CacheFrames(const RatSlamOptions& options, Dataset& dataset, bool progress);

// Runs `options` over cached frames, mapping from scratch.
absl::StatusOr<RunResult> RunCached(const RatSlamOptions& options, const CachedFrames& frames);

// "A:B:STEP" (B included, within rounding) or a single value "A".
absl::StatusOr<std::vector<double>> ParseRange(const std::string& text);

struct SweepPoint {
  double s_c = 0;
  double s_m = 0;
  RunSummary summary;
};

struct SweepOptions {
  std::vector<double> s_c;
  std::vector<double> s_m;
  Alignment alignment = Alignment::kSe3;
  int threads = 0;  // 0: every core
  bool progress = true;
};

// Every pair with s_m <= s_c, in the order (s_c, s_m) ascending; the result does not
// depend on the number of threads.
absl::StatusOr<std::vector<SweepPoint>> RunSweep(const RatSlamOptions& base, const CachedFrames& frames,
                                                 const SweepOptions& options);

absl::Status WriteSweepCsv(const std::vector<SweepPoint>& points, const std::string& path);

}  // namespace ratslam::eval

#endif  // RATSLAM_EVAL_SWEEP_H_
