#include "eval/sim.h"

#include <filesystem>
#include <fstream>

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

namespace ratslam::sim {
namespace {

namespace fs = std::filesystem;

// A winding route with a crossing: an S, then back across it.
std::vector<TimedPose> TestRoute() {
  std::vector<TimedPose> route;
  double x = 0, y = 0, th = 0;
  for (int i = 0; i < 600; ++i) {
    const double turn = (i > 100 && i < 160) ? 0.026 : (i > 300 && i < 360) ? -0.026 : (i > 420 && i < 480) ? 0.026 : 0;
    th += turn;
    x += std::cos(th);
    y += std::sin(th);
    route.push_back({0.1 * i, {x, y, th}});
  }
  return route;
}

TEST(TownTest, NothingStandsOnTheRoad) {
  const std::vector<TimedPose> route = TestRoute();
  RouteWorldOptions options;
  const World town = World::AlongRoute(3, route, options);
  size_t facades = 0;
  for (const Wall& w : town.walls()) {
    facades += w.kind == WallKind::kFacade;
    for (int k = 0; k <= 4; ++k) {
      const double x = w.x0 + (w.x1 - w.x0) * k / 4, y = w.y0 + (w.y1 - w.y0) * k / 4;
      for (const TimedPose& p : route) {
        ASSERT_GE(std::hypot(p.pose.x - x, p.pose.y - y), options.road_half_width_m - 1.0) << "wall at " << x << "," << y;
      }
    }
  }
  // About two rows a side every facade width along 600 m, less gaps and bends.
  EXPECT_GT(facades, 150u);
}

TEST(TownTest, StreetsDrivenTwiceGetTheirBuildingsOnce) {
  std::vector<TimedPose> once = TestRoute();
  once.resize(200);
  std::vector<TimedPose> twice = once;
  for (const TimedPose& p : once) twice.push_back({p.t + 100, p.pose});
  EXPECT_EQ(World::AlongRoute(3, once, {}).walls().size(), World::AlongRoute(3, twice, {}).walls().size());
}

TEST(TownTest, WrittenDatasetsAreReproducibleAndReadBack) {
  SimulationOptions options;
  options.seed = 5;
  options.pixel_noise = 3;
  options.lighting_change = 0.3;
  options.noise.trans_sigma = 0.1;
  std::vector<TimedPose> route = TestRoute();
  route.resize(40);
  const std::string a = (fs::path(::testing::TempDir()) / "town_a").string();
  const std::string b = (fs::path(::testing::TempDir()) / "town_b").string();
  for (const std::string& dir : {a, b}) {
    fs::remove_all(dir);
    SimulatedDataset dataset(Simulation(World::AlongRoute(5, route, {}), route, options), "test");
    ASSERT_TRUE(WriteDatasetFolder(dataset, dir).ok());
  }
  for (const char* name : {"000000.png", "000039.png", "odometry.csv", "groundtruth.txt"}) {
    std::ifstream fa(fs::path(a) / name, std::ios::binary), fb(fs::path(b) / name, std::ios::binary);
    const std::string sa((std::istreambuf_iterator<char>(fa)), {}), sb((std::istreambuf_iterator<char>(fb)), {});
    EXPECT_FALSE(sa.empty()) << name;
    EXPECT_EQ(sa, sb) << name << " differs between two runs with the same seed";
  }
  absl::StatusOr<std::unique_ptr<eval::Dataset>> read = eval::OpenDataset(a, {});
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ((*read)->size(), 40u);
  EXPECT_NEAR((*read)->timestamps()[7], route[7].t, 1e-9);
  ASSERT_TRUE((*read)->truth()[20].has_value());
  EXPECT_NEAR((*read)->truth()[20]->x, route[20].pose.x, 1e-6);
  EXPECT_NEAR((*read)->truth()[20]->theta, route[20].pose.theta, 1e-6);
  ASSERT_EQ((*read)->odometry().size(), 40u);
  EXPECT_GT((*read)->odometry()[5].v_trans, 5);  // 1 m per 0.1 s, with noise
}

}  // namespace
}  // namespace ratslam::sim
