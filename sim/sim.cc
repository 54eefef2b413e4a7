#include "sim/sim.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "core/angles.h"
#include "dataset/random.h"
#include "sim/routes.h"

namespace ratslam::sim {

using dataset::Hash;
using dataset::Unit;
namespace {

constexpr double kFacadeWidthM = 10;

void AddFacades(uint64_t seed, uint32_t styles, double x0, double y0, double x1, double y1, std::vector<Wall>& walls) {
  const double length = std::hypot(x1 - x0, y1 - y0);
  const int pieces = std::max(1, static_cast<int>(std::lround(length / kFacadeWidthM)));
  for (int i = 0; i < pieces; ++i) {
    const double a = static_cast<double>(i) / pieces, b = static_cast<double>(i + 1) / pieces;
    const auto style = static_cast<uint32_t>(Hash(seed, walls.size()) % styles);
    walls.push_back({x0 + a * (x1 - x0), y0 + a * (y1 - y0), x0 + b * (x1 - x0), y0 + b * (y1 - y0), style});
  }
}

// The walls of an axis-aligned rectangle, counter-clockwise.
void AddBox(uint64_t seed, uint32_t styles, double cx, double cy, double w, double d, std::vector<Wall>& walls) {
  const double x0 = cx - w / 2, x1 = cx + w / 2, y0 = cy - d / 2, y1 = cy + d / 2;
  AddFacades(seed, styles, x0, y0, x1, y0, walls);
  AddFacades(seed, styles, x1, y0, x1, y1, walls);
  AddFacades(seed, styles, x1, y1, x0, y1, walls);
  AddFacades(seed, styles, x0, y1, x0, y0, walls);
}

// A square post (tree trunk and crown, or a pole) of side `size` centred at (cx, cy).
void AddPost(double cx, double cy, double size, double height, WallKind kind, uint32_t style,
             std::vector<Wall>& walls) {
  const double h = size / 2;
  const double xs[5] = {cx - h, cx + h, cx + h, cx - h, cx - h};
  const double ys[5] = {cy - h, cy - h, cy + h, cy + h, cy - h};
  for (int i = 0; i < 4; ++i) walls.push_back({xs[i], ys[i], xs[i + 1], ys[i + 1], style, height, kind});
}

// Route positions bucketed on a grid, to ask "is this spot on the road?" quickly.
class RouteIndex {
 public:
  explicit RouteIndex(const std::vector<TimedPose>& route) {
    for (const TimedPose& p : route) cells_[Key(p.pose.x, p.pose.y)].push_back({p.pose.x, p.pose.y});
  }
  bool Near(double x, double y, double distance) const {
    const int64_t cx = Cell(x), cy = Cell(y);
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        auto it = cells_.find(Pack(cx + dx, cy + dy));
        if (it == cells_.end()) continue;
        for (const auto& [px, py] : it->second) {
          if (std::hypot(px - x, py - y) < distance) return true;
        }
      }
    }
    return false;
  }

 private:
  static constexpr double kCell = 25;  // larger than any distance asked about
  static int64_t Cell(double v) { return static_cast<int64_t>(std::floor(v / kCell)); }
  static uint64_t Pack(int64_t a, int64_t b) { return (static_cast<uint64_t>(a) << 32) ^ static_cast<uint32_t>(b); }
  static uint64_t Key(double x, double y) { return Pack(Cell(x), Cell(y)); }
  std::unordered_map<uint64_t, std::vector<std::pair<double, double>>> cells_;
};

// The things placed so far, by position: a street driven twice gets its buildings once,
// because a new one is not placed where a similar one already stands.
class Placed {
 public:
  // True (and recorded) unless something of `kind` stands within `radius` of (x, y) with
  // a heading within 30 degrees (headings folded to half a turn).
  bool Claim(double x, double y, double heading, double radius, int kind) {
    const int64_t cx = Cell(x), cy = Cell(y);
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        auto it = cells_.find(Pack(cx + dx, cy + dy));
        if (it == cells_.end()) continue;
        for (const Item& item : it->second) {
          const double turn = std::fabs(std::remainder(item.heading - heading, kPi));
          if (item.kind == kind && std::hypot(item.x - x, item.y - y) < radius && turn < kPi / 6) return false;
        }
      }
    }
    cells_[Pack(cx, cy)].push_back({x, y, heading, kind});
    return true;
  }

 private:
  struct Item {
    double x, y, heading;
    int kind;
  };
  static constexpr double kCell = 25;
  static int64_t Cell(double v) { return static_cast<int64_t>(std::floor(v / kCell)); }
  static uint64_t Pack(int64_t a, int64_t b) { return (static_cast<uint64_t>(a) << 32) ^ static_cast<uint32_t>(b); }
  std::unordered_map<uint64_t, std::vector<Item>> cells_;
};

// A place's identity for its random properties (style, height, gaps), from its position
// rounded to 6 m: the same place gets the same building in every run.
uint64_t PlaceKey(double x, double y, uint64_t salt) {
  return Hash(static_cast<uint64_t>(static_cast<int64_t>(std::floor(x / 6))),
              static_cast<uint64_t>(static_cast<int64_t>(std::floor(y / 6))), salt);
}

// Value noise in [0, 1): smooth blotches for foliage.
double ValueNoise(uint64_t seed, double u, double v) {
  const double fu = std::floor(u), fv = std::floor(v);
  const double tu = u - fu, tv = v - fv;
  auto at = [&](double a, double b) {
    return Unit(
        Hash(seed, static_cast<uint64_t>(static_cast<int64_t>(a)), static_cast<uint64_t>(static_cast<int64_t>(b))));
  };
  const double top = at(fu, fv) * (1 - tu) + at(fu + 1, fv) * tu;
  const double bottom = at(fu, fv + 1) * (1 - tu) + at(fu + 1, fv + 1) * tu;
  return top * (1 - tv) + bottom * tv;
}

}  // namespace

World::World(uint64_t seed, uint32_t styles, double width_m, double depth_m) : seed_(seed) {
  AddBox(seed, styles, 0, 0, width_m, depth_m, walls_);  // the arena
  // The central block, a little off centre so that opposite sides of the route differ.
  AddBox(seed, styles, width_m * 0.02, depth_m * 0.015, width_m * 0.45, depth_m * 0.3, walls_);
  // Kiosks and pillars between the route and the arena.
  for (int i = 0; i < 6; ++i) {
    const double angle = kTwoPi * (i + Unit(Hash(seed, 100, i)) * 0.5) / 6;
    const double cx = std::cos(angle) * width_m * 0.42, cy = std::sin(angle) * depth_m * 0.42;
    AddBox(seed, styles, cx, cy, 2 + 3 * Unit(Hash(seed, 101, i)), 2 + 3 * Unit(Hash(seed, 102, i)), walls_);
  }
}

World World::AlongRoute(uint64_t seed, const std::vector<TimedPose>& route, const RouteWorldOptions& o) {
  World world;
  world.seed_ = seed;
  world.skyline_ = true;
  world.view_range_m_ = 150;
  const RouteIndex road(route);
  Placed placed;
  // Walks the route by distance, calling `place(pose, index)` every `spacing` metres.
  auto every = [&](double spacing, const std::function<void(const Pose2D&, uint64_t)>& place) {
    double since = spacing;
    uint64_t count = 0;
    for (size_t i = 1; i < route.size(); ++i) {
      since += std::hypot(route[i].pose.x - route[i - 1].pose.x, route[i].pose.y - route[i - 1].pose.y);
      if (since < spacing) continue;
      since = 0;
      place(route[i].pose, count++);
    }
  };
  auto clear_of_road = [&](double x0, double y0, double x1, double y1, double clearance) {
    for (int k = 0; k <= 4; ++k) {
      const double f = k / 4.0;
      if (road.Near(x0 + f * (x1 - x0), y0 + f * (y1 - y0), clearance)) return false;
    }
    return true;
  };
  // Two rows of buildings each side: facades along the road, taller blocks behind them
  // that fill the gaps. A facade that would stand in the road (at bends and crossings) is
  // tried at half its width before it is given up.
  struct Row {
    double setback, width, min_height, max_height;
    int kind;
  };
  const Row rows[2] = {
      {o.road_half_width_m + 2.5, o.facade_width_m, o.min_height_m, o.max_height_m, 0},
      {o.road_half_width_m + 14, o.facade_width_m * 1.6, o.max_height_m * 0.6, o.max_height_m * 1.8, 1}};
  every(o.facade_width_m, [&](const Pose2D& p, uint64_t) {
    const double cx = std::cos(p.theta), sy = std::sin(p.theta);
    for (const Row& row : rows) {
      for (int side : {1, -1}) {
        const double nx = -sy * side, ny = cx * side;  // towards this side of the road
        const double mx = p.x + nx * row.setback, my = p.y + ny * row.setback;
        if (!placed.Claim(mx, my, p.theta, row.width * 0.8, row.kind)) continue;  // built already
        const uint64_t key = PlaceKey(mx, my, static_cast<uint64_t>(row.kind));
        if (Unit(Hash(seed, key, 1)) < o.gap_probability) continue;
        const double depth = 3 * Unit(Hash(seed, key, 2));
        for (double half : {row.width / 2, row.width / 4}) {
          const double x0 = mx + nx * depth - cx * half, y0 = my + ny * depth - sy * half;
          const double x1 = mx + nx * depth + cx * half, y1 = my + ny * depth + sy * half;
          if (!clear_of_road(x0, y0, x1, y1, o.road_half_width_m)) continue;
          const double height = row.min_height + (row.max_height - row.min_height) * Unit(Hash(seed, key, 3));
          world.walls_.push_back({x0, y0, x1, y1, static_cast<uint32_t>(Hash(seed, key, 4) % o.styles), height});
          break;
        }
      }
    }
  });
  auto post = [&](double spacing, double offset, double size, double min_h, double max_h, WallKind kind, int salt) {
    every(spacing, [&](const Pose2D& p, uint64_t) {
      for (int side : {1, -1}) {
        const double x = p.x - std::sin(p.theta) * side * offset, y = p.y + std::cos(p.theta) * side * offset;
        // Every other place on average gets one, decided by the place itself.
        const uint64_t key = PlaceKey(x, y, static_cast<uint64_t>(salt));
        if (Unit(Hash(seed, key, 7)) < 0.5 || road.Near(x, y, offset - size) ||
            !placed.Claim(x, y, 0, spacing * 0.6, salt)) {
          continue;
        }
        const double height = min_h + (max_h - min_h) * Unit(Hash(seed, key, 5));
        AddPost(x, y, size, height, kind, static_cast<uint32_t>(Hash(seed, key, 6) % 8), world.walls_);
      }
    });
  };
  post(o.tree_spacing_m, o.road_half_width_m + 1.0, 1.6, 4, 8, WallKind::kTree, 11);
  post(o.pole_spacing_m, o.road_half_width_m + 0.3, 0.25, 5, 7, WallKind::kPole, 12);
  return world;
}

double World::SkylineSlope(double angle) const {
  // Distant hills and towers: the same in every place for a given heading, a compass.
  const double p1 = kTwoPi * Unit(Hash(seed_, 201)), p2 = kTwoPi * Unit(Hash(seed_, 202));
  const double p3 = kTwoPi * Unit(Hash(seed_, 203));
  return 0.05 + 0.03 * std::sin(3 * angle + p1) + 0.02 * std::sin(7 * angle + p2) + 0.012 * std::sin(17 * angle + p3);
}

uint8_t World::Shade(const Wall& wall, double along_m, double up_m) const {
  if (wall.kind == WallKind::kPole) return 45;
  if (wall.kind == WallKind::kTree) {
    if (up_m < 2.0) return 55;  // trunk
    return static_cast<uint8_t>(60 + 70 * ValueNoise(Hash(seed_, 9, wall.style), along_m * 1.5, up_m * 1.5));
  }
  const uint64_t style = Hash(seed_, 7, wall.style);
  const double base = 60 + 140 * Unit(Hash(style, 1));
  const double spacing_x = 1.5 + 2.0 * Unit(Hash(style, 2));
  const double spacing_y = 1.6 + 1.2 * Unit(Hash(style, 3));
  const double margin = 0.15 + 0.2 * Unit(Hash(style, 4));
  const bool dark_windows = Unit(Hash(style, 5)) < 0.6;
  const double u = along_m / spacing_x, v = (up_m - 1.0) / spacing_y;
  const double fu = u - std::floor(u), fv = v - std::floor(v);
  double shade = base;
  if (up_m > 1.0 && fu > margin && fu < 1 - margin && fv > margin && fv < 1 - margin) {
    const double jitter =
        Unit(Hash(style, 6, static_cast<uint64_t>(std::floor(u) + 1000), static_cast<uint64_t>(std::floor(v) + 1000)));
    shade = dark_windows ? 25 + 50 * jitter : 200 + 50 * jitter;
  } else if (up_m < 0.6) {
    shade = base * 0.6;  // plinth
  }
  return static_cast<uint8_t>(std::clamp(shade, 0.0, 255.0));
}

void World::Render(const Pose2D& pose, const CameraOptions& camera, double lighting,
                   std::vector<uint8_t>& image) const {
  const int w = camera.width, h = camera.height;
  image.assign(static_cast<size_t>(w) * h, 0);
  const double focal = (w / 2.0) / std::tan(camera.fov_deg * kPi / 360.0);
  // Only walls within the view range can be seen.
  std::vector<const Wall*> visible;
  visible.reserve(walls_.size());
  for (const Wall& wall : walls_) {
    const double mx = (wall.x0 + wall.x1) / 2 - pose.x, my = (wall.y0 + wall.y1) / 2 - pose.y;
    const double half = std::hypot(wall.x1 - wall.x0, wall.y1 - wall.y0) / 2;
    if (std::hypot(mx, my) - half < view_range_m_) visible.push_back(&wall);
  }
  for (int col = 0; col < w; ++col) {
    const double offset = std::atan(((w / 2.0) - col - 0.5) / focal);  // left is positive
    const double angle = pose.theta + offset;
    const double dx = std::cos(angle), dy = std::sin(angle);
    double nearest = 1e9, along = 0;
    const Wall* hit = nullptr;
    for (const Wall* wall : visible) {
      const double ex = wall->x1 - wall->x0, ey = wall->y1 - wall->y0;
      const double denom = dx * ey - dy * ex;
      if (std::fabs(denom) < 1e-12) continue;
      const double qx = wall->x0 - pose.x, qy = wall->y0 - pose.y;
      const double t = (qx * ey - qy * ex) / denom;  // along the ray
      const double s = (qx * dy - qy * dx) / denom;  // along the wall, 0..1
      if (t > 1e-6 && s >= 0 && s <= 1 && t < nearest && t < view_range_m_) {
        nearest = t;
        along = s * std::hypot(ex, ey);
        hit = wall;
      }
    }
    const double depth = nearest * std::cos(offset);  // perpendicular: straight walls
    const double skyline = skyline_ ? SkylineSlope(angle) : -1;
    for (int row = 0; row < h; ++row) {
      const double slope = ((h / 2.0) - row - 0.5) / focal;
      const double up = camera.height_m + depth * slope;
      double shade;
      if (hit != nullptr && up >= 0 && up <= hit->height_m) {
        shade = Shade(*hit, along, up) * std::clamp(1.2 - depth / 120.0, 0.5, 1.0);
      } else if (slope > 0) {
        shade = slope < skyline ? 150 - 100 * slope : 235 - 60 * slope;  // skyline, or sky
      } else {
        shade = 70 + 40 * std::min(1.0, -slope * 4);  // ground, brighter near the camera
        if (skyline_) {
          // Asphalt patches fixed to the ground, fading with distance (where they would
          // only flicker between pixels).
          const double ground = camera.height_m / -slope / std::cos(offset);
          const double gx = pose.x + ground * dx, gy = pose.y + ground * dy;
          const double fade = std::clamp(1.0 - ground / 30.0, 0.0, 1.0);
          shade *= 1 + fade * (0.6 * ValueNoise(seed_ ^ 0x9e37, gx / 1.2, gy / 1.2) - 0.3);
        }
      }
      image[static_cast<size_t>(row) * w + col] = static_cast<uint8_t>(std::clamp(shade * lighting, 0.0, 255.0));
    }
  }
}

namespace {

// A path of straight pieces and circular arcs, walked by arc length.
class Path {
 public:
  explicit Path(Pose2D start) : end_(start) {}

  void Straight(double length) {
    if (length <= 0) return;
    pieces_.push_back({end_, length, 0, total_});
    end_.x += length * std::cos(end_.theta);
    end_.y += length * std::sin(end_.theta);
    total_ += length;
  }

  // An arc of `radius` turning by `turn` radians (positive: left).
  void Arc(double radius, double turn) {
    const double length = radius * std::fabs(turn);
    if (length <= 0) {
      end_.theta += turn;
      return;
    }
    pieces_.push_back({end_, length, turn / length, total_});
    end_ = PoseOn(pieces_.back(), length);
    total_ += length;
  }

  double length() const { return total_; }

  // The pose `s` metres along. `hint` is the piece to start looking from: samples come in
  // order, so the walk along the pieces is linear in all.
  Pose2D At(double s, size_t& hint) const {
    while (hint + 1 < pieces_.size() && s > pieces_[hint].offset + pieces_[hint].length) ++hint;
    const Piece& piece = pieces_[hint];
    Pose2D pose = PoseOn(piece, std::clamp(s - piece.offset, 0.0, piece.length));
    pose.theta = WrapToPi(pose.theta);
    return pose;
  }

 private:
  struct Piece {
    Pose2D start;
    double length;
    double curvature;  // 1/m, positive turning left; 0 on a straight
    double offset;     // of its start along the path
  };

  static Pose2D PoseOn(const Piece& piece, double u) {
    const Pose2D& p = piece.start;
    if (piece.curvature == 0) return {p.x + u * std::cos(p.theta), p.y + u * std::sin(p.theta), p.theta};
    const double r = 1 / piece.curvature;  // signed
    const double th = p.theta + u * piece.curvature;
    return {p.x + r * (std::sin(th) - std::sin(p.theta)), p.y - r * (std::cos(th) - std::cos(p.theta)), th};
  }

  std::vector<Piece> pieces_;
  Pose2D end_;
  double total_ = 0;
};

}  // namespace

absl::StatusOr<std::vector<TimedPose>> GridRoute(const GridRouteOptions& o) {
  if (o.blocks_x < 1 || o.blocks_y < 1 || !(o.block_m > 0) || !(o.length_m > 0) || !(o.speed_mps > 0) ||
      !(o.rate_hz > 0) || !(o.corner_radius_m >= 0) || !(o.lane_wander_m >= 0) || !(o.lane_wander_m < o.block_m / 4)) {
    return absl::InvalidArgumentError(
        "a grid route needs at least 1 x 1 blocks, a positive block size, length, speed and rate, a corner radius "
        "of at least 0 and a lane wander of at least 0 and under a quarter of the block");
  }
  // Crossings (i, j), 0 <= i <= blocks_x, 0 <= j <= blocks_y; headings 0 east, 1 north,
  // 2 west, 3 south. The drive is the heading taken from each crossing, from (0, 0) on.
  constexpr int kDx[4] = {1, 0, -1, 0}, kDy[4] = {0, 1, 0, -1};
  const int width = o.blocks_x + 1;
  auto inside = [&](int i, int j) { return i >= 0 && j >= 0 && i <= o.blocks_x && j <= o.blocks_y; };
  // Rounded corners shorten the drive a little; plan a few blocks more and cut at the length.
  const auto blocks = static_cast<size_t>(std::ceil(o.length_m / o.block_m * 1.25)) + 2;
  dataset::Random random(Hash(o.seed, 0x67726964));
  std::vector<int> drive;
  if (o.revisit) {
    int i = 0, j = 0, heading = 0;
    while (drive.size() < blocks) {
      int options[3], n = 0;
      for (int turn : {0, 1, 3}) {  // straight on, left, right; never back
        const int h = (heading + turn) % 4;
        if ((drive.empty() && turn != 0) || !inside(i + kDx[h], j + kDy[h])) continue;
        options[n++] = h;
      }
      // Every crossing of a grid of at least one block has a way on that is not back.
      heading = options[std::min(n - 1, static_cast<int>(random.Uniform() * n))];
      drive.push_back(heading);
      i += kDx[heading];
      j += kDy[heading];
    }
  } else {
    // The longest drive that never passes a crossing twice, by a randomised depth-first
    // search with a bounded budget (a random walk gets stuck in its own trail).
    std::vector<bool> visited(static_cast<size_t>(width * (o.blocks_y + 1)), false);
    std::vector<int> path, tried;  // heading and the number of options tried, per step
    int i = 0, j = 0;
    visited[0] = true;
    for (int budget = 200000; budget > 0 && drive.size() < blocks; --budget) {
      // Options from (i, j) in a seeded order that depends on the path so far.
      const int start = static_cast<int>(Hash(o.seed, path.size(), static_cast<uint64_t>(i * 7919 + j)) % 4);
      if (tried.size() == path.size()) tried.push_back(0);
      int& k = tried.back();
      bool stepped = false;
      while (k < 4 && !stepped) {
        const int h = (start + k++) % 4;
        const int ni = i + kDx[h], nj = j + kDy[h];
        if (!inside(ni, nj) || visited[static_cast<size_t>(nj * width + ni)] || (path.empty() && h != 0)) continue;
        path.push_back(h);
        visited[static_cast<size_t>(nj * width + ni)] = true;
        i = ni;
        j = nj;
        stepped = true;
      }
      if (path.size() > drive.size()) drive = path;
      if (stepped) continue;
      if (path.empty()) break;
      tried.pop_back();  // a dead end: step back
      const int h = path.back();
      path.pop_back();
      visited[static_cast<size_t>(j * width + i)] = false;
      i -= kDx[h];
      j -= kDy[h];
    }
  }

  const double r = std::clamp(o.corner_radius_m, 0.0, o.block_m / 2);
  Path path({0, 0, 0});
  // Straight road not yet added to the path: up to where the next corner's arc would
  // start, r before the next crossing.
  double pending = o.block_m - r;
  for (size_t k = 1; k < drive.size(); ++k) {
    const int turn = (drive[k] - drive[k - 1] + 4) % 4;  // 0 straight, 1 left, 3 right (never back)
    if (turn == 0) {
      pending += o.block_m;
      continue;
    }
    path.Straight(pending);
    path.Arc(r, turn == 1 ? kPi / 2 : -kPi / 2);
    pending = o.block_m - 2 * r;
  }
  path.Straight(pending + r);

  // The lane offset: two slow waves of the distance driven, with seeded phases.
  const double phase1 = kTwoPi * random.Uniform(), phase2 = kTwoPi * random.Uniform();
  constexpr double kWave1 = kTwoPi / 170, kWave2 = kTwoPi / 67;  // per metre
  auto wander = [&](double s, Pose2D pose) {
    const double offset = o.lane_wander_m * (0.6 * std::sin(kWave1 * s + phase1) + 0.4 * std::sin(kWave2 * s + phase2));
    const double slope =
        o.lane_wander_m * (0.6 * kWave1 * std::cos(kWave1 * s + phase1) + 0.4 * kWave2 * std::cos(kWave2 * s + phase2));
    pose.x -= offset * std::sin(pose.theta);
    pose.y += offset * std::cos(pose.theta);
    pose.theta = WrapToPi(pose.theta + std::atan(slope));
    return pose;
  };

  const double length = std::min(path.length(), o.length_m);
  const auto samples = static_cast<size_t>(std::floor(length / o.speed_mps * o.rate_hz)) + 1;
  std::vector<TimedPose> route;
  route.reserve(samples);
  size_t hint = 0;
  for (size_t k = 0; k < samples; ++k) {
    const double t = static_cast<double>(k) / o.rate_hz;
    const double s = o.speed_mps * t;
    route.push_back({t, wander(s, path.At(s, hint))});
  }
  return route;
}

Simulation::Simulation(World world, std::vector<TimedPose> route, const SimulationOptions& options)
    : options_(options), world_(std::move(world)), route_(std::move(route)) {
  OdometryNoise noise = options.noise;
  noise.seed = Hash(options.seed, noise.seed);
  odometry_ = dataset::OdometryFromRoute(route_, noise);
}

void Simulation::Render(size_t i, std::vector<uint8_t>& image) const {
  const double t = route_[i].t;
  const double lighting =
      options_.lighting * (1 + options_.lighting_change * std::sin(kTwoPi * t / options_.lighting_period_s));
  world_.Render(route_[i].pose, options_.camera, lighting, image);
  if (options_.pixel_noise > 0) {
    dataset::Random random(Hash(options_.seed, 77, i));
    for (uint8_t& v : image) {
      v = static_cast<uint8_t>(std::clamp(v + options_.pixel_noise * random.Gaussian(), 0.0, 255.0) + 0.5);
    }
  }
}

Simulation MakeLoopSimulation(const LoopSequenceOptions& o) {
  SimulationOptions options;
  options.seed = o.seed;
  options.camera = o.camera;
  options.lighting = o.lighting;
  options.noise = o.noise;
  return Simulation(World(o.seed, o.facade_styles), LoopRoute(o.width_m, o.depth_m, o.laps, o.speed_mps, o.rate_hz),
                    options);
}

SimulatedDataset::SimulatedDataset(Simulation simulation, std::string description)
    : simulation_(std::move(simulation)) {
  std::vector<double> stamps;
  std::vector<std::optional<Pose2D>> truth;
  std::vector<Odometry> odometry;
  for (size_t i = 0; i < simulation_.size(); ++i) {
    stamps.push_back(simulation_.truth(i).t);
    truth.emplace_back(simulation_.truth(i).pose);
    odometry.push_back(simulation_.odometry(i));
  }
  Init(dataset::DatasetFormat::kSimulated, std::move(description), std::move(stamps), std::move(truth),
       std::move(odometry));
}

absl::StatusOr<cv::Mat> SimulatedDataset::LoadImage(size_t i, std::string* name) {
  *name = absl::StrCat("simulated frame ", i);
  simulation_.Render(i, buffer_);
  return cv::Mat(simulation_.camera().height, simulation_.camera().width, CV_8UC1, buffer_.data()).clone();
}

std::unique_ptr<dataset::Dataset> MakeLoopDataset(const LoopSequenceOptions& o) {
  Simulation simulation = MakeLoopSimulation(o);
  const size_t frames = simulation.size();
  return std::make_unique<SimulatedDataset>(
      std::move(simulation),
      absl::StrCat("simulated ", o.width_m, "x", o.depth_m, " m loop, ", o.laps, " laps, ", frames, " frames of ",
                   o.camera.width, "x", o.camera.height, " pixels, seed ", o.seed));
}

}  // namespace ratslam::sim
