#include "eval/sim.h"

#include <cmath>

#include "core/angles.h"
#include "gtest/gtest.h"

namespace ratslam::sim {
namespace {

TEST(SimTest, SameSeedSameBytesOtherSeedOtherWorld) {
  CameraOptions camera;
  std::vector<uint8_t> a, b, c;
  World(3).Render({0, -15, 0}, camera, 1.0, a);
  World(3).Render({0, -15, 0}, camera, 1.0, b);
  World(4).Render({0, -15, 0}, camera, 1.0, c);
  ASSERT_EQ(a.size(), static_cast<size_t>(camera.width * camera.height));
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
}

TEST(SimTest, ImagesShowSkyAboveAndGroundBelow) {
  CameraOptions camera;
  std::vector<uint8_t> image;
  World(3).Render({0, -15, 0}, camera, 1.0, image);
  // The top row is sky (bright), the bottom row ground (darker); walls vary in between.
  const int middle = camera.width / 2;  // looking along the bottom side at the far arena wall
  EXPECT_GT(image[middle], 150);
  EXPECT_LT(image[(camera.height - 1) * camera.width + middle], 130);
}

TEST(SimTest, LoopRouteClosesAndMovesAtTheGivenSpeed) {
  const std::vector<TimedPose> route = LoopRoute(50, 30, 1, 2.0, 5.0);
  const double r = 6;  // 0.2 * min(50, 30)
  const double length = 2 * (50 - 2 * r) + 2 * (30 - 2 * r) + kTwoPi * r;
  EXPECT_EQ(route.size(), static_cast<size_t>(std::floor(length / 2.0 * 5.0)) + 1);
  EXPECT_NEAR(route.front().pose.x, 0, 1e-9);
  EXPECT_NEAR(route.front().pose.y, -15, 1e-9);
  EXPECT_NEAR(std::hypot(route.back().pose.x - route.front().pose.x, route.back().pose.y - route.front().pose.y),
              0, 0.41);
  for (size_t i = 1; i < route.size(); ++i) {
    const double step = std::hypot(route[i].pose.x - route[i - 1].pose.x, route[i].pose.y - route[i - 1].pose.y);
    EXPECT_NEAR(step, 0.4, 0.01) << i;  // chords of the corners are a little shorter
  }
}

TEST(SimTest, NoiselessOdometryReproducesTheRoute) {
  const std::vector<TimedPose> route = LoopRoute(50, 30, 1, 2.0, 5.0);
  const std::vector<Odometry> odometry = eval::OdometryFromRoute(route, OdometryNoise{});
  Pose2D p = route.front().pose;
  for (size_t i = 1; i < route.size(); ++i) {
    const double dt = route[i].t - route[i - 1].t;
    // Integrate along the chord: half the turn, the move, the other half.
    p.theta += odometry[i].v_rot * dt / 2;
    p.x += odometry[i].v_trans * dt * std::cos(p.theta);
    p.y += odometry[i].v_trans * dt * std::sin(p.theta);
    p.theta += odometry[i].v_rot * dt / 2;
  }
  // Exact on straights and arcs; samples that straddle a junction are off by millimetres.
  EXPECT_NEAR(p.x, route.back().pose.x, 0.01);
  EXPECT_NEAR(p.y, route.back().pose.y, 0.01);
}

TEST(SimTest, NoiseIsSeededAndBiasShowsUp) {
  const std::vector<TimedPose> route = LoopRoute(50, 30, 1, 2.0, 5.0);
  OdometryNoise noise;
  noise.seed = 9;
  noise.rot_bias = 0.1;
  noise.rot_sigma = 0.01;
  const std::vector<Odometry> a = eval::OdometryFromRoute(route, noise), b = eval::OdometryFromRoute(route, noise);
  const std::vector<Odometry> clean = eval::OdometryFromRoute(route, OdometryNoise{});
  double bias = 0;
  for (size_t i = 1; i < a.size(); ++i) {
    EXPECT_EQ(a[i].v_rot, b[i].v_rot);
    bias += a[i].v_rot - clean[i].v_rot;
  }
  EXPECT_NEAR(bias / (a.size() - 1), 0.1, 0.005);
}

}  // namespace
}  // namespace ratslam::sim
