// ratslam-sim: renders a camera's view at every pose of a route through a procedural town
// and writes an image-folder dataset (000000.png ..., odometry.csv, groundtruth.txt,
// sim.json) that `ratslam-eval run --dataset` reads.
//
//   ratslam-sim --route loop|grid|kitti:POSES|tum:FILE --out DIR [--seed S] [options]
//
// The same seed gives the same bytes.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>

#include "CLI/CLI.hpp"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "dataset/dataset_writer.h"
#include "nlohmann/json.hpp"
#include "sim/routes.h"
#include "sim/sim.h"

namespace ratslam {
namespace {

struct Args {
  std::string route = "loop";
  std::string times;
  std::string world = "auto";
  std::string out;
  uint64_t seed = 7;
  sim::SimulationOptions sim;
  sim::RouteWorldOptions town;
  // The generated loop (2 m/s at 5 Hz unless given) and street grid (10 m/s at 10 Hz).
  int laps = 2;
  double loop_width = 50, loop_depth = 30;
  std::optional<double> speed, rate;
  sim::GridRouteOptions grid;
  bool no_revisit = false;
  uint32_t arena_styles = sim::World::kDefaultStyles;
  // A part of the route.
  size_t first = 0, step = 1, count = 0;
  bool quiet = false;
};

int Main(const Args& args) {
  std::vector<dataset::TimedPose> route;
  if (args.route == "loop") {
    route = sim::LoopRoute(args.loop_width, args.loop_depth, args.laps, args.speed.value_or(2), args.rate.value_or(5));
  } else if (args.route == "grid") {
    sim::GridRouteOptions grid = args.grid;
    grid.speed_mps = args.speed.value_or(grid.speed_mps);
    grid.rate_hz = args.rate.value_or(grid.rate_hz);
    grid.revisit = !args.no_revisit;
    absl::StatusOr<std::vector<dataset::TimedPose>> generated = sim::GridRoute(grid);
    if (!generated.ok()) {
      std::fprintf(stderr, "ratslam-sim: %s\n", std::string(generated.status().message()).c_str());
      return 2;
    }
    route = std::move(*generated);
  } else if (absl::StartsWith(args.route, "kitti:") || absl::StartsWith(args.route, "tum:")) {
    const bool kitti = absl::StartsWith(args.route, "kitti:");
    const std::string path = args.route.substr(kitti ? 6 : 4);
    absl::StatusOr<std::vector<dataset::TimedPose>> read =
        kitti ? sim::ReadKittiRoute(path, args.times) : sim::ReadTumRoute(path);
    if (!read.ok()) {
      std::fprintf(stderr, "ratslam-sim: %s\n", std::string(read.status().message()).c_str());
      return 2;
    }
    route = std::move(*read);
  } else {
    std::fprintf(stderr, "ratslam-sim: --route must be loop, grid, kitti:POSES_FILE or tum:TRAJECTORY_FILE\n");
    return 2;
  }
  std::vector<dataset::TimedPose> part;
  for (size_t i = args.first; i < route.size() && (args.count == 0 || part.size() < args.count); i += args.step) {
    part.push_back(route[i]);
  }
  if (part.size() < 2) {
    std::fprintf(stderr, "ratslam-sim: the route has %zu poses from --first %zu; at least 2 are needed\n", part.size(),
                 args.first);
    return 2;
  }
  const bool town = args.world == "town" || (args.world == "auto" && args.route != "loop");
  sim::World world =
      town ? sim::World::AlongRoute(args.seed, part, args.town) : sim::World(args.seed, args.arena_styles);
  sim::SimulationOptions options = args.sim;
  options.seed = args.seed;
  sim::Simulation simulation(std::move(world), part, options);
  const size_t walls = simulation.world().walls().size();
  sim::SimulatedDataset dataset(std::move(simulation), "simulated");

  const bool tty = isatty(STDERR_FILENO);
  std::fprintf(stderr, "ratslam-sim: %zu frames of %dx%d pixels along %s in a %s of %zu walls, into %s\n", part.size(),
               options.camera.width, options.camera.height, args.route.c_str(), town ? "town" : "arena", walls,
               args.out.c_str());
  absl::Status s = dataset::WriteDatasetFolder(dataset, args.out, [&](size_t done, size_t total) {
    if (args.quiet) return;
    if (tty && (done % 20 == 0 || done == total)) {
      std::fprintf(stderr, "\r%zu/%zu frames", done, total);
      if (done == total) std::fprintf(stderr, "\n");
    } else if (!tty && (done * 10 / total != (done - 1) * 10 / total || done == total)) {
      std::fprintf(stderr, "%zu%%\n", done * 100 / total);
    }
  });
  if (!s.ok()) {
    std::fprintf(stderr, "ratslam-sim: %s\n", std::string(s.message()).c_str());
    return 1;
  }
  const nlohmann::json info = {
      {"route", args.route},
      {"route_seed", args.route == "grid" ? nlohmann::json(args.grid.seed) : nlohmann::json()},
      {"world", town ? "town" : "arena"},
      {"seed", args.seed},
      {"frames", part.size()},
      {"first", args.first},
      {"step", args.step},
      {"camera",
       {{"width", options.camera.width},
        {"height", options.camera.height},
        {"fov_deg", options.camera.fov_deg},
        {"height_m", options.camera.height_m}}},
      {"lighting",
       {{"factor", options.lighting}, {"change", options.lighting_change}, {"period_s", options.lighting_period_s}}},
      {"pixel_noise", options.pixel_noise},
      {"odometry_noise",
       {{"seed", options.noise.seed},
        {"trans_sigma", options.noise.trans_sigma},
        {"rot_sigma", options.noise.rot_sigma},
        {"trans_scale", options.noise.trans_scale},
        {"rot_bias", options.noise.rot_bias}}},
      {"town", {{"road_half_width_m", args.town.road_half_width_m}, {"styles", args.town.styles}}},
  };
  std::ofstream(std::filesystem::path(args.out) / "sim.json") << info.dump(2) << "\n";
  return 0;
}

}  // namespace
}  // namespace ratslam

int main(int argc, char** argv) {
  CLI::App app{"ratslam-sim: render a route through a procedural town into an image-folder dataset"};
  app.set_version_flag("--version", "ratslam-sim " RATSLAM_VERSION);
  ratslam::Args a;
  app.add_option("--route", a.route, "loop or grid (generated), kitti:POSES_FILE or tum:TRAJECTORY_FILE");
  app.add_option("--times", a.times, "times of KITTI poses (default: <dir>/times/<name>, else 10 Hz)")
      ->check(CLI::ExistingFile);
  app.add_option("--world", a.world, "auto (town along real routes, the arena for the loop), town or arena")
      ->check(CLI::IsMember({"auto", "town", "arena"}));
  app.add_option("--out", a.out, "dataset folder to write")->required();
  app.add_option("--seed", a.seed, "world, noise and odometry seed");
  app.add_option("--width", a.sim.camera.width, "image width, pixels")->check(CLI::Range(8, 4096));
  app.add_option("--height", a.sim.camera.height, "image height, pixels")->check(CLI::Range(8, 4096));
  app.add_option("--fov", a.sim.camera.fov_deg, "horizontal field of view, degrees")->check(CLI::Range(10.0, 170.0));
  app.add_option("--camera-height", a.sim.camera.height_m, "metres above the ground")->check(CLI::Range(0.1, 10.0));
  app.add_option("--lighting", a.sim.lighting, "brightness factor")->check(CLI::Range(0.05, 4.0));
  app.add_option("--lighting-change", a.sim.lighting_change, "brightness swings by this fraction")
      ->check(CLI::Range(0.0, 0.95));
  app.add_option("--lighting-period", a.sim.lighting_period_s, "... over this many seconds")
      ->check(CLI::PositiveNumber);
  app.add_option("--pixel-noise", a.sim.pixel_noise, "grey-level noise per pixel (standard deviation)")
      ->check(CLI::Range(0.0, 100.0));
  app.add_option("--styles", a.town.styles, "facade looks in the town (fewer: more aliasing)")
      ->check(CLI::Range(1, 100000));
  app.add_option("--arena-styles", a.arena_styles, "facade looks in the arena")->check(CLI::Range(1, 100000));
  app.add_option("--road-half-width", a.town.road_half_width_m, "metres from the route to the nearest object")
      ->check(CLI::Range(1.0, 100.0));
  app.add_option("--odometry-seed", a.sim.noise.seed, "seed of the odometry noise");
  app.add_option("--trans-sigma", a.sim.noise.trans_sigma, "noise on translation speed, m/s");
  app.add_option("--rot-sigma", a.sim.noise.rot_sigma, "noise on rotation speed, rad/s");
  app.add_option("--trans-scale", a.sim.noise.trans_scale, "scale error of translation");
  app.add_option("--rot-bias", a.sim.noise.rot_bias, "bias of rotation speed, rad/s");
  app.add_option("--laps", a.laps, "loop: laps")->check(CLI::Range(1, 1000));
  app.add_option("--loop-width", a.loop_width, "loop: width, m")->check(CLI::Range(10.0, 10000.0));
  app.add_option("--loop-depth", a.loop_depth, "loop: depth, m")->check(CLI::Range(10.0, 10000.0));
  app.add_option("--speed", a.speed, "loop and grid: speed, m/s (default 2 and 10)")->check(CLI::Range(0.01, 100.0));
  app.add_option("--rate", a.rate, "loop and grid: frames per second (default 5 and 10)")
      ->check(CLI::Range(0.1, 1000.0));
  app.add_option("--route-seed", a.grid.seed, "grid: seed of the turns taken");
  app.add_option("--blocks-x", a.grid.blocks_x, "grid: blocks west to east")->check(CLI::Range(1, 1000));
  app.add_option("--blocks-y", a.grid.blocks_y, "grid: blocks south to north")->check(CLI::Range(1, 1000));
  app.add_option("--block-size", a.grid.block_m, "grid: side of a block, m")->check(CLI::Range(20.0, 10000.0));
  app.add_option("--length", a.grid.length_m, "grid: metres driven")->check(CLI::Range(10.0, 1e7));
  app.add_option("--corner-radius", a.grid.corner_radius_m, "grid: radius of the turns, m")
      ->check(CLI::Range(0.0, 1000.0));
  app.add_option("--lane-wander", a.grid.lane_wander_m, "grid: the car wanders this far either way across its lane, m")
      ->check(CLI::Range(0.0, 5.0));
  app.add_flag("--no-revisit", a.no_revisit, "grid: never drive a street twice (a route without loops)");
  app.add_option("--first", a.first, "first pose of the route");
  app.add_option("--step", a.step, "every Nth pose")->check(CLI::PositiveNumber);
  app.add_option("--count", a.count, "at most this many frames (0: all)");
  app.add_flag("--quiet", a.quiet, "no progress output");
  CLI11_PARSE(app, argc, argv);
  return ratslam::Main(a);
}
