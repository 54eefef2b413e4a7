#include "core/chain_reduced_laplacian.h"

#include <algorithm>

namespace ratslam::internal {

ChainReducedLaplacian::ChainReducedLaplacian(uint32_t n, std::span<const Link> links, const std::vector<bool>& anchor) {
  // Adjacency, each neighbour once; eliminating never adds a neighbour, so each
  // experience's room is its number of link ends.
  begin_.assign(n + 1, 0);
  for (const Link& l : links) {
    if (l.from == l.to) continue;
    ++begin_[l.from + 1];
    ++begin_[l.to + 1];
  }
  for (uint32_t i = 0; i < n; ++i) begin_[i + 1] += begin_[i];
  neighbour_.resize(begin_[n]);
  weight_.resize(begin_[n]);
  degree_.assign(n, 0);
  for (const Link& l : links) {
    if (l.from == l.to) continue;
    AddWeight(l.from, l.to, 1.0);
    AddWeight(l.to, l.from, 1.0);
  }

  std::vector<uint32_t> ready;
  for (uint32_t v = 0; v < n; ++v) {
    if (!anchor[v] && degree_[v] <= 2) ready.push_back(v);
  }
  std::vector<bool> eliminated(n, false);
  while (!ready.empty()) {
    const uint32_t v = ready.back();
    ready.pop_back();
    if (eliminated[v] || degree_[v] > 2 || degree_[v] == 0) continue;
    const double wa = weight_[begin_[v]];
    Step step{v, neighbour_[begin_[v]], kNone, 1.0, 1.0 / wa};
    if (degree_[v] == 1) {
      Remove(step.a, v);
    } else {
      step.b = neighbour_[begin_[v] + 1];
      const double wb = weight_[begin_[v] + 1];
      step.share_a = wa / (wa + wb);
      step.inverse_weight = 1.0 / (wa + wb);
      const double series = wa * wb / (wa + wb);
      Replace(step.a, v, step.b, series);
      Replace(step.b, v, step.a, series);
    }
    eliminated[v] = true;
    steps_.push_back(step);
    for (uint32_t u : {step.a, step.b}) {
      if (u != kNone && !anchor[u] && degree_[u] <= 2) ready.push_back(u);
    }
  }

  // What is left: the junctions, each still linked to the anchor of its part.
  index_.assign(n, -1);
  int unknowns = 0;
  for (uint32_t v = 0; v < n; ++v) {
    if (!anchor[v] && !eliminated[v]) index_[v] = unknowns++;
  }
  remaining_ = unknowns;
  if (unknowns == 0) return;
  std::vector<Eigen::Triplet<double>> triplets;
  for (uint32_t v = 0; v < n; ++v) {
    if (index_[v] < 0) continue;
    double diagonal = 0;
    for (uint32_t e = begin_[v]; e < begin_[v] + degree_[v]; ++e) {
      diagonal += weight_[e];
      if (index_[neighbour_[e]] >= 0) triplets.emplace_back(index_[v], index_[neighbour_[e]], -weight_[e]);
    }
    triplets.emplace_back(index_[v], index_[v], diagonal);
  }
  Eigen::SparseMatrix<double> reduced(unknowns, unknowns);
  reduced.setFromTriplets(triplets.begin(), triplets.end());
  solver_.compute(reduced);
}

void ChainReducedLaplacian::Solve(std::vector<double>& g, std::vector<double>& x) {
  for (const Step& s : steps_) {
    g[s.a] += g[s.v] * s.share_a;
    if (s.b != kNone) g[s.b] += g[s.v] * (1 - s.share_a);
  }
  std::fill(x.begin(), x.end(), 0.0);
  if (remaining_ > 0) {
    rhs_.resize(remaining_);
    for (size_t v = 0; v < index_.size(); ++v) {
      if (index_[v] >= 0) rhs_[index_[v]] = -g[v];
    }
    const Eigen::VectorXd solved = solver_.solve(rhs_);
    for (size_t v = 0; v < index_.size(); ++v) {
      if (index_[v] >= 0) x[v] = solved[index_[v]];
    }
  }
  for (auto s = steps_.rbegin(); s != steps_.rend(); ++s) {
    const double from_b = s->b == kNone ? 0.0 : (1 - s->share_a) * x[s->b];
    x[s->v] = s->share_a * x[s->a] + from_b - g[s->v] * s->inverse_weight;
  }
}

uint32_t ChainReducedLaplacian::Find(uint32_t v, uint32_t u) const {
  for (uint32_t e = begin_[v]; e < begin_[v] + degree_[v]; ++e) {
    if (neighbour_[e] == u) return e;
  }
  return kNone;
}

void ChainReducedLaplacian::AddWeight(uint32_t v, uint32_t u, double w) {
  if (const uint32_t e = Find(v, u); e != kNone) {
    weight_[e] += w;
    return;
  }
  const uint32_t e = begin_[v] + degree_[v]++;
  neighbour_[e] = u;
  weight_[e] = w;
}

void ChainReducedLaplacian::Remove(uint32_t v, uint32_t u) {
  const uint32_t e = Find(v, u);
  const uint32_t last = begin_[v] + --degree_[v];
  neighbour_[e] = neighbour_[last];
  weight_[e] = weight_[last];
}

void ChainReducedLaplacian::Replace(uint32_t v, uint32_t old, uint32_t now, double w) {
  if (const uint32_t e = Find(v, now); e != kNone) {
    weight_[e] += w;
    Remove(v, old);
    return;
  }
  const uint32_t e = Find(v, old);
  neighbour_[e] = now;
  weight_[e] = w;
}

}  // namespace ratslam::internal
