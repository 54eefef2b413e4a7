#include "core/adaptive_thresholds.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace ratslam {
namespace {

// SplitMix64's finaliser: which landmark the n-th sample compares with.
uint64_t Mix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// Sample weights grow instead of old ones shrinking; they are brought back to 1 before
// they could overflow.
constexpr double kRescaleAbove = 1e100;

}  // namespace

AdaptiveThresholds::AdaptiveThresholds(const LocalViewOptions& options)
    : options_(options.vt_adaptive()),
      thresholds_(ConfiguredThresholds(options)),
      growth_(options_.half_life_samples() > 0 ? std::exp2(1.0 / options_.half_life_samples()) : 1.0) {}

void AdaptiveThresholds::Observe(const LocalViewMatcher& matcher, const TemplateStore& templates,
                                 std::span<const uint8_t> view) {
  const uint32_t n = templates.size();
  if (n == 0) return;
  // The newest landmarks show the street the robot is on, not other places; leave them
  // out, but never more than half of a young map's.
  const uint32_t eligible = n - std::min(static_cast<uint32_t>(options_.exclude_newest()), n / 2);
  for (int k = 0; k < options_.samples_per_frame(); ++k) {
    const auto id = static_cast<uint32_t>(Mix(samples_) % eligible);
    const double d = matcher.DistanceTo(templates, id, view);
    const int bin = std::min(kBins - 1, static_cast<int>(d * kBins));
    histogram_[static_cast<size_t>(bin)] += next_weight_;
    total_weight_ += next_weight_;
    next_weight_ *= growth_;
    ++samples_;
  }
  if (next_weight_ > kRescaleAbove) {
    for (double& h : histogram_) h /= next_weight_;
    total_weight_ /= next_weight_;
    next_weight_ = 1;
  }
  Update();
}

double AdaptiveThresholds::Quantile(double q) const {
  if (!(total_weight_ > 0)) return 0;
  const double target = q * total_weight_;
  double below = 0;
  int last = 0;
  for (int b = 0; b < kBins; ++b) {
    const double h = histogram_[static_cast<size_t>(b)];
    if (h == 0) continue;
    if (below + h >= target) return (b + std::clamp((target - below) / h, 0.0, 1.0)) / kBins;
    below += h;
    last = b;
  }
  // Only rounding leaves the weights' running sum short of their total.
  return (last + 1.0) / kBins;
}

void AdaptiveThresholds::Update() {
  // The initial thresholds weigh as much as prior_samples samples: a young map starts
  // where they say and moves to what its views say as they come in.
  const double measured = static_cast<double>(samples_);
  const double w = samples_ == 0 ? 0.0 : measured / (measured + options_.prior_samples());
  const double create = Quantile(options_.create_quantile());
  thresholds_.create = (1 - w) * options_.initial_create_threshold() + w * create;
  thresholds_.recognize = (1 - w) * options_.initial_recognize_threshold() + w * options_.recognize_ratio() * create;
}

v1::AdaptiveThresholdState AdaptiveThresholds::ToProto() const {
  v1::AdaptiveThresholdState state;
  state.set_create_threshold(thresholds_.create);
  state.set_recognize_threshold(thresholds_.recognize);
  state.set_samples(samples_);
  // Only the bins from the first to the last with weight: a few hundred of the 1024.
  auto first = std::find_if(histogram_.begin(), histogram_.end(), [](double h) { return h != 0; });
  auto last = std::find_if(histogram_.rbegin(), histogram_.rend(), [](double h) { return h != 0; }).base();
  if (first < last) {
    state.set_first_bin(static_cast<uint32_t>(first - histogram_.begin()));
    state.mutable_histogram()->Assign(first, last);
  }
  state.set_total_weight(total_weight_);
  state.set_next_weight(next_weight_);
  return state;
}

absl::StatusOr<AdaptiveThresholds> AdaptiveThresholds::FromProto(const LocalViewOptions& options,
                                                                 const v1::AdaptiveThresholdState& state) {
  AdaptiveThresholds t(options);
  if (uint64_t{state.first_bin()} + static_cast<uint64_t>(state.histogram_size()) > kBins) {
    return absl::InvalidArgumentError(absl::StrCat("adaptive threshold state has ", state.histogram_size(),
                                                   " histogram bins from bin ", state.first_bin(), "; there are ",
                                                   kBins));
  }
  for (int k = 0; k < state.histogram_size(); ++k) {
    const double h = state.histogram(k);
    const uint32_t b = state.first_bin() + static_cast<uint32_t>(k);
    if (!(std::isfinite(h) && h >= 0)) {
      return absl::InvalidArgumentError(absl::StrCat("adaptive threshold state: bin ", b, " weighs ", h));
    }
    t.histogram_[b] = h;
  }
  if (!(std::isfinite(state.total_weight()) && state.total_weight() >= 0) ||
      !(std::isfinite(state.next_weight()) && state.next_weight() > 0 && state.next_weight() <= kRescaleAbove * 2)) {
    return absl::InvalidArgumentError(absl::StrCat("adaptive threshold state: weights ", state.total_weight(), " and ",
                                                   state.next_weight(), " are out of range"));
  }
  t.samples_ = state.samples();
  t.total_weight_ = state.total_weight();
  t.next_weight_ = state.next_weight();
  // The thresholds follow from the rest; recomputing them is exact and trusts nothing stored.
  t.Update();
  return t;
}

std::string DescribeThresholds(const Thresholds& thresholds, bool adaptive, uint64_t samples) {
  if (adaptive) {
    return absl::StrFormat("adaptive: s_c %.4g, s_m %.4g%s", thresholds.create, thresholds.recognize,
                           samples > 0 ? absl::StrFormat(" (from %d distances)", samples) : "");
  }
  if (thresholds.create == thresholds.recognize) return absl::StrFormat("one threshold: s_th %.4g", thresholds.create);
  return absl::StrFormat("two thresholds: s_c %.4g, s_m %.4g", thresholds.create, thresholds.recognize);
}

}  // namespace ratslam
