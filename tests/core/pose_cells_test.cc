#include "core/pose_cells.h"

#include <cmath>
#include <cstring>
#include <numeric>
#include <random>

#include "core/angles.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/core/pose_cells_reference.h"

namespace ratslam {
namespace {

PoseCellOptions Options() {
  PoseCellOptions o;
  o.set_pc_dim_xy(30);
  o.set_pc_cell_x_size(1.0);
  return o;
}

double Sum(const PoseCellState& s) { return std::accumulate(s.activity.begin(), s.activity.end(), 0.0); }

// Signed ring difference b - a on n cells, in (-n/2, n/2].
double RingDelta(double a, double b, int n) {
  double d = std::fmod(b - a, n);
  if (d > n / 2.0) d -= n;
  if (d <= -n / 2.0) d += n;
  return d;
}

TEST(PoseCellsTest, StartsWithAllActivityInTheCentre) {
  PoseCellNetwork net(Options());
  PoseCellState s = net.InitialState();
  EXPECT_EQ(s.best_x, 15);
  EXPECT_EQ(s.best_y, 15);
  EXPECT_EQ(s.best_th, 18);
  EXPECT_EQ(Sum(s), 1.0);
  for (int i = 0; i < 20; ++i) net.Step(s, 0, 0);
  EXPECT_NEAR(s.best_x, 15, 1e-9);
  EXPECT_NEAR(s.best_y, 15, 1e-9);
  EXPECT_NEAR(s.best_th, 18, 1e-9);
}

TEST(PoseCellsTest, ActivityStaysNormalisedAndNonNegative) {
  PoseCellNetwork net(Options());
  PoseCellState s = net.InitialState();
  for (int i = 0; i < 50; ++i) {
    net.Step(s, 0.3 * std::sin(i * 0.1), 0.05);
    EXPECT_NEAR(Sum(s), 1.0, 1e-12);
    for (double v : s.activity) ASSERT_TRUE(v >= 0 && std::isfinite(v));
  }
}

// Moves the settled packet by `steps` steps of `cells` cells; returns the decoded motion.
std::pair<double, double> Drive(int steps, double cells) {
  PoseCellNetwork net(Options());
  PoseCellState s = net.InitialState();
  for (int i = 0; i < 5; ++i) net.Step(s, 0, 0);  // let the packet settle
  const double x0 = s.best_x, y0 = s.best_y;
  for (int i = 0; i < steps; ++i) net.Step(s, cells, 0);
  EXPECT_NEAR(s.best_th, 18, 1e-6);
  return {RingDelta(x0, s.best_x, 30), RingDelta(y0, s.best_y, 30)};
}

TEST(PoseCellsTest, TranslationMovesThePeakAlongItsHeading) {
  // The centre layer's heading is 18 * 10 degrees = pi: motion goes towards -x.
  const auto [dx, dy] = Drive(24, 0.25);  // commanded: 6 cells
  // The packet spans a few theta layers whose headings fan out around pi (their cosines
  // average about 0.99), and every iteration's inhibition trims the edge that the
  // interpolation smeared: the network moves at a steady ~94% of the command at a
  // quarter cell per step, as OpenRatSLAM's does.
  EXPECT_NEAR(dx, -6.0, 0.45);
  EXPECT_NEAR(dy, 0.0, 1e-6);
  // Steady: twice the command, twice the motion.
  const auto [dx2, dy2] = Drive(48, 0.25);
  EXPECT_NEAR(dx2 / dx, 2.0, 0.02);
  EXPECT_NEAR(dy2, 0.0, 1e-6);
  // The drag is per network iteration: the same distance in half as many steps loses less.
  const auto [dx3, dy3] = Drive(12, 0.5);
  EXPECT_NEAR(dx3, -6.0, 0.1);
  EXPECT_NEAR(dy3, 0.0, 1e-6);
}

TEST(PoseCellsTest, LargeStepsAndCellSizeAreHonoured) {
  // Metres are divided by pc_cell_x_size, and one step may cross several cells
  // (OpenRatSLAM supports at most one cell per step).
  PoseCellOptions coarse = Options();
  coarse.set_pc_cell_x_size(2.0);
  PoseCellNetwork net(coarse);
  PoseCellState s = net.InitialState();
  net.Step(s, 7.0, 0);  // 3.5 cells
  EXPECT_NEAR(RingDelta(15, s.best_x, 30), -3.5, 0.1);
  EXPECT_NEAR(RingDelta(15, s.best_y, 30), 0.0, 1e-9);
}

TEST(PoseCellsTest, RotationMovesThePeakInTheta) {
  PoseCellNetwork net(Options());
  PoseCellState s = net.InitialState();
  for (int i = 0; i < 5; ++i) net.Step(s, 0, 0);
  const double cell = kTwoPi / 36;
  for (int i = 0; i < 10; ++i) net.Step(s, 0, cell);
  EXPECT_NEAR(RingDelta(18, s.best_th, 36), 10.0, 0.05);
  for (int i = 0; i < 4; ++i) net.Step(s, 0, -2.5 * cell);
  EXPECT_NEAR(RingDelta(18, s.best_th, 36), 0.0, 0.05);
  EXPECT_NEAR(s.best_x, 15, 1e-6);
}

TEST(PoseCellsTest, InjectionAtAStoredTemplateRelocalisesThePeak) {
  PoseCellNetwork net(Options());
  PoseCellState s = net.InitialState();
  // Two old templates stored at (5, 25, 3), seen alternately so neither habituates.
  for (int i = 0; i < 40; ++i) {
    net.OnLandmark(s, static_cast<uint32_t>(i % 2), false, 5, 25, 3, 100, 0);
    net.Step(s, 0, 0);
  }
  EXPECT_NEAR(RingDelta(5, s.best_x, 30), 0, 0.5);
  EXPECT_NEAR(RingDelta(25, s.best_y, 30), 0, 0.5);
  EXPECT_NEAR(RingDelta(3, s.best_th, 36), 0, 0.5);
  EXPECT_LT(net.DistanceTo(s, 5, 25, 3), 0.5);
}

TEST(PoseCellsTest, TheTenNewestTemplatesInjectNothing) {
  PoseCellNetwork net(Options());
  PoseCellState a = net.InitialState(), b = net.InitialState();
  net.OnLandmark(a, 5, false, 2, 2, 2, /*template_count=*/15, 0);  // among the 10 newest
  EXPECT_EQ(a.activity, b.activity);
  net.OnLandmark(a, 9, false, 2, 2, 2, /*template_count=*/10, 0);  // the 10 newest of 10
  EXPECT_EQ(a.activity, b.activity);
  net.OnLandmark(a, 4, false, 2, 2, 2, /*template_count=*/15, 0);  // old enough
  EXPECT_NE(a.activity, b.activity);
}

// As OpenRatSLAM (its unsigned guard wraps): a map of fewer than 10 templates has none to
// leave out yet.
TEST(PoseCellsTest, AYoungMapsTemplatesInject) {
  PoseCellNetwork net(Options());
  PoseCellState a = net.InitialState(), b = net.InitialState();
  net.OnLandmark(a, 3, false, 2, 2, 2, /*template_count=*/9, 0);
  EXPECT_NE(a.activity, b.activity);
}

TEST(PoseCellsTest, RepeatedTemplatesHabituateAndRecover) {
  PoseCellOptions o = Options();
  PoseCellNetwork net(o);
  PoseCellState s = net.InitialState();
  auto injected = [&](uint32_t id) {
    const double before = Sum(s);
    net.OnLandmark(s, id, false, 1, 1, 1, 100, 0);
    return Sum(s) - before;
  };
  const double first = injected(7);
  EXPECT_NEAR(first, 0.15 * (30 - std::exp(1.2)) / 30, 1e-12);
  const double second = injected(7);  // still current: decay 2
  EXPECT_NEAR(second, 0.15 * (30 - std::exp(1.2 * 2)) / 30, 1e-12);
  EXPECT_EQ(injected(7), 0.0);  // decay 2.95: exp(1.2 d) > 30, no energy
  ASSERT_EQ(s.decays.size(), 1u);
  EXPECT_EQ(s.decays[0].template_id, 7u);
  // Other landmarks let it recover by pc_vt_restore per frame, down to the floor.
  for (int i = 0; i < 100; ++i) injected(static_cast<uint32_t>(20 + i % 2));
  EXPECT_TRUE(s.decays.empty() || s.decays[0].template_id != 7u);
  EXPECT_NEAR(injected(7), first, 1e-12);
}

TEST(PoseCellsTest, DistanceWrapsOnEveryAxis) {
  PoseCellNetwork net(Options());
  PoseCellState s = net.InitialState();
  s.best_x = 29.5;
  s.best_y = 0.5;
  s.best_th = 35.5;
  EXPECT_NEAR(net.DistanceTo(s, 0.5, 29.5, 0.5), std::sqrt(3.0), 1e-12);
  s.vt_delta_th = 1.0;  // the heading is compared corrected by the view's offset
  EXPECT_NEAR(net.DistanceTo(s, 0.5, 29.5, 34.5), std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(net.RelativeRad(s), kTwoPi / 36, 1e-12);
}

}  // namespace
}  // namespace ratslam

namespace ratslam {
namespace {

// The network touches only the theta layers that can hold activity; the full-volume
// reference computes every cell. They must agree bit for bit, on long random drives with
// injections, on rings where the packet wraps, and on networks too small for any layer to
// be skipped.
TEST(PoseCellsTest, StepEqualsTheFullVolumeReferenceBitForBit) {
  struct Case {
    int xy, th, e_dim, i_dim;
  };
  for (const Case& c :
       {Case{30, 36, 7, 5}, Case{21, 36, 7, 5}, Case{12, 8, 7, 5}, Case{10, 5, 3, 3}, Case{16, 20, 5, 7}}) {
    SCOPED_TRACE(::testing::Message() << c.xy << "x" << c.xy << "x" << c.th);
    PoseCellOptions o;
    o.set_pc_dim_xy(c.xy);
    o.set_pc_dim_th(c.th);
    o.set_pc_w_e_dim(c.e_dim);
    o.set_pc_w_i_dim(c.i_dim);
    o.set_pc_cell_x_size(1.0);
    ASSERT_TRUE(ValidateOptions([&] {
                  RatSlamOptions r;
                  *r.mutable_pose_cells() = o;
                  return r;
                }())
                    .ok());
    PoseCellNetwork fast(o);
    testing::ReferencePoseCellNetwork reference(o);
    PoseCellState a = fast.InitialState();
    PoseCellState b = reference.InitialState();
    std::mt19937 rng(static_cast<unsigned>(c.xy * 100 + c.th));
    std::uniform_real_distribution<double> unit(0, 1);
    uint32_t templates = 20;
    for (int step = 0; step < 300; ++step) {
      const double translation = step % 7 == 0 ? 0.0 : 3.0 * unit(rng);
      const double rotation = step % 5 == 0 ? 0.0 : 0.6 * unit(rng) - 0.3;
      fast.Step(a, translation, rotation);
      reference.Step(b, translation, rotation);
      if (step % 11 == 0) {
        // A view recognised elsewhere: a second packet appears far from the first.
        const double x = c.xy * unit(rng), y = c.xy * unit(rng), th = c.th * unit(rng);
        const uint32_t id = static_cast<uint32_t>(rng() % 5);
        fast.OnLandmark(a, id, false, x, y, th, templates, 0.0);
        fast.OnLandmark(b, id, false, x, y, th, templates, 0.0);  // injection is not what differs
        ++templates;
      }
      ASSERT_EQ(a.activity.size(), b.activity.size());
      ASSERT_EQ(std::memcmp(a.activity.data(), b.activity.data(), a.activity.size() * sizeof(double)), 0)
          << "step " << step;
      ASSERT_EQ(a.best_x, b.best_x) << step;
      ASSERT_EQ(a.best_y, b.best_y) << step;
      ASSERT_EQ(a.best_th, b.best_th) << step;
    }
  }
}

}  // namespace
}  // namespace ratslam
