#include "core/experience_map.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "Eigen/Sparse"
#include "core/angles.h"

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

void ExperienceGraph::Relax(int loops, double correction) {
  for (int loop = 0; loop < loops; ++loop) {
    for (Experience& from : experiences_) {
      for (uint32_t link_id : from.links_from) {
        const Link& link = links_[link_id];
        Experience& to = experiences_[link.to];
        // Where `from` believes `to` is, and the disagreement, split between both ends.
        const double lx = from.x + link.d * std::cos(from.th + link.heading);
        const double ly = from.y + link.d * std::sin(from.th + link.heading);
        const double ex = (to.x - lx) * correction;
        const double ey = (to.y - ly) * correction;
        from.x += ex;
        from.y += ey;
        to.x -= ex;
        to.y -= ey;
        const double df = SignedDeltaAngle(from.th + link.facing, to.th) * correction;
        from.th = WrapToPi(from.th + df);
        to.th = WrapToPi(to.th - df);
      }
    }
  }
}

void ExperienceGraph::SolveLeastSquares() {
  const size_t n = experiences_.size();
  if (links_.empty()) return;
  // Connected parts: each keeps its lowest id fixed in the solve (the graph Laplacian is
  // singular along each part's constant vector), and its mean restored after.
  std::vector<uint32_t> parent(n);
  for (uint32_t i = 0; i < n; ++i) parent[i] = i;
  auto root = [&](uint32_t i) {
    while (parent[i] != i) i = parent[i] = parent[parent[i]];
    return i;
  };
  for (const Link& l : links_) {
    const uint32_t a = root(l.from), b = root(l.to);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);
  }
  std::vector<uint32_t> part(n);
  std::vector<int> index(n, -1);  // unknown of each experience; -1 for a part's anchor
  int unknowns = 0;
  for (uint32_t i = 0; i < n; ++i) {
    part[i] = root(i);
    if (part[i] != i) index[i] = unknowns++;
  }
  if (unknowns == 0) return;
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(4 * links_.size());
  for (const Link& l : links_) {
    const int a = index[l.from], b = index[l.to];
    if (l.from == l.to) continue;
    if (a >= 0) triplets.emplace_back(a, a, 1.0);
    if (b >= 0) triplets.emplace_back(b, b, 1.0);
    if (a >= 0 && b >= 0) {
      triplets.emplace_back(a, b, -1.0);
      triplets.emplace_back(b, a, -1.0);
    }
  }
  Eigen::SparseMatrix<double> laplacian(unknowns, unknowns);
  laplacian.setFromTriplets(triplets.begin(), triplets.end());
  const Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(laplacian);
  if (solver.info() != Eigen::Success) return;  // cannot happen: each part has an anchor

  // Solves L delta = -g for residuals r (g[to] += r, g[from] -= r) and returns delta for
  // every experience, shifted so that each part's mean does not move.
  Eigen::VectorXd g(unknowns);
  std::vector<double> delta(n), sum(n), count(n);
  auto correction = [&](auto residual) -> const std::vector<double>& {
    g.setZero();
    for (uint32_t id = 0; id < links_.size(); ++id) {
      const Link& l = links_[id];
      const double r = residual(l);
      if (index[l.to] >= 0) g[index[l.to]] += r;
      if (index[l.from] >= 0) g[index[l.from]] -= r;
    }
    const Eigen::VectorXd x = solver.solve(-g);
    std::fill(sum.begin(), sum.end(), 0.0);
    std::fill(count.begin(), count.end(), 0.0);
    for (uint32_t i = 0; i < n; ++i) {
      delta[i] = index[i] >= 0 ? x[index[i]] : 0.0;
      sum[part[i]] += delta[i];
      count[part[i]] += 1;
    }
    for (uint32_t i = 0; i < n; ++i) delta[i] -= sum[part[i]] / count[part[i]];
    return delta;
  };

  // Headings: linearised around the current ones; a step or two settles the wrap-around.
  for (int step = 0; step < 4; ++step) {
    const std::vector<double>& d = correction(
        [&](const Link& l) { return SignedDeltaAngle(experiences_[l.from].th + l.facing, experiences_[l.to].th); });
    double largest = 0;
    for (uint32_t i = 0; i < n; ++i) {
      experiences_[i].th = WrapToPi(experiences_[i].th + d[i]);
      largest = std::max(largest, std::abs(d[i]));
    }
    if (largest < 1e-12) break;
  }
  // Positions given the headings: linear, one solve per axis.
  const std::vector<double> dx = correction([&](const Link& l) {
    const Experience& from = experiences_[l.from];
    return experiences_[l.to].x - (from.x + l.d * std::cos(from.th + l.heading));
  });
  const std::vector<double>& dy = correction([&](const Link& l) {
    const Experience& from = experiences_[l.from];
    return experiences_[l.to].y - (from.y + l.d * std::sin(from.th + l.heading));
  });
  for (uint32_t i = 0; i < n; ++i) {
    experiences_[i].x += dx[i];
    experiences_[i].y += dy[i];
  }
}

size_t ExperienceGraph::bytes() const {
  size_t total = experiences_.size() * sizeof(Experience) + links_.size() * sizeof(Link);
  for (const Experience& e : experiences_) {
    total += (e.links_from.capacity() + e.links_to.capacity()) * sizeof(uint32_t);
  }
  return total;
}

void ExperienceCursor::Integrate(const Odometry& odometry, double dt) {
  const double distance = odometry.v_trans * dt;
  accum_facing = WrapToPi(accum_facing + odometry.v_rot * dt);
  accum_x += distance * std::cos(accum_facing);
  accum_y += distance * std::sin(accum_facing);
  accum_time += dt;
}

Pose2D CurrentPose(const ExperienceGraph& graph, const ExperienceCursor& cursor) {
  Pose2D pose{cursor.accum_x, cursor.accum_y, WrapToPi(cursor.accum_facing)};
  if (cursor.current) {
    const Experience& e = graph.experience(*cursor.current);
    pose.x += e.x;
    pose.y += e.y;
  }
  return pose;
}

namespace {

// The link from the cursor's experience to wherever the accumulated odometry leads.
Link LinkFromCursor(const ExperienceGraph& graph, const ExperienceCursor& cursor, uint32_t to,
                    double relative_rad, LinkKind kind) {
  const Experience& from = graph.experience(*cursor.current);
  Link link;
  link.from = *cursor.current;
  link.to = to;
  link.d = std::hypot(cursor.accum_x, cursor.accum_y);
  link.heading = SignedDeltaAngle(from.th, std::atan2(cursor.accum_y, cursor.accum_x));
  link.facing = SignedDeltaAngle(from.th, WrapToPi(cursor.accum_facing + relative_rad));
  link.dt = cursor.accum_time;
  link.kind = kind;
  return link;
}

void Enter(const ExperienceGraph& graph, ExperienceCursor& cursor, uint32_t id,
           double relative_rad) {
  cursor.current = id;
  cursor.accum_x = 0;
  cursor.accum_y = 0;
  cursor.accum_facing = WrapToPi(graph.experience(id).th + relative_rad);
  cursor.accum_time = 0;
  cursor.relative_rad = relative_rad;
}

}  // namespace

uint32_t CreateExperienceAtCursor(ExperienceGraph& graph, ExperienceCursor& cursor,
                                  uint32_t template_id, double pc_x, double pc_y, double pc_th,
                                  std::optional<uint32_t>* link_id) {
  const Pose2D pose = CurrentPose(graph, cursor);
  Experience experience;
  experience.x = pose.x;
  experience.y = pose.y;
  experience.th = pose.theta;
  experience.template_id = template_id;
  experience.pc_x = pc_x;
  experience.pc_y = pc_y;
  experience.pc_th = pc_th;
  const uint32_t id = graph.AddExperience(experience);
  *link_id = std::nullopt;
  if (cursor.current) {
    *link_id = graph.AddLink(LinkFromCursor(graph, cursor, id, 0.0, LinkKind::kOdometry));
  }
  Enter(graph, cursor, id, 0.0);
  return id;
}

std::optional<uint32_t> LinkCursorTo(ExperienceGraph& graph, ExperienceCursor& cursor,
                                     uint32_t target, double relative_rad) {
  std::optional<uint32_t> link_id;
  if (cursor.current && *cursor.current != target) {
    link_id = graph.AddLink(
        LinkFromCursor(graph, cursor, target, relative_rad, LinkKind::kLoopClosure));
  }
  Enter(graph, cursor, target, relative_rad);
  return link_id;
}

void MoveCursorTo(const ExperienceGraph& graph, ExperienceCursor& cursor, uint32_t target,
                  double relative_rad) {
  Enter(graph, cursor, target, relative_rad);
}

}  // namespace ratslam
