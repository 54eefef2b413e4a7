#include "sim/sim.h"

#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <tuple>

#include <cmath>

#include "core/angles.h"
#include "dataset/dataset_writer.h"
#include "gtest/gtest.h"
#include "sim/routes.h"
#include "tests/test_util.h"

namespace ratslam::sim {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;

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
  EXPECT_NEAR(std::hypot(route.back().pose.x - route.front().pose.x, route.back().pose.y - route.front().pose.y), 0,
              0.41);
  for (size_t i = 1; i < route.size(); ++i) {
    const double step = std::hypot(route[i].pose.x - route[i - 1].pose.x, route[i].pose.y - route[i - 1].pose.y);
    EXPECT_NEAR(step, 0.4, 0.01) << i;  // chords of the corners are a little shorter
  }
}

TEST(SimTest, NoiselessOdometryReproducesTheRoute) {
  const std::vector<TimedPose> route = LoopRoute(50, 30, 1, 2.0, 5.0);
  const std::vector<Odometry> odometry = dataset::OdometryFromRoute(route, OdometryNoise{});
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
  const std::vector<Odometry> a = dataset::OdometryFromRoute(route, noise),
                              b = dataset::OdometryFromRoute(route, noise);
  const std::vector<Odometry> clean = dataset::OdometryFromRoute(route, OdometryNoise{});
  double bias = 0;
  for (size_t i = 1; i < a.size(); ++i) {
    EXPECT_EQ(a[i].v_rot, b[i].v_rot);
    bias += a[i].v_rot - clean[i].v_rot;
  }
  EXPECT_NEAR(bias / (a.size() - 1), 0.1, 0.005);
}

// Crossings a grid route passes, by heading, as (i, j, heading) keys.
struct GridCrossings {
  std::vector<std::tuple<int, int, int>> passes;
};

GridCrossings CrossingsOf(const std::vector<TimedPose>& route, double block) {
  GridCrossings c;
  for (const TimedPose& p : route) {
    const double i = p.pose.x / block, j = p.pose.y / block;
    // Mid-block on a street: which street, and which way.
    const double fi = i - std::floor(i), fj = j - std::floor(j);
    const int heading = static_cast<int>(std::lround(WrapToPi(p.pose.theta) / (kPi / 2)) + 4) % 4;
    if (std::fabs(fi - 0.5) < 0.02 && std::fabs(fj - std::round(fj)) < 0.05) {
      c.passes.emplace_back(static_cast<int>(std::floor(i)), static_cast<int>(std::lround(j)), heading);
    } else if (std::fabs(fj - 0.5) < 0.02 && std::fabs(fi - std::round(fi)) < 0.05) {
      c.passes.emplace_back(static_cast<int>(std::lround(i)) + 1000, static_cast<int>(std::floor(j)), heading);
    }
  }
  return c;
}

TEST(SimTest, GridRoutesStayOnTheStreetsAtTheGivenSpeedAndRevisitThemBothWays) {
  GridRouteOptions o;
  o.seed = 3;
  o.length_m = 3000;
  const std::vector<TimedPose> route = GridRoute(o).value();
  auto same = [](const std::vector<TimedPose>& a, const std::vector<TimedPose>& b) {
    if (a.size() != b.size()) return false;
    for (size_t i = 0; i < a.size(); ++i) {
      if (a[i].t != b[i].t || a[i].pose.x != b[i].pose.x || a[i].pose.y != b[i].pose.y ||
          a[i].pose.theta != b[i].pose.theta) {
        return false;
      }
    }
    return true;
  };
  EXPECT_TRUE(same(route, GridRoute(o).value()));
  o.seed = 4;
  EXPECT_FALSE(same(route, GridRoute(o).value()));
  ASSERT_EQ(route.size(), static_cast<size_t>(3000 / o.speed_mps * o.rate_hz) + 1);
  for (size_t i = 0; i < route.size(); ++i) {
    const Pose2D& p = route[i].pose;
    // Within the lane's wander of some street of the grid, or of a rounded corner.
    const double dx = std::fabs(p.x / o.block_m - std::round(p.x / o.block_m)) * o.block_m;
    const double dy = std::fabs(p.y / o.block_m - std::round(p.y / o.block_m)) * o.block_m;
    const double corner = o.corner_radius_m * (1 - std::sqrt(0.5));
    ASSERT_LE(std::min(dx, dy), o.lane_wander_m + corner + 1e-6) << "frame " << i << " at " << p.x << ", " << p.y;
    ASSERT_GE(p.x, -o.lane_wander_m - 1e-6);
    ASSERT_LE(p.x, o.blocks_x * o.block_m + o.lane_wander_m + 1e-6);
    if (i > 0) {
      const double step = std::hypot(p.x - route[i - 1].pose.x, p.y - route[i - 1].pose.y);
      // The lane wander adds a little, and takes some off on the inside of a corner.
      ASSERT_NEAR(step, o.speed_mps / o.rate_hz, 0.25) << i;
    }
  }
  // A random walk on a 4x3 grid drives streets again, the same way and the other way.
  const GridCrossings c = CrossingsOf(route, o.block_m);
  std::map<std::pair<int, int>, std::set<int>> ways;
  std::map<std::tuple<int, int, int>, int> count;
  for (const auto& [i, j, h] : c.passes) {
    ways[{i, j}].insert(h);
    ++count[{i, j, h}];
  }
  size_t both_ways = 0, same_way_again = 0;
  for (const auto& [street, headings] : ways) both_ways += headings.size() == 2;
  for (const auto& [key, n] : count) same_way_again += n > 1;
  EXPECT_GT(both_ways, 0u);
  EXPECT_GT(same_way_again, 0u);
}

TEST(SimTest, GridRoutesThatMakeNoGridAreRefused) {
  GridRouteOptions o;
  o.blocks_x = 0;
  EXPECT_THAT(GridRoute(o), StatusIs(absl::StatusCode::kInvalidArgument));
  o = {};
  o.speed_mps = 0;
  EXPECT_FALSE(GridRoute(o).ok());
  o = {};
  o.lane_wander_m = o.block_m;
  EXPECT_FALSE(GridRoute(o).ok());
}

TEST(SimTest, GridRoutesWithoutRevisitsNeverPassACrossingTwice) {
  GridRouteOptions o;
  o.seed = 5;
  o.blocks_x = 8;
  o.blocks_y = 8;
  o.length_m = 5000;
  o.lane_wander_m = 0;
  o.revisit = false;
  const std::vector<TimedPose> route = GridRoute(o).value();
  EXPECT_GT(route.size(), 4500u);  // the search finds a drive of (nearly) the length asked
  std::map<std::pair<long, long>, double> first_seen;
  for (const TimedPose& p : route) {
    const long i = std::lround(p.pose.x / o.block_m), j = std::lround(p.pose.y / o.block_m);
    if (std::hypot(p.pose.x - i * o.block_m, p.pose.y - j * o.block_m) > 1) continue;
    auto [it, inserted] = first_seen.try_emplace({i, j}, p.t);
    // The same crossing is passed within a second, not again later.
    EXPECT_LT(p.t - it->second, 1.0) << "crossing " << i << ", " << j << " passed again";
  }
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
        ASSERT_GE(std::hypot(p.pose.x - x, p.pose.y - y), options.road_half_width_m - 1.0)
            << "wall at " << x << "," << y;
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
    ASSERT_TRUE(dataset::WriteDatasetFolder(dataset, dir).ok());
  }
  for (const char* name : {"000000.png", "000039.png", "odometry.csv", "groundtruth.txt"}) {
    std::ifstream fa(fs::path(a) / name, std::ios::binary), fb(fs::path(b) / name, std::ios::binary);
    const std::string sa((std::istreambuf_iterator<char>(fa)), {}), sb((std::istreambuf_iterator<char>(fb)), {});
    EXPECT_FALSE(sa.empty()) << name;
    EXPECT_EQ(sa, sb) << name << " differs between two runs with the same seed";
  }
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> read = dataset::OpenDataset(a, {});
  ASSERT_THAT(read, IsOk());
  ASSERT_EQ((*read)->size(), 40u);
  EXPECT_NEAR((*read)->timestamps()[7], route[7].t, 1e-9);
  ASSERT_TRUE((*read)->truth()[20].has_value());
  EXPECT_NEAR((*read)->truth()[20]->x, route[20].pose.x, 1e-6);
  EXPECT_NEAR((*read)->truth()[20]->theta, route[20].pose.theta, 1e-6);
  ASSERT_EQ((*read)->odometry().size(), 40u);
  EXPECT_GT((*read)->odometry()[5].v_trans, 5);  // 1 m per 0.1 s, with noise

  // A shorter dataset written over it is read alone: no frame of the longer one is left.
  route.resize(25);
  SimulatedDataset shorter(Simulation(World::AlongRoute(5, route, {}), route, options), "test");
  ASSERT_TRUE(dataset::WriteDatasetFolder(shorter, a).ok());
  EXPECT_FALSE(fs::exists(fs::path(a) / "000025.png"));
  read = dataset::OpenDataset(a, {});
  ASSERT_THAT(read, IsOk());
  EXPECT_EQ((*read)->size(), 25u);
  // Side files of another kind of dataset go too (a folder's times.txt, say).
  std::ofstream(fs::path(b) / "times.txt") << "0\n";
  ASSERT_TRUE(dataset::WriteDatasetFolder(shorter, b).ok());
  EXPECT_FALSE(fs::exists(fs::path(b) / "times.txt"));
  EXPECT_TRUE(fs::exists(fs::path(b) / "odometry.csv"));
}

}  // namespace
}  // namespace ratslam::sim
