// The adaptive threshold mode of the local view cells: s_c and s_m of the two-threshold
// rule (eq. 5) calibrated per map from the distances its own views have to its landmarks,
// with no ground truth (AdaptiveThresholdOptions in proto/ratslam/v1/options.proto says the
// rule; docs/adaptive_thresholds.md the measurements behind it).
#ifndef RATSLAM_CORE_ADAPTIVE_THRESHOLDS_H_
#define RATSLAM_CORE_ADAPTIVE_THRESHOLDS_H_

#include <array>
#include <cstdint>
#include <span>
#include <string>

#include "absl/status/statusor.h"
#include "core/local_view.h"
#include "core/options.h"
#include "ratslam/v1/state.pb.h"

namespace ratslam {

// The distances sampled so far, as a weighted histogram, and the thresholds they give.
//
// Deterministic: the landmarks compared with are drawn by a counter that is part of the
// state, so the same frames in the same order give the same thresholds, bit for bit, and a
// state restored from ToProto continues exactly.
//
// Thread safety: const methods may run concurrently; Observe must not overlap any call.
class AdaptiveThresholds {
 public:
  static constexpr int kBins = 1024;

  // A new map's: the initial thresholds, no samples. `options` must be valid and adaptive.
  explicit AdaptiveThresholds(const LocalViewOptions& options);

  const Thresholds& thresholds() const { return thresholds_; }
  uint64_t samples() const { return samples_; }

  // Compares `view` with vt_adaptive.samples_per_frame landmarks of `templates` drawn
  // among all but the newest, records the distances and updates the thresholds. Nothing
  // happens while `templates` is empty.
  void Observe(const LocalViewMatcher& matcher, const TemplateStore& templates, std::span<const uint8_t> view);

  // The `q` quantile of the distances sampled, weighted (0 when there are none).
  double Quantile(double q) const;

  v1::AdaptiveThresholdState ToProto() const;
  // InvalidArgument when `state` does not fit (histogram bins, weights). The thresholds are
  // recomputed from the samples, as Observe leaves them; the stored ones are for readers.
  static absl::StatusOr<AdaptiveThresholds> FromProto(const LocalViewOptions& options,
                                                      const v1::AdaptiveThresholdState& state);

 private:
  void Update();

  v1::AdaptiveThresholdOptions options_;
  Thresholds thresholds_;
  uint64_t samples_ = 0;
  std::array<double, kBins> histogram_{};
  double total_weight_ = 0;
  double next_weight_ = 1;
  double growth_ = 1;  // next_weight_'s factor per sample: 2^(1 / half_life)
};

// "one threshold: s_th 0.05", "two thresholds: s_c 0.1, s_m 0.05", or "adaptive: s_c
// 0.0894, s_m 0.0447 (from 18160 distances)": the thresholds in force, for people (the
// count of distances left out when `samples` is 0).
std::string DescribeThresholds(const Thresholds& thresholds, bool adaptive, uint64_t samples);

}  // namespace ratslam

#endif  // RATSLAM_CORE_ADAPTIVE_THRESHOLDS_H_
