// The core's components on real pictures from ../shared/data (Nordland, a KITTI clip). The
// pictures are PNG files, which only OpenCV decodes here, so these tests are a binary of
// their own, core_image_tests (the core, tests/test_images.h and no eval), and core_tests
// links neither OpenCV nor eval. Each test is skipped where its data is absent.
#include <cmath>
#include <cstdio>
#include <memory>
#include <vector>

#include "core/engine.h"
#include "core/local_view.h"
#include "core/options.h"
#include "core/view_preprocessor.h"
#include "core/visual_odometry.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/core/local_view_reference.h"
#include "tests/test_images.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::ExpectAgreesWithReference;
using ::ratslam::testing::IsOk;
using ::ratslam::testing::OwnedImage;
using ::ratslam::testing::RunViews;
using ::ratslam::testing::TemplateOptions;

// The local view on Nordland frames (from tests/core/local_view_test.cc).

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
    LocalViewOptions o = TemplateOptions(32, 16, 2, 1);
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
  LocalViewOptions o = TemplateOptions(32, 16, 2, 1);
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
  LocalViewOptions o = TemplateOptions(32, 16, 2, 1);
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
  LocalViewOptions two = TemplateOptions(32, 16, 2, 1);
  two.set_vt_create_threshold(0.10);
  two.set_vt_recognize_threshold(0.05);
  LocalViewOptions one_at_sm = TemplateOptions(32, 16, 2, 1);
  one_at_sm.set_vt_match_threshold(0.05);
  LocalViewOptions one_at_sc = TemplateOptions(32, 16, 2, 1);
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

// The view preprocessor on a Nordland frame (from tests/core/view_preprocessor_test.cc).

TEST(ViewPreprocessorTest, RealNordlandFrameGivesIntensitiesInUnitRange) {
  if (!testing::RequireSharedData("nordland/summer")) return;
  OwnedImage image = testing::LoadImage(testing::NordlandFrame("summer", 100), PixelFormat::kBgr8);
  LocalViewOptions options;
  options.set_template_x_size(32);
  options.set_template_y_size(16);
  options.set_vt_shift_match(0);
  options.set_vt_patch_normalise(2);
  ViewPreprocessor p(options);
  std::vector<uint8_t> cells(static_cast<size_t>(p.cell_count()));
  EXPECT_THAT(p.Process(image.view(), cells), IsOk());
  for (size_t i = 0; i < cells.size(); ++i) {
    const double v = p.intensities()[i];
    ASSERT_TRUE(v >= 0 && v <= 1) << v;
    EXPECT_EQ(cells[i], std::lround(v * 255));
  }
}

// Visual odometry on a KITTI clip (from tests/core/visual_odometry_test.cc).

TEST(VisualOdometryTest, RealKittiClipGivesPlausibleMotion) {
  if (!testing::RequireSharedData("kitti_clips/sequences/06/image_0")) return;
  VisualOdometryOptions o;
  o.set_camera_fov_deg(82);
  VisualOdometry vo(o);
  VisualOdometryState state;
  double total_rot = 0;
  for (int i = 0; i <= 20; ++i) {
    char name[128];
    std::snprintf(name, sizeof(name), "kitti_clips/sequences/06/image_0/%06d.png", i);
    OwnedImage image = testing::LoadImage(testing::SharedDataPath(name), PixelFormat::kGray8);
    ASSERT_TRUE(vo.CheckImage(image.view()).ok());
    const Odometry odo = vo.Process(image.view(), 0.1, state);
    EXPECT_TRUE(std::isfinite(odo.v_trans) && std::isfinite(odo.v_rot));
    EXPECT_GE(odo.v_trans, 0);
    EXPECT_LE(odo.v_trans, o.vtrans_max());
    total_rot += odo.v_rot * 0.1;
  }
  // KITTI 06 starts on a straight road: no large turn in two seconds.
  EXPECT_LT(std::fabs(total_rot), 0.5);
}

// The engine on a KITTI clip, with visual odometry (from tests/core/engine_test.cc).

TEST(EngineRealDataTest, ShippedKittiConfigRunsOnARealKittiClipWithVisualOdometry) {
  if (!testing::RequireSharedData("kitti_clips/sequences/06/image_0")) GTEST_SKIP();
  absl::StatusOr<RatSlamOptions> options = LoadOptionsFile(testing::SourcePath("config/kitti_two_threshold.pbtxt"));
  ASSERT_THAT(options, IsOk());
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(*options);
  ASSERT_TRUE(engine.ok());
  std::unique_ptr<Map> map = (*engine)->NewMap();
  Agent agent = (*engine)->NewAgent();
  std::FILE* times = std::fopen(testing::SharedDataPath("kitti_clips/sequences/06/times.txt").c_str(), "r");
  ASSERT_NE(times, nullptr);
  FrameResult r;
  double path = 0;
  Pose2D previous;
  for (int i = 0; i <= 50; ++i) {
    double t = 0;
    ASSERT_EQ(std::fscanf(times, "%lf", &t), 1);
    char name[128];
    std::snprintf(name, sizeof(name), "kitti_clips/sequences/06/image_0/%06d.png", i);
    testing::OwnedImage image = testing::LoadImage(testing::SharedDataPath(name), PixelFormat::kGray8);
    Frame f;
    f.timestamp = t;
    f.image = image.view();  // no odometry: visual odometry
    ASSERT_TRUE((*engine)->Step(*map, agent, f, &r).ok()) << i;
    EXPECT_TRUE(r.visual_odometry);
    if (i > 0) path += std::hypot(r.pose.x - previous.x, r.pose.y - previous.y);
    previous = r.pose;
  }
  std::fclose(times);
  EXPECT_GT(path, 1.0);
  EXPECT_GE(map->templates().size(), 2u);
  EXPECT_GE(map->graph().size(), 1u);
}

}  // namespace
}  // namespace ratslam
