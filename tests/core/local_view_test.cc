#include "core/local_view.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <tuple>

#include "core/angles.h"
#include "core/sad_scan.h"
#include "core/scan_pool.h"
#include "core/view_preprocessor.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "hwy/targets.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

// The exhaustive scalar reference: every template, every offset, no pruning.
struct Reference {
  bool found = false;
  uint32_t id = 0;
  uint32_t sad = 0;
  int offset = 0;
};

Reference ReferenceSearch(const LocalViewOptions& o, const TemplateStore& store, std::span<const uint8_t> view) {
  const int x_size = o.template_x_size(), y_size = o.template_y_size();
  Reference best;
  for (uint32_t id = 0; id < store.size(); ++id) {
    const auto t = store.cells(id);
    const int last = o.vt_panoramic() ? x_size - 1 : 2 * o.vt_shift_match();
    for (int off = 0; off <= last; off += o.vt_step_match()) {
      uint32_t sad = 0;
      for (int y = 0; y < y_size; ++y) {
        if (o.vt_panoramic()) {
          for (int x = 0; x < x_size; ++x) {
            sad += std::abs(view[y * x_size + x] - t[y * x_size + (x + off) % x_size]);
          }
        } else {
          const int s = o.vt_shift_match();
          for (int x = 0; x < x_size - 2 * s; ++x) {
            sad += std::abs(view[y * x_size + s + x] - t[y * x_size + off + x]);
          }
        }
      }
      if (!best.found || sad < best.sad) best = {true, id, sad, off};
    }
  }
  return best;
}

LocalViewOptions Options(int x, int y, int shift, int step, bool panoramic = false) {
  LocalViewOptions o;
  o.set_template_x_size(x);
  o.set_template_y_size(y);
  o.set_vt_shift_match(shift);
  o.set_vt_step_match(step);
  o.set_vt_panoramic(panoramic);
  return o;
}

// Runs views through the local view cells alone, storing created templates.
std::vector<LandmarkEvent> RunViews(const LocalViewOptions& o, const std::vector<std::vector<uint8_t>>& views,
                                    TemplateStore* store_out = nullptr) {
  LocalViewMatcher matcher(o);
  TemplateStore store(matcher.cell_count());
  std::vector<LandmarkEvent> events;
  for (const auto& view : views) {
    LandmarkEvent e = matcher.Decide(matcher.FindBest(store, view), store.size(), true);
    if (e.kind == LandmarkKind::kCreated) store.Add(view, matcher.Bounds(view));
    events.push_back(e);
  }
  if (store_out != nullptr) *store_out = store;
  return events;
}

// A 4x1 template of 100s and views whose SAD to it is exactly `sad`.
class ThresholdTest : public ::testing::Test {
 protected:
  static constexpr double kN = 4 * 255.0;  // the denominator of eq. 1 for 4 cells
  void SetUp() override { options_ = Options(4, 1, 0, 1); }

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
  const std::vector<LandmarkEvent> events = RunViews(Options(4, 1, 0, 1), {{1, 2, 3, 4}});
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].kind, LandmarkKind::kCreated);
  EXPECT_EQ(events[0].id, 0u);
}

TEST(LocalViewTest, TiesGoToTheEarliestTemplate) {
  LocalViewOptions o = Options(4, 1, 0, 1);
  LocalViewMatcher matcher(o);
  TemplateStore store(4);
  const std::vector<uint8_t> a = {10, 20, 30, 40}, b = {12, 20, 30, 40}, c = {8, 20, 30, 40};
  store.Add(a, matcher.Bounds(a));
  store.Add(b, matcher.Bounds(b));  // SAD 1 to the view
  store.Add(c, matcher.Bounds(c));  // SAD 3
  store.Add(b, matcher.Bounds(b));  // SAD 1 again, later
  const std::vector<uint8_t> view = {11, 20, 30, 40};  // SAD 1 to a as well
  const BestMatch best = matcher.FindBest(store, view);
  ASSERT_TRUE(best.found);
  EXPECT_EQ(best.id, 0u);
  EXPECT_EQ(best.sad, 1u);
}

TEST(LocalViewTest, ShiftedViewsMatchAtTheirShift) {
  const LocalViewOptions o = Options(40, 5, 6, 1);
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
  const LocalViewOptions o = Options(60, 4, 0, 5, /*panoramic=*/true);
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

// The pruned search must agree with the exhaustive reference on every decision.
void ExpectAgreesWithReference(const LocalViewOptions& o, const TemplateStore& store,
                               std::span<const uint8_t> view) {
  LocalViewMatcher matcher(o);
  const BestMatch fast = matcher.FindBest(store, view);
  const Reference ref = ReferenceSearch(o, store, view);
  const bool two = UsesTwoThresholds(o);
  const double d = ref.found ? matcher.Distance(ref.sad) : INFINITY;
  const bool relevant = two ? (d <= o.vt_recognize_threshold() || d < o.vt_create_threshold())
                            : d <= o.vt_match_threshold();
  ASSERT_EQ(fast.found, relevant) << "reference d = " << d;
  if (relevant) {
    EXPECT_EQ(fast.id, ref.id);
    EXPECT_EQ(fast.sad, ref.sad);
    EXPECT_EQ(matcher.offsets()[fast.offset_index], ref.offset);
  }
}

TEST(LocalViewTest, PrunedSearchEqualsExhaustiveSearchOnRandomData) {
  std::mt19937 rng(11);
  for (bool panoramic : {false, true}) {
    for (int step : {1, 2}) {
      LocalViewOptions o = Options(24, 6, 3, step, panoramic);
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
        for (auto& v : view) v = static_cast<uint8_t>(std::clamp<int>(v + static_cast<int>(rng() % (2 * noise + 1)) - noise, 0, 255));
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
      LocalViewOptions o = Options(x, y, shift, 1);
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

class NordlandTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!testing::RequireSharedData("nordland/summer")) GTEST_SKIP();
  }
  // Views of Nordland summer frames first .. first + count - 1.
  static std::vector<std::vector<uint8_t>> Views(const LocalViewOptions& o, int first, int count) {
    ViewPreprocessor p(o);
    std::vector<std::vector<uint8_t>> views;
    for (int i = first; i < first + count; ++i) {
      testing::OwnedImage image = testing::LoadImage(testing::NordlandFrame("summer", i), PixelFormat::kBgr8);
      std::vector<uint8_t> cells(static_cast<size_t>(p.cell_count()));
      EXPECT_TRUE(p.Process(image.view(), cells).ok());
      views.push_back(std::move(cells));
    }
    return views;
  }
  static LocalViewOptions NordlandOptions() {
    LocalViewOptions o = Options(32, 16, 2, 1);
    o.set_vt_patch_normalise(2);
    return o;
  }
};

TEST_F(NordlandTest, AFrameMatchesItselfAtDistanceZero) {
  LocalViewOptions o = NordlandOptions();
  o.set_vt_match_threshold(0);  // every frame a template of its own
  const auto views = Views(o, 1, 60);
  TemplateStore store(0);
  RunViews(o, views, &store);
  LocalViewMatcher matcher(o);
  for (int i : {0, 17, 59}) {
    const BestMatch best = matcher.FindBest(store, views[static_cast<size_t>(i)]);
    ASSERT_TRUE(best.found);
    EXPECT_EQ(best.sad, 0u);
    EXPECT_EQ(matcher.Distance(best.sad), 0.0);
    EXPECT_EQ(store.cells(best.id)[0], views[static_cast<size_t>(i)][0]);
  }
}

TEST_F(NordlandTest, ConsecutiveFramesAreCloserThanDistantOnes) {
  LocalViewOptions o = Options(32, 16, 2, 1);
  o.set_vt_match_threshold(1);  // everything relevant, so FindBest reports true distances
  LocalViewMatcher matcher(o);
  auto distance = [&](const std::vector<uint8_t>& a, const std::vector<uint8_t>& b) {
    TemplateStore store(matcher.cell_count());
    store.Add(b, matcher.Bounds(b));
    return matcher.Distance(matcher.FindBest(store, a).sad);
  };
  int closer = 0, pairs = 0;
  double near_sum = 0, far_sum = 0;
  for (int i = 20; i < 2800; i += 70) {  // 40 places along the whole line
    const auto views = Views(o, i, 2);
    const auto distant = Views(o, i + 700, 1);
    const double d_next = distance(views[0], views[1]);
    const double d_far = distance(views[0], distant[0]);
    closer += d_next < d_far;
    near_sum += d_next;
    far_sum += d_far;
    ++pairs;
  }
  EXPECT_GE(closer, pairs * 85 / 100) << closer << " of " << pairs;
  EXPECT_LT(near_sum, 0.7 * far_sum);
}

TEST_F(NordlandTest, PrunedSearchEqualsExhaustiveSearch) {
  LocalViewOptions o = Options(32, 16, 2, 1);
  o.set_vt_create_threshold(0.10);
  o.set_vt_recognize_threshold(0.05);
  const auto views = Views(o, 200, 300);
  LocalViewMatcher matcher(o);
  TemplateStore store(matcher.cell_count());
  for (const auto& view : views) {
    ExpectAgreesWithReference(o, store, view);
    LandmarkEvent e = matcher.Decide(matcher.FindBest(store, view), store.size(), true);
    if (e.kind == LandmarkKind::kCreated) store.Add(view, matcher.Bounds(view));
  }
  EXPECT_GT(store.size(), 30u);
}

TEST_F(NordlandTest, TwoThresholdsCreateFewerTemplatesThanOneAtTheRecognitionThreshold) {
  // Plain grey views: consecutive Nordland frames lie about 0.07 apart, distant ones 0.18.
  LocalViewOptions two = Options(32, 16, 2, 1);
  two.set_vt_create_threshold(0.10);
  two.set_vt_recognize_threshold(0.05);
  LocalViewOptions one_at_sm = Options(32, 16, 2, 1);
  one_at_sm.set_vt_match_threshold(0.05);
  LocalViewOptions one_at_sc = Options(32, 16, 2, 1);
  one_at_sc.set_vt_match_threshold(0.10);
  const auto views = Views(two, 1, 600);
  auto created = [](const std::vector<LandmarkEvent>& events) {
    return std::count_if(events.begin(), events.end(),
                         [](const LandmarkEvent& e) { return e.kind == LandmarkKind::kCreated; });
  };
  auto none = [](const std::vector<LandmarkEvent>& events) {
    return std::count_if(events.begin(), events.end(),
                         [](const LandmarkEvent& e) { return e.kind == LandmarkKind::kNone; });
  };
  const std::vector<LandmarkEvent> two_events = RunViews(two, views);
  const auto n_two = created(two_events);
  const auto n_one_sm = created(RunViews(one_at_sm, views));
  const auto n_one_sc = created(RunViews(one_at_sc, views));
  // Measured: 77 templates against 397 over these 600 frames.
  EXPECT_GT(n_two, 30) << "the thresholds should still make many landmarks";
  EXPECT_LT(n_two * 3, n_one_sm) << "two: " << n_two << ", one at s_m: " << n_one_sm;
  // Creation follows the same rule as one threshold at s_c (d > s_c vs d >= s_c), so the
  // counts agree; the gap only withholds recognitions.
  EXPECT_NEAR(static_cast<double>(n_two), static_cast<double>(n_one_sc), 1.0);
  EXPECT_GT(none(two_events), 0);
}

TEST_F(NordlandTest, EqualThresholdsGiveExactlyTheOneThresholdEvents) {
  LocalViewOptions one = NordlandOptions();
  one.set_vt_match_threshold(0.1);
  LocalViewOptions two = one;
  two.set_vt_create_threshold(0.1);
  two.set_vt_recognize_threshold(0.1);
  const auto views = Views(one, 1, 400);
  const std::vector<LandmarkEvent> a = RunViews(one, views);
  const std::vector<LandmarkEvent> b = RunViews(two, views);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].kind, b[i].kind) << i;
    EXPECT_EQ(a[i].id, b[i].id) << i;
    EXPECT_EQ(a[i].distance, b[i].distance) << i;
    EXPECT_EQ(a[i].shift, b[i].shift) << i;
  }
}

}  // namespace
}  // namespace ratslam

namespace ratslam {
namespace {

// Several threads on one search: the same template, SAD and offset as one thread, ties
// included (equal templates in different threads' ranges go to the lower id).
TEST(ScanPoolTest, SplitSearchesGiveTheOneThreadResult) {
  for (const LocalViewOptions& base : {Options(60, 10, 5, 1), Options(60, 10, 25, 5, /*panoramic=*/true)}) {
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
      for (uint32_t i = 0; i < ScanPool::kMinTemplatesPerThread; ++i) small.Add(templates[i], matcher.Bounds(templates[i]));
      const BestMatch one = matcher.FindBest(small, exact);
      const BestMatch many = matcher.FindBest(small, exact, &pool);
      EXPECT_EQ(many.id, one.id);
      EXPECT_EQ(many.sad, one.sad);
    }
  }
}

}  // namespace
}  // namespace ratslam
