#include "core/experience_map.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/angles.h"
#include "core/chain_reduced_laplacian.h"

namespace ratslam {

uint32_t ExperienceGraph::AddExperience(const Experience& experience) {
  Experience& added = experiences_.emplace_back(experience);
  added.links_from.clear();
  added.links_to.clear();
  return size() - 1;
}

bool ExperienceGraph::Linked(uint32_t a, uint32_t b) const {
  for (uint32_t id : experiences_[a].links_from) {
    if (links_[id].to == b) return true;
  }
  for (uint32_t id : experiences_[b].links_from) {
    if (links_[id].to == a) return true;
  }
  return false;
}

std::optional<uint32_t> ExperienceGraph::AddLink(const Link& link) {
  if (Linked(link.from, link.to)) return std::nullopt;
  const auto id = static_cast<uint32_t>(links_.size());
  links_.push_back(link);
  experiences_[link.from].links_from.push_back(id);
  experiences_[link.to].links_to.push_back(id);
  return id;
}

namespace {

// sin and cos of an angle of at most kSmallAngle radians, by their Taylor series to the
// term below the last bit (x^11 / 11! and x^12 / 12!): a link update turns a heading by a
// share of the link's disagreement, almost always far less than this.
constexpr double kSmallAngle = 0.0625;

void SinCosSmall(double x, double* sin_x, double* cos_x) {
  // 1 / n! for the odd terms of the sine and the even ones of the cosine.
  constexpr double s3 = -1.0 / 6, s5 = 1.0 / 120, s7 = -1.0 / 5040, s9 = 1.0 / 362880, s11 = -1.0 / 39916800;
  constexpr double c2 = -1.0 / 2, c4 = 1.0 / 24, c6 = -1.0 / 720, c8 = 1.0 / 40320, c10 = -1.0 / 3628800;
  const double x2 = x * x;
  *sin_x = x + x * x2 * (s3 + x2 * (s5 + x2 * (s7 + x2 * (s9 + x2 * s11))));
  *cos_x = 1 + x2 * (c2 + x2 * (c4 + x2 * (c6 + x2 * (c8 + x2 * c10))));
}

}  // namespace

// Relaxation passes over `links`, in their order, on `poses` (both laid out by the caller):
// where `from` believes `to` is needs the direction from.th + link.heading; the link's
// offset in from's frame, turned by from's heading, gives it with no trigonometry, and a
// heading that turns by df turns its sine and cosine with one small-angle series.
template <bool kPinned>
void ExperienceGraph::RelaxPasses(std::span<RelaxPose> poses, std::span<const RelaxLink> links, int loops,
                                  double correction, uint32_t first_pinned) {
  auto turn = [](RelaxPose& pose, double sin_d, double cos_d) {
    const double c = pose.cos_th * cos_d - pose.sin_th * sin_d;
    pose.sin_th = pose.sin_th * cos_d + pose.cos_th * sin_d;
    pose.cos_th = c;
  };
  for (int loop = 0; loop < loops; ++loop) {
    for (const RelaxLink& link : links) {
      RelaxPose& from = poses[link.from];
      RelaxPose& to = poses[link.to];
      // Where `from` believes `to` is, and the disagreement, split between both ends.
      const double lx = from.x + link.dx * from.cos_th - link.dy * from.sin_th;
      const double ly = from.y + link.dx * from.sin_th + link.dy * from.cos_th;
      const double ex = (to.x - lx) * correction;
      const double ey = (to.y - ly) * correction;
      const bool move_from = !kPinned || link.from < first_pinned;
      const bool move_to = !kPinned || link.to < first_pinned;
      if (move_from) from.x += ex, from.y += ey;
      if (move_to) to.x -= ex, to.y -= ey;
      const double df = SignedDeltaAngle(from.th + link.facing, to.th) * correction;
      if (move_from) from.th = WrapToPi(from.th + df);
      if (move_to) to.th = WrapToPi(to.th - df);
      double sin_d, cos_d;
      if (std::abs(df) <= kSmallAngle) {
        SinCosSmall(df, &sin_d, &cos_d);
      } else {
        sin_d = std::sin(df), cos_d = std::cos(df);
      }
      if (move_from) turn(from, sin_d, cos_d);
      if (move_to) turn(to, -sin_d, cos_d);
    }
  }
}

ExperienceGraph::RelaxPose ExperienceGraph::PoseToRelax(const Experience& e) {
  return {e.x, e.y, e.th, std::cos(e.th), std::sin(e.th)};
}

ExperienceGraph::RelaxLink ExperienceGraph::LinkToRelax(const Link& link, uint32_t from, uint32_t to) {
  return {from, to, link.d * std::cos(link.heading), link.d * std::sin(link.heading), link.facing};
}

void ExperienceGraph::Relax(int loops, double correction) {
  if (loops <= 0 || links_.empty()) return;
  // The passes run on a copy laid out for them: each experience's pose with the sine and
  // cosine of its heading, and the links in the order they are visited.
  const auto n = static_cast<uint32_t>(experiences_.size());
  relax_poses_.resize(n);
  for (uint32_t i = 0; i < n; ++i) relax_poses_[i] = PoseToRelax(experiences_[i]);
  relax_links_.clear();
  for (uint32_t i = 0; i < n; ++i) {
    for (uint32_t link_id : experiences_[i].links_from) {
      const Link& link = links_[link_id];
      relax_links_.push_back(LinkToRelax(link, link.from, link.to));
    }
  }
  RelaxPasses<false>(relax_poses_, relax_links_, loops, correction, n);
  for (uint32_t i = 0; i < n; ++i) {
    Experience& e = experiences_[i];
    e.x = relax_poses_[i].x;
    e.y = relax_poses_[i].y;
    e.th = relax_poses_[i].th;
  }
}

uint32_t ExperienceGraph::NewRegion() {
  // Marks carry the search's number, so that nothing proportional to the graph is cleared
  // per call.
  const auto n = static_cast<uint32_t>(experiences_.size());
  if (region_mark_.size() < n) {
    region_mark_.resize(n, 0);
    region_local_.resize(n, 0);
  }
  if (++region_search_ == 0) {  // the counter wrapped: old marks could be mistaken for new
    std::fill(region_mark_.begin(), region_mark_.end(), 0);
    region_search_ = 1;
  }
  region_.clear();
  return region_search_;
}

bool ExperienceGraph::RelaxAround(uint32_t center, uint32_t region_size, int loops, double correction) {
  if (loops <= 0 || links_.empty() || center >= size() || region_size == 0) return false;
  // The region: a breadth-first search along links in both directions, nearest first,
  // until it holds region_size experiences.
  const uint32_t search = NewRegion();
  region_.push_back(center);
  region_mark_[center] = search;
  for (size_t next = 0; next < region_.size() && region_.size() < region_size; ++next) {
    const uint32_t id = region_[next];
    for (const std::vector<uint32_t>* links : {&experiences_[id].links_from, &experiences_[id].links_to}) {
      for (uint32_t link_id : *links) {
        const uint32_t other = links_[link_id].from == id ? links_[link_id].to : links_[link_id].from;
        if (region_mark_[other] == search) continue;
        region_mark_[other] = search;
        region_.push_back(other);
        if (region_.size() == region_size) break;
      }
      if (region_.size() == region_size) break;
    }
  }
  // Relax's order among the links with an end in the region: by the experience they leave,
  // then as created. The region's experiences come first in the working copy, numbered by
  // id; the other ends of links that leave it are pinned after them, so that the map
  // outside holds the region as it would over a few passes of the whole graph.
  std::sort(region_.begin(), region_.end());
  const auto inside = static_cast<uint32_t>(region_.size());
  region_links_.clear();
  for (uint32_t local = 0; local < inside; ++local) {
    region_local_[region_[local]] = local;
    const Experience& e = experiences_[region_[local]];
    region_links_.insert(region_links_.end(), e.links_from.begin(), e.links_from.end());
    for (uint32_t link_id : e.links_to) {
      if (region_mark_[links_[link_id].from] != search) region_links_.push_back(link_id);
    }
  }
  std::sort(region_links_.begin(), region_links_.end(), [&](uint32_t a, uint32_t b) {
    return links_[a].from < links_[b].from || (links_[a].from == links_[b].from && a < b);
  });
  auto local = [&](uint32_t id) {
    if (region_mark_[id] != search) {
      region_mark_[id] = search;
      region_local_[id] = static_cast<uint32_t>(region_.size());
      region_.push_back(id);
    }
    return region_local_[id];
  };
  relax_links_.clear();
  for (uint32_t link_id : region_links_) {
    const Link& link = links_[link_id];
    const uint32_t from = local(link.from);
    relax_links_.push_back(LinkToRelax(link, from, local(link.to)));
  }
  if (relax_links_.empty()) return false;
  relax_poses_.resize(region_.size());
  for (uint32_t i = 0; i < region_.size(); ++i) relax_poses_[i] = PoseToRelax(experiences_[region_[i]]);
  RelaxPasses<true>(relax_poses_, relax_links_, loops, correction, inside);
  for (uint32_t i = 0; i < inside; ++i) {
    Experience& e = experiences_[region_[i]];
    e.x = relax_poses_[i].x;
    e.y = relax_poses_[i].y;
    e.th = relax_poses_[i].th;
  }
  return true;
}

void ExperienceGraph::SolveLeastSquares() {
  const auto n = static_cast<uint32_t>(experiences_.size());
  if (links_.empty()) return;
  // Connected parts: each keeps its lowest id fixed in the solve (the graph Laplacian is
  // singular along each part's constant vector), and its mean restored after.
  std::vector<uint32_t> part(n);
  for (uint32_t i = 0; i < n; ++i) part[i] = i;
  auto root = [&](uint32_t i) {
    while (part[i] != i) i = part[i] = part[part[i]];
    return i;
  };
  for (const Link& l : links_) {
    const uint32_t a = root(l.from), b = root(l.to);
    if (a != b) part[std::max(a, b)] = std::min(a, b);
  }
  std::vector<bool> anchor(n);
  std::vector<double> inverse_size(n, 0.0);
  for (uint32_t i = 0; i < n; ++i) {
    part[i] = root(i);
    anchor[i] = part[i] == i;
    inverse_size[part[i]] += 1;
  }
  for (uint32_t i = 0; i < n; ++i) {
    if (anchor[i]) inverse_size[i] = 1 / inverse_size[i];
  }
  internal::ChainReducedLaplacian laplacian(n, links_, anchor);
  if (!laplacian.ok()) return;  // cannot happen: each part has an anchor

  // The poses side by side: the passes below read them in link order, which an
  // Experience's size would spread over many cache lines.
  std::vector<double> th(n), x(n), y(n);
  for (uint32_t i = 0; i < n; ++i) {
    th[i] = experiences_[i].th;
    x[i] = experiences_[i].x;
    y[i] = experiences_[i].y;
  }
  // Solves L delta = -g for residuals r (g[to] += r, g[from] -= r) and returns delta for
  // every experience, shifted so that each part's mean does not move.
  std::vector<double> g(n), delta(n), mean(n);
  auto correction = [&](auto residual) -> const std::vector<double>& {
    std::fill(g.begin(), g.end(), 0.0);
    for (uint32_t id = 0; id < links_.size(); ++id) {
      const Link& l = links_[id];
      const double r = residual(id, l);
      g[l.to] += r;
      g[l.from] -= r;
    }
    laplacian.Solve(g, delta);
    std::fill(mean.begin(), mean.end(), 0.0);
    for (uint32_t i = 0; i < n; ++i) mean[part[i]] += delta[i];
    for (uint32_t i = 0; i < n; ++i) delta[i] -= mean[part[i]] * inverse_size[part[i]];
    return delta;
  };

  // Headings: linearised around the current ones; a step or two settles the wrap-around.
  for (int step = 0; step < 4; ++step) {
    const std::vector<double>& d =
        correction([&](uint32_t, const Link& l) { return SignedDeltaAngle(th[l.from] + l.facing, th[l.to]); });
    double largest = 0;
    for (uint32_t i = 0; i < n; ++i) {
      th[i] = WrapToPi(th[i] + d[i]);
      largest = std::max(largest, std::abs(d[i]));
    }
    if (largest < 1e-12) break;
  }
  // Positions given the headings: linear, one solve per axis.
  std::vector<double> along_x(links_.size()), along_y(links_.size());
  for (uint32_t id = 0; id < links_.size(); ++id) {
    const Link& l = links_[id];
    const double direction = th[l.from] + l.heading;
    along_x[id] = l.d * std::cos(direction);
    along_y[id] = l.d * std::sin(direction);
  }
  const std::vector<double> dx =
      correction([&](uint32_t id, const Link& l) { return x[l.to] - (x[l.from] + along_x[id]); });
  const std::vector<double>& dy =
      correction([&](uint32_t id, const Link& l) { return y[l.to] - (y[l.from] + along_y[id]); });
  for (uint32_t i = 0; i < n; ++i) {
    experiences_[i].th = th[i];
    experiences_[i].x = x[i] + dx[i];
    experiences_[i].y = y[i] + dy[i];
  }
}

size_t ExperienceGraph::bytes() const {
  size_t total = experiences_.size() * sizeof(Experience) + links_.size() * sizeof(Link) +
                 relax_poses_.capacity() * sizeof(RelaxPose) + relax_links_.capacity() * sizeof(RelaxLink) +
                 (region_.capacity() + region_mark_.capacity() + region_local_.capacity() + region_links_.capacity()) *
                     sizeof(uint32_t);
  for (const Experience& e : experiences_) {
    total += (e.links_from.capacity() + e.links_to.capacity()) * sizeof(uint32_t);
  }
  return total;
}

}  // namespace ratslam
