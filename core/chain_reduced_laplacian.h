// The linear solve behind ExperienceGraph::SolveLeastSquares: the graph Laplacian of the
// experience map, with chains and dead ends eliminated exactly before what is left is
// factorised. Internal to the core; its own file so that it can be tested against a dense
// solve.
#ifndef RATSLAM_CORE_CHAIN_REDUCED_LAPLACIAN_H_
#define RATSLAM_CORE_CHAIN_REDUCED_LAPLACIAN_H_

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "Eigen/SparseCholesky"
#include "core/experience_map.h"

namespace ratslam::internal {

// Solves L x = -g, where L is the graph Laplacian with one unit of weight per link (self
// links left out, parallel links adding up) and each anchor's x is held at 0.
//
// A route's graph is mostly chains: an experience with one or two neighbours is
// eliminated exactly (Gaussian elimination of its row, which leaves the Laplacian of a
// graph whose links replace the chain: a dead end folds into its neighbour, two links in
// series become one of the combined weight). Only what remains, the junctions of loop
// closures, goes to a sparse Cholesky factorisation; the eliminated experiences are
// filled in after. The eliminations are linear in the graph, and the result is that of
// factorising the whole Laplacian, up to rounding.
//
// The Laplacian is singular along each connected part's constant vector, so every part
// needs an anchor, and an experience without links (a part of its own) must be one.
// The constructor eliminates and factorises once; each Solve then costs a pass over the
// eliminated experiences and a solve with the factor (SolveLeastSquares solves up to six times).
//
// Thread safety: Solve reuses a buffer; one call at a time.
class ChainReducedLaplacian {
 public:
  // The Laplacian of experiences 0 .. n - 1 joined by `links` (each end below n), with
  // anchor[v] (n entries) true for the experiences held at 0.
  ChainReducedLaplacian(uint32_t n, std::span<const Link> links, const std::vector<bool>& anchor);

  // False only if the factorisation failed, which each part's anchor rules out.
  bool ok() const { return remaining_ == 0 || solver_.info() == Eigen::Success; }

  // The experiences eliminated exactly (dead ends and links of chains), and those left to
  // the factorisation: every experience is one or the other, or an anchor. What a solve
  // costs grows with factorised(), the junctions, more than with the graph.
  size_t eliminated() const { return steps_.size(); }
  size_t factorised() const { return static_cast<size_t>(remaining_); }

  // x = L^-1 (-g); `g` (one entry per experience) is used up. `x` has n entries; every
  // anchor's is 0.
  void Solve(std::vector<double>& g, std::vector<double>& x);

 private:
  static constexpr uint32_t kNone = ~uint32_t{0};
  // One eliminated experience: `v`, whose neighbours were `a` and `b` (none for a dead
  // end) through links of weight wa and wb. Its row says
  //   x[v] = share_a x[a] + (1 - share_a) x[b] - g[v] / (wa + wb),
  // with share_a = wa / (wa + wb), and it passes g[v] on in the same shares.
  struct Step {
    uint32_t v, a, b;
    double share_a, inverse_weight;
  };

  uint32_t Find(uint32_t v, uint32_t u) const;
  void AddWeight(uint32_t v, uint32_t u, double w);
  void Remove(uint32_t v, uint32_t u);
  // v's link to `old` becomes a link to `now` of weight w (added to one v already has).
  void Replace(uint32_t v, uint32_t old, uint32_t now, double w);

  std::vector<uint32_t> begin_, degree_, neighbour_;
  std::vector<double> weight_;
  std::vector<Step> steps_;
  std::vector<int> index_;
  int remaining_ = 0;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver_;
  Eigen::VectorXd rhs_;
};

}  // namespace ratslam::internal

#endif  // RATSLAM_CORE_CHAIN_REDUCED_LAPLACIAN_H_
