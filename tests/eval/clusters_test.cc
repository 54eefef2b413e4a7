#include "eval/clusters.h"

#include <cmath>

#include "core/view_preprocessor.h"
#include "gtest/gtest.h"
#include "tests/test_images.h"
#include "tests/test_util.h"

namespace ratslam::eval {
namespace {

constexpr double kN = 4 * 255.0;  // the denominator of eq. 1 for 4 cells

LocalViewOptions FourCells() {
  LocalViewOptions o;
  o.set_template_x_size(4);
  o.set_template_y_size(1);
  o.set_vt_shift_match(0);
  return o;
}

// Templates A (all 100), B (all 200), C (all 30); objects of A at SAD 0, 4, 8 from its
// centre, of B at 0 and 12, C alone, and one frame in no cluster.
TEST(ClustersTest, HandBuiltClustersGiveTheMetricsOfTheEquations) {
  const LocalViewMatcher matcher(FourCells());
  TemplateStore templates(4);
  for (uint8_t level : {100, 200, 30}) {
    const std::vector<uint8_t> t(4, level);
    templates.Add(t, matcher.Bounds(t));
  }
  const std::vector<std::vector<uint8_t>> frames = {{100, 100, 100, 100}, {104, 100, 100, 100},
                                                    {108, 100, 100, 100},                        // A
                                                    {200, 200, 200, 200}, {212, 200, 200, 200},  // B
                                                    {30, 30, 30, 30},                            // C
                                                    {150, 150, 150, 150}};                       // none
  const std::vector<std::optional<uint32_t>> cluster = {0, 0, 0, 1, 1, 2, std::nullopt};
  std::vector<uint8_t> views;
  for (const auto& f : frames) views.insert(views.end(), f.begin(), f.end());
  const ClusterReport r = ComputeClusters(matcher, templates, views, cluster);

  ASSERT_EQ(r.clusters.size(), 3u);
  EXPECT_EQ(r.objects, 6u);
  EXPECT_EQ(r.outliers, 1u);
  const ClusterStats& a = r.clusters[0];
  EXPECT_EQ(a.objects, 3u);
  EXPECT_DOUBLE_EQ(a.radius, 8 / kN);  // eq. 8
  EXPECT_DOUBLE_EQ(a.mean_distance, 4 / kN);
  EXPECT_DOUBLE_EQ(a.nearest_other, 280 / kN);  // C's object: 4 x 70
  EXPECT_DOUBLE_EQ(a.dunn, 280.0 / 8);
  const ClusterStats& b = r.clusters[1];
  EXPECT_DOUBLE_EQ(b.radius, 12 / kN);
  EXPECT_DOUBLE_EQ(b.nearest_other, 392 / kN);  // A's (108, 100, 100, 100)
  const ClusterStats& c = r.clusters[2];
  EXPECT_EQ(c.objects, 1u);
  EXPECT_EQ(c.radius, 0);
  EXPECT_TRUE(std::isinf(c.dunn));
  EXPECT_EQ(r.infinite_dunn, 1u);
  EXPECT_DOUBLE_EQ(r.mean_objects, 2.0);
  EXPECT_DOUBLE_EQ(r.mean_radius, 20 / kN / 3);
  EXPECT_DOUBLE_EQ(r.mean_dunn, (280.0 / 8 + 392.0 / 12) / 2);
  // eq. 6: the closest objects of different clusters are A's (100, ...) and C's (30, ...)
  // 4 x 70 apart; eq. 10 divides by the largest radius, B's.
  EXPECT_DOUBLE_EQ(r.min_separation, 280 / kN);
  EXPECT_DOUBLE_EQ(r.dunn_index, 280.0 / 12);
}

TEST(ClustersTest, TwoThresholdClustersOnNordlandAreTighterAndBetterSeparated) {
  if (!ratslam::testing::RequireSharedData("nordland/summer")) GTEST_SKIP();
  auto run = [](LocalViewOptions o) {
    o.set_template_x_size(32);
    o.set_template_y_size(16);
    o.set_vt_shift_match(2);
    ViewPreprocessor p(o);
    LocalViewMatcher m(o);
    TemplateStore store(m.cell_count());
    std::vector<uint8_t> views;
    std::vector<std::optional<uint32_t>> cluster;
    std::vector<uint8_t> cells(static_cast<size_t>(m.cell_count()));
    for (int i = 1; i <= 600; ++i) {
      auto image = ratslam::testing::LoadImage(ratslam::testing::NordlandFrame("summer", i), PixelFormat::kBgr8);
      EXPECT_TRUE(p.Process(image.view(), cells).ok());
      const LandmarkEvent e = m.Decide(m.FindBest(store, cells), store.size(), true);
      if (e.kind == LandmarkKind::kCreated) store.Add(cells, m.Bounds(cells));
      cluster.push_back(e.kind == LandmarkKind::kNone ? std::nullopt : std::optional<uint32_t>(e.id));
      views.insert(views.end(), cells.begin(), cells.end());
    }
    return ComputeClusters(m, store, views, cluster);
  };
  LocalViewOptions one;
  one.set_vt_match_threshold(0.10);
  LocalViewOptions two;
  two.set_vt_create_threshold(0.10);
  two.set_vt_recognize_threshold(0.05);
  const ClusterReport a = run(one), b = run(two);
  EXPECT_EQ(a.clusters.size(), b.clusters.size());  // the same creations (see local_view_test)
  EXPECT_EQ(a.outliers, 0u);
  EXPECT_GT(b.outliers, 0u);
  EXPECT_GT(a.mean_objects, b.mean_objects);
  EXPECT_GT(a.mean_radius, b.mean_radius);                // more compact
  EXPECT_GT(b.mean_nearest_other, a.mean_nearest_other);  // better separated
  EXPECT_GT(b.mean_dunn, a.mean_dunn);
  EXPECT_LE(a.mean_radius, 0.10 + 1e-12);  // nothing is recognised beyond s_th
  EXPECT_LE(b.mean_radius, 0.05 + 1e-12);
}

}  // namespace
}  // namespace ratslam::eval
