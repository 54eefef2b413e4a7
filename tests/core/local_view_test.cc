#include "core/local_view.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <tuple>

#include "core/angles.h"
#include "core/sad_scan.h"
#include "core/scan_pool.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "hwy/targets.h"
#include "tests/core/local_view_reference.h"

namespace ratslam {
namespace {

using ::ratslam::testing::ExpectAgreesWithReference;
using ::ratslam::testing::RunViews;
using ::ratslam::testing::TemplateOptions;

// A 4x1 template of 100s and views whose SAD to it is exactly `sad`.
class ThresholdTest : public ::testing::Test {
 protected:
  static constexpr double kN = 4 * 255.0;  // the denominator of eq. 1 for 4 cells
  void SetUp() override { options_ = TemplateOptions(4, 1, 0, 1); }

  LandmarkEvent Classify(uint32_t sad) {
    LocalViewMatcher matcher(options_);
    TemplateStore store(4);
    const std::vector<uint8_t> tmpl = {100, 100, 100, 100};
    store.Add(tmpl, matcher.Bounds(tmpl));
    const std::vector<uint8_t> view = {static_cast<uint8_t>(100 + sad), 100, 100, 100};
    return matcher.Decide(matcher.FindBest(store, view), store.size(), true);
  }

  LocalViewOptions options_;
};

TEST_F(ThresholdTest, OneThresholdMatchesAtAndBelowAndCreatesAbove) {
  options_.set_vt_match_threshold(40 / kN);
  for (uint32_t sad : {0u, 39u, 40u}) {
    const LandmarkEvent e = Classify(sad);
    EXPECT_EQ(e.kind, LandmarkKind::kMatched) << sad;
    EXPECT_EQ(e.id, 0u);
    EXPECT_EQ(e.distance, sad / kN);
  }
  for (uint32_t sad : {41u, 155u}) {
    const LandmarkEvent e = Classify(sad);
    EXPECT_EQ(e.kind, LandmarkKind::kCreated) << sad;
    EXPECT_EQ(e.id, 1u);
    EXPECT_TRUE(std::isinf(e.distance));
  }
}

TEST_F(ThresholdTest, TwoThresholdsMatchBelowSmDoNothingBetweenAndCreateFromSc) {
  options_.set_vt_recognize_threshold(20 / kN);
  options_.set_vt_create_threshold(60 / kN);
  for (uint32_t sad : {0u, 19u, 20u}) EXPECT_EQ(Classify(sad).kind, LandmarkKind::kMatched) << sad;
  for (uint32_t sad : {21u, 40u, 59u}) {
    const LandmarkEvent e = Classify(sad);
    EXPECT_EQ(e.kind, LandmarkKind::kNone) << sad;
    EXPECT_EQ(e.id, 0u) << "the nearest template is still reported";
    EXPECT_EQ(e.distance, sad / kN);
  }
  for (uint32_t sad : {60u, 61u, 155u}) {
    const LandmarkEvent e = Classify(sad);
    EXPECT_EQ(e.kind, LandmarkKind::kCreated) << sad;
    EXPECT_EQ(e.id, 1u);
  }
}

TEST_F(ThresholdTest, EqualThresholdsBehaveAsOneThreshold) {
  options_.set_vt_recognize_threshold(40 / kN);
  options_.set_vt_create_threshold(40 / kN);
  EXPECT_EQ(Classify(40).kind, LandmarkKind::kMatched);
  EXPECT_EQ(Classify(41).kind, LandmarkKind::kCreated);
}

TEST_F(ThresholdTest, LocalisationNeverCreates) {
  options_.set_vt_match_threshold(40 / kN);
  LocalViewMatcher matcher(options_);
  TemplateStore store(4);
  const LandmarkEvent e = matcher.Decide(BestMatch{}, store.size(), /*may_create=*/false);
  EXPECT_EQ(e.kind, LandmarkKind::kNone);
  EXPECT_EQ(e.id, kNoId);
}

TEST(LocalViewTest, FirstFrameCreatesTemplateZero) {
  const std::vector<LandmarkEvent> events = RunViews(TemplateOptions(4, 1, 0, 1), {{1, 2, 3, 4}});
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, LandmarkKind::kCreated);
  EXPECT_EQ(events[0].id, 0u);
}

TEST(LocalViewTest, TiesGoToTheEarliestTemplate) {
  LocalViewOptions o = TemplateOptions(4, 1, 0, 1);
  LocalViewMatcher matcher(o);
  TemplateStore store(4);
  const std::vector<uint8_t> a = {10, 20, 30, 40}, b = {12, 20, 30, 40}, c = {8, 20, 30, 40};
  store.Add(a, matcher.Bounds(a));
  store.Add(b, matcher.Bounds(b));                     // SAD 1 to the view
  store.Add(c, matcher.Bounds(c));                     // SAD 3
  store.Add(b, matcher.Bounds(b));                     // SAD 1 again, later
  const std::vector<uint8_t> view = {11, 20, 30, 40};  // SAD 1 to a as well
  const BestMatch best = matcher.FindBest(store, view);
  ASSERT_TRUE(best.found);
  EXPECT_EQ(best.id, 0u);
  EXPECT_EQ(best.sad, 1u);
}

TEST(LocalViewTest, ShiftedViewsMatchAtTheirShift) {
  const LocalViewOptions o = TemplateOptions(40, 5, 6, 1);
  std::mt19937 rng(3);
  std::vector<uint8_t> tmpl(200);
  for (auto& v : tmpl) v = static_cast<uint8_t>(rng() % 256);
  LocalViewMatcher matcher(o);
  TemplateStore store(200);
  store.Add(tmpl, matcher.Bounds(tmpl));
  for (int k = -6; k <= 6; ++k) {
    // The view sees the scene k columns further along: view[x] = template[x + k].
    std::vector<uint8_t> view(200, 0);
    for (int y = 0; y < 5; ++y) {
      for (int x = 0; x < 40; ++x) {
        if (x + k >= 0 && x + k < 40) view[y * 40 + x] = tmpl[y * 40 + x + k];
      }
    }
    const LandmarkEvent e = matcher.Decide(matcher.FindBest(store, view), 1, true);
    EXPECT_EQ(e.kind, LandmarkKind::kMatched) << k;
    EXPECT_EQ(e.shift, k);
    EXPECT_EQ(e.distance, 0.0);
    EXPECT_EQ(e.relative_rad, 0.0);
  }
}

TEST(LocalViewTest, PanoramicViewsReportTheirRelativeHeading) {
  const LocalViewOptions o = TemplateOptions(60, 4, 0, 5, /*panoramic=*/true);
  std::mt19937 rng(4);
  std::vector<uint8_t> tmpl(240);
  for (auto& v : tmpl) v = static_cast<uint8_t>(rng() % 256);
  LocalViewMatcher matcher(o);
  TemplateStore store(240);
  store.Add(tmpl, matcher.Bounds(tmpl));
  for (int k : {0, 5, 15, 30, 45, 55}) {
    std::vector<uint8_t> view(240);
    for (int y = 0; y < 4; ++y) {
      for (int x = 0; x < 60; ++x) view[y * 60 + x] = tmpl[y * 60 + (x + k) % 60];
    }
    const LandmarkEvent e = matcher.Decide(matcher.FindBest(store, view), 1, true);
    EXPECT_EQ(e.kind, LandmarkKind::kMatched) << k;
    EXPECT_EQ(e.distance, 0.0);
    EXPECT_EQ(e.shift, k);
    EXPECT_NEAR(e.relative_rad, WrapToPi(kTwoPi * k / 60), 1e-12) << k;
    EXPECT_GT(e.relative_rad, -kPi);
    EXPECT_LE(e.relative_rad, kPi);
  }
}

TEST(LocalViewTest, PrunedSearchEqualsExhaustiveSearchOnRandomData) {
  std::mt19937 rng(11);
  for (bool panoramic : {false, true}) {
    for (int step : {1, 2}) {
      LocalViewOptions o = TemplateOptions(24, 6, 3, step, panoramic);
      o.set_vt_create_threshold(0.12);
      o.set_vt_recognize_threshold(0.06);
      LocalViewMatcher matcher(o);
      TemplateStore store(144);
      std::vector<std::vector<uint8_t>> bases;
      for (int i = 0; i < 40; ++i) {
        std::vector<uint8_t> t(144);
        const int level = static_cast<int>(rng() % 200);
        for (auto& v : t) v = static_cast<uint8_t>(level + rng() % 56);
        store.Add(t, matcher.Bounds(t));
        bases.push_back(t);
      }
      for (int trial = 0; trial < 200; ++trial) {
        // Views near a stored template (noise of growing size) and unrelated ones.
        std::vector<uint8_t> view = bases[rng() % bases.size()];
        const int noise = trial % 60;
        for (auto& v : view)
          v = static_cast<uint8_t>(std::clamp<int>(v + static_cast<int>(rng() % (2 * noise + 1)) - noise, 0, 255));
        ExpectAgreesWithReference(o, store, view);
        LocalViewOptions one = o;
        one.clear_vt_create_threshold();
        one.clear_vt_recognize_threshold();
        one.set_vt_match_threshold(0.09);
        ExpectAgreesWithReference(one, store, view);
      }
    }
  }
}

// The vectorised scan on every instruction set this build has and this machine runs
// (SSE4, AVX2, AVX-512, ...): the same decisions as the scalar reference, for template
// widths that leave every kind of remainder after whole vectors.
TEST(LocalViewTest, EverySimdTargetAgreesWithTheReference) {
  std::mt19937 rng(5);
  for (const int64_t target : hwy::SupportedAndGeneratedTargets()) {
    hwy::SetSupportedTargetsForTest(target);
    SCOPED_TRACE(hwy::TargetName(target));
    EXPECT_STREQ(ScanTarget(), hwy::TargetName(target));
    for (const auto& [x, y, shift] : std::vector<std::tuple<int, int, int>>{
             {60, 10, 5}, {60, 20, 4}, {24, 6, 3}, {3, 1, 0}, {80, 4, 2}, {130, 3, 1}}) {
      LocalViewOptions o = TemplateOptions(x, y, shift, 1);
      o.set_vt_create_threshold(0.12);
      o.set_vt_recognize_threshold(0.06);
      LocalViewMatcher matcher(o);
      TemplateStore store(matcher.cell_count());
      std::vector<std::vector<uint8_t>> bases;
      for (int i = 0; i < 30; ++i) {
        std::vector<uint8_t> t(static_cast<size_t>(matcher.cell_count()));
        const int level = static_cast<int>(rng() % 200);
        for (auto& v : t) v = static_cast<uint8_t>(level + rng() % 56);
        store.Add(t, matcher.Bounds(t));
        bases.push_back(t);
      }
      for (int trial = 0; trial < 60; ++trial) {
        std::vector<uint8_t> view = bases[rng() % bases.size()];
        const int noise = trial % 40;
        for (auto& v : view) {
          v = static_cast<uint8_t>(std::clamp<int>(v + static_cast<int>(rng() % (2 * noise + 1)) - noise, 0, 255));
        }
        ExpectAgreesWithReference(o, store, view);
      }
    }
  }
  hwy::SetSupportedTargetsForTest(0);
}

}  // namespace
}  // namespace ratslam

namespace ratslam {
namespace {

// Several threads on one search: the same template, SAD and offset as one thread, ties
// included (equal templates in different threads' ranges go to the lower id).
// The scan first sums a few rows at every offset without looking at the cutoff, the depth
// following the templates (shallower over a run of noise, deeper after a near match). Long
// runs of noise broken by near copies of the view (late and early rows differing, panoramic
// and not, both thresholds) drive it through every depth: the decisions stay the
// reference's on every instruction set.
TEST(LocalViewTest, TheFirstLookNeverChangesADecision) {
  std::mt19937 rng(11);
  for (const int64_t target : hwy::SupportedAndGeneratedTargets()) {
    hwy::SetSupportedTargetsForTest(target);
    SCOPED_TRACE(hwy::TargetName(target));
    for (const bool panoramic : {false, true}) {
      LocalViewOptions o = TemplateOptions(60, 10, panoramic ? 25 : 5, panoramic ? 5 : 1, panoramic);
      o.set_vt_create_threshold(0.12);
      o.set_vt_recognize_threshold(0.06);
      LocalViewMatcher matcher(o);
      std::vector<uint8_t> view(static_cast<size_t>(matcher.cell_count()));
      for (auto& v : view) v = static_cast<uint8_t>(64 + rng() % 128);
      TemplateStore store(matcher.cell_count());
      for (int i = 0; i < 600; ++i) {
        std::vector<uint8_t> t(view.size());
        if (i % 150 == 149) {
          // A near copy whose difference sits in its last rows (or, every other time, its
          // first), so that a shallow look passes it and only the full sum tells.
          t = view;
          const bool late = (i / 150) % 2 == 0;
          for (size_t c = 0; c < t.size(); ++c) {
            const bool in_rows = late ? c >= t.size() * 7 / 10 : c < t.size() * 3 / 10;
            if (in_rows) t[c] = static_cast<uint8_t>(std::clamp<int>(t[c] + static_cast<int>(rng() % 41) - 20, 0, 255));
          }
        } else {
          for (auto& v : t) v = static_cast<uint8_t>(64 + rng() % 128);
        }
        store.Add(t, matcher.Bounds(t));
        if (i % 150 == 149 || i % 40 == 0) ExpectAgreesWithReference(o, store, view);
      }
    }
  }
  hwy::SetSupportedTargetsForTest(0);
}

TEST(ScanPoolTest, SplitSearchesGiveTheOneThreadResult) {
  for (const LocalViewOptions& base :
       {TemplateOptions(60, 10, 5, 1), TemplateOptions(60, 10, 25, 5, /*panoramic=*/true)}) {
    for (double threshold : {1.0, 0.02}) {
      LocalViewOptions o = base;
      o.set_vt_match_threshold(threshold);  // 1: every template relevant; 0.02: only the planted ones
      SCOPED_TRACE(::testing::Message() << (o.vt_panoramic() ? "panoramic" : "forward") << " threshold " << threshold);
      const LocalViewMatcher matcher(o);
      std::mt19937 rng(7);
      std::uniform_int_distribution<int> byte(0, 255), noise(-3, 3);
      auto random_view = [&] {
        std::vector<uint8_t> v(static_cast<size_t>(matcher.cell_count()));
        for (uint8_t& c : v) c = static_cast<uint8_t>(byte(rng));
        return v;
      };
      const uint32_t count = 3 * ScanPool::kMinTemplatesPerThread + 77;
      std::vector<std::vector<uint8_t>> templates;
      for (uint32_t i = 0; i < count; ++i) templates.push_back(random_view());
      // A view with near copies in the last range (twice: a tie across ranges 2 and 3 when
      // split in four) and an exact copy in both the first and the last range.
      const std::vector<uint8_t> near = random_view();
      std::vector<uint8_t> noisy = near;
      for (uint8_t& c : noisy) c = static_cast<uint8_t>(std::clamp(c + noise(rng), 0, 255));
      templates[count / 2 + 10] = noisy;
      templates[count - 5] = noisy;
      const std::vector<uint8_t> exact = random_view();
      templates[100] = exact;
      templates[count - 100] = exact;
      TemplateStore store(matcher.cell_count());
      for (const auto& t : templates) store.Add(t, matcher.Bounds(t));

      std::vector<std::vector<uint8_t>> views = {near, exact, templates[count - 1]};
      for (int i = 0; i < 4; ++i) views.push_back(random_view());
      for (int threads : {2, 3, 4}) {
        ScanPool pool(threads);
        ASSERT_EQ(pool.threads(), threads);
        for (size_t v = 0; v < views.size(); ++v) {
          const BestMatch one = matcher.FindBest(store, views[v]);
          const BestMatch many = matcher.FindBest(store, views[v], &pool);
          ASSERT_EQ(many.found, one.found) << threads << " threads, view " << v;
          EXPECT_EQ(many.id, one.id) << threads << " threads, view " << v;
          EXPECT_EQ(many.sad, one.sad) << threads << " threads, view " << v;
          EXPECT_EQ(many.offset_index, one.offset_index) << threads << " threads, view " << v;
        }
        // What the planted views must find, whatever the split.
        const BestMatch exact_found = matcher.FindBest(store, exact, &pool);
        ASSERT_TRUE(exact_found.found);
        EXPECT_EQ(exact_found.id, 100u);
        EXPECT_EQ(exact_found.sad, 0u);
        const BestMatch near_found = matcher.FindBest(store, near, &pool);
        ASSERT_TRUE(near_found.found);
        EXPECT_EQ(near_found.id, count / 2 + 10);
      }
      // Fewer templates than two threads' worth: the caller alone, the same answer.
      ScanPool pool(4);
      TemplateStore small(matcher.cell_count());
      for (uint32_t i = 0; i < ScanPool::kMinTemplatesPerThread; ++i)
        small.Add(templates[i], matcher.Bounds(templates[i]));
      const BestMatch one = matcher.FindBest(small, exact);
      const BestMatch many = matcher.FindBest(small, exact, &pool);
      EXPECT_EQ(many.id, one.id);
      EXPECT_EQ(many.sad, one.sad);
    }
  }
}

}  // namespace
}  // namespace ratslam
