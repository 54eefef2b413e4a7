#include "core/adaptive_thresholds.h"

#include <cmath>
#include <limits>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::IsOk;
using ::testing::HasSubstr;

// Flat 8x1 views compared without shifts: a view of level u and a template of level v are
// |u - v| / 255 apart, so the distances sampled are known exactly.
LocalViewOptions FlatOptions() {
  LocalViewOptions o;
  o.set_template_x_size(8);
  o.set_template_y_size(1);
  o.set_vt_shift_match(0);
  o.set_vt_threshold_mode(LocalViewOptions::VT_THRESHOLDS_ADAPTIVE);
  o.mutable_vt_adaptive()->set_exclude_newest(0);
  return o;
}

std::vector<uint8_t> Flat(uint8_t level) { return std::vector<uint8_t>(8, level); }

// Templates of levels 0, 1, ..., count - 1.
TemplateStore Ramp(const LocalViewMatcher& matcher, int count) {
  TemplateStore store(8);
  for (int level = 0; level < count; ++level) {
    const std::vector<uint8_t> cells = Flat(static_cast<uint8_t>(level));
    store.Add(cells, matcher.Bounds(cells));
  }
  return store;
}

TEST(AdaptiveThresholdsTest, StartAtTheInitialThresholds) {
  const LocalViewOptions o = FlatOptions();
  const AdaptiveThresholds t(o);
  EXPECT_EQ(t.thresholds().create, o.vt_adaptive().initial_create_threshold());
  EXPECT_EQ(t.thresholds().recognize, o.vt_adaptive().initial_recognize_threshold());
  EXPECT_EQ(t.samples(), 0u);
  EXPECT_EQ(t.Quantile(0.5), 0);
}

// Distances spread evenly over [0, 199/255]: s_c settles at their create_quantile
// quantile and s_m at recognize_ratio times that, the start forgotten.
TEST(AdaptiveThresholdsTest, SettleAtTheQuantileOfTheDistancesSampled) {
  LocalViewOptions o = FlatOptions();
  o.mutable_vt_adaptive()->set_create_quantile(0.2);
  o.mutable_vt_adaptive()->set_recognize_ratio(0.6);
  const LocalViewMatcher matcher(o);
  const TemplateStore store = Ramp(matcher, 200);
  AdaptiveThresholds t(o);
  const std::vector<uint8_t> view = Flat(0);
  for (int frame = 0; frame < 20000; ++frame) {
    t.Observe(matcher, store, view);
    ASSERT_LE(t.thresholds().recognize, t.thresholds().create) << frame;
  }
  const double expected = 0.2 * 200 / 255.0;  // the levels drawn are uniform on 0..199
  EXPECT_NEAR(t.Quantile(0.2), expected, 0.004);
  EXPECT_NEAR(t.thresholds().create, expected, 0.004);
  EXPECT_NEAR(t.thresholds().recognize, 0.6 * t.thresholds().create, 0.0005);
  EXPECT_EQ(t.samples(), 20000u * o.vt_adaptive().samples_per_frame());
}

// With a half-life, a robot that moves into another kind of place gets thresholds for it.
TEST(AdaptiveThresholdsTest, FollowAChangeOfPlaceAtTheHalfLife) {
  LocalViewOptions o = FlatOptions();
  o.mutable_vt_adaptive()->set_samples_per_frame(1);
  o.mutable_vt_adaptive()->set_half_life_samples(1000);
  o.mutable_vt_adaptive()->set_create_quantile(0.5);
  const LocalViewMatcher matcher(o);
  const TemplateStore store = Ramp(matcher, 100);  // levels 0..99
  AdaptiveThresholds forgetting(o);
  o.mutable_vt_adaptive()->set_half_life_samples(0);
  AdaptiveThresholds remembering(o);
  for (int i = 0; i < 5000; ++i) {  // views far from every template ...
    forgetting.Observe(matcher, store, Flat(255));
    remembering.Observe(matcher, store, Flat(255));
  }
  for (int i = 0; i < 5000; ++i) {  // ... then close to them
    forgetting.Observe(matcher, store, Flat(0));
    remembering.Observe(matcher, store, Flat(0));
  }
  // The median of |0 - level| is about 50 / 255 once the first views are forgotten;
  // remembering everything, the far views still weigh half.
  EXPECT_NEAR(forgetting.thresholds().create, 50 / 255.0, 0.02);
  EXPECT_LT(forgetting.Quantile(0.9), 100 / 255.0);
  EXPECT_GT(remembering.Quantile(0.9), 150 / 255.0);
}

TEST(AdaptiveThresholdsTest, ExcludeTheNewestTemplatesButNeverAllOfThem) {
  LocalViewOptions o = FlatOptions();
  o.mutable_vt_adaptive()->set_exclude_newest(10);
  o.mutable_vt_adaptive()->set_create_quantile(0.5);
  o.mutable_vt_adaptive()->set_prior_samples(0);
  const LocalViewMatcher matcher(o);
  // 20 templates: the 10 newest (levels 10..19) are left out, so every distance to a view
  // of level 9 is at most 9 / 255.
  const TemplateStore store = Ramp(matcher, 20);
  AdaptiveThresholds t(o);
  for (int i = 0; i < 200; ++i) t.Observe(matcher, store, Flat(9));
  EXPECT_LE(t.Quantile(1.0), 10 / 255.0);
  // A map of one template is still sampled.
  const TemplateStore one = Ramp(matcher, 1);
  AdaptiveThresholds young(o);
  young.Observe(matcher, one, Flat(51));
  EXPECT_EQ(young.samples(), static_cast<uint64_t>(o.vt_adaptive().samples_per_frame()));
  EXPECT_NEAR(young.thresholds().create, 51 / 255.0, 1.0 / AdaptiveThresholds::kBins);
  // An empty one is not.
  AdaptiveThresholds empty(o);
  empty.Observe(matcher, TemplateStore(8), Flat(51));
  EXPECT_EQ(empty.samples(), 0u);
}

TEST(AdaptiveThresholdsTest, RestoredStatesContinueBitForBit) {
  LocalViewOptions o = FlatOptions();
  o.mutable_vt_adaptive()->set_half_life_samples(50);  // rescales the weights often
  const LocalViewMatcher matcher(o);
  const TemplateStore store = Ramp(matcher, 150);
  AdaptiveThresholds whole(o);
  AdaptiveThresholds first(o);
  for (int i = 0; i < 3000; ++i) {
    const std::vector<uint8_t> view = Flat(static_cast<uint8_t>((i * 37) % 256));
    whole.Observe(matcher, store, view);
    if (i < 1234) first.Observe(matcher, store, view);
    if (i == 1233) {
      v1::AdaptiveThresholdState bytes;
      ASSERT_TRUE(bytes.ParseFromString(first.ToProto().SerializeAsString()));
      absl::StatusOr<AdaptiveThresholds> restored = AdaptiveThresholds::FromProto(o, bytes);
      ASSERT_THAT(restored, IsOk());
      first = std::move(*restored);
    }
    if (i >= 1234) first.Observe(matcher, store, view);
  }
  EXPECT_EQ(whole.ToProto().SerializeAsString(), first.ToProto().SerializeAsString());
  EXPECT_EQ(whole.thresholds().create, first.thresholds().create);
}

TEST(AdaptiveThresholdsTest, StatesThatDoNotFitAreRejected) {
  const LocalViewOptions o = FlatOptions();
  const LocalViewMatcher matcher(o);
  AdaptiveThresholds observed(o);
  observed.Observe(matcher, Ramp(matcher, 50), Flat(0));
  const v1::AdaptiveThresholdState good = observed.ToProto();
  ASSERT_TRUE(AdaptiveThresholds::FromProto(o, good).ok());
  EXPECT_LT(good.histogram_size(), AdaptiveThresholds::kBins);  // only the bins in use are kept
  v1::AdaptiveThresholdState s = good;
  s.set_first_bin(AdaptiveThresholds::kBins - 1);
  EXPECT_THAT(AdaptiveThresholds::FromProto(o, s).status().message(), HasSubstr("histogram bins"));
  s = good;
  s.set_histogram(3, -1);
  EXPECT_THAT(AdaptiveThresholds::FromProto(o, s).status().message(),
              HasSubstr(absl::StrCat("bin ", good.first_bin() + 3, " weighs -1")));
  s = good;
  s.set_histogram(3, std::nan(""));
  EXPECT_FALSE(AdaptiveThresholds::FromProto(o, s).ok());
  s = good;
  s.set_next_weight(0);
  EXPECT_THAT(AdaptiveThresholds::FromProto(o, s).status().message(), HasSubstr("weights"));
  s = good;
  s.set_total_weight(std::numeric_limits<double>::infinity());
  EXPECT_FALSE(AdaptiveThresholds::FromProto(o, s).ok());
}

}  // namespace
}  // namespace ratslam
