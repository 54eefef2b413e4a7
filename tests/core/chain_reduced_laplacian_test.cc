// The chain-reduced solve against the plain one it stands for: the same Laplacian system,
// dense, restricted to the experiences that are not anchors and solved by Eigen's LDLT.
// Every shape its eliminations meet (chains, loops, dead ends, junctions, parallel and self
// links, several parts) must give that answer, and eliminate what it says it does.
#include "core/chain_reduced_laplacian.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <numeric>
#include <random>
#include <span>
#include <vector>

#include "Eigen/Dense"
#include "core/experience_map.h"
#include "gtest/gtest.h"

namespace ratslam::internal {
namespace {

Link Join(uint32_t from, uint32_t to) {
  Link l;
  l.from = from;
  l.to = to;
  return l;
}

// The reference: L (one unit per link, self links left out, parallel links adding up) on
// the experiences that are not anchors, L x = -g there, x = 0 at the anchors.
std::vector<double> DenseSolve(uint32_t n, std::span<const Link> links, const std::vector<bool>& anchor,
                               const std::vector<double>& g) {
  Eigen::MatrixXd laplacian = Eigen::MatrixXd::Zero(n, n);
  for (const Link& l : links) {
    if (l.from == l.to) continue;
    laplacian(l.from, l.from) += 1;
    laplacian(l.to, l.to) += 1;
    laplacian(l.from, l.to) -= 1;
    laplacian(l.to, l.from) -= 1;
  }
  std::vector<uint32_t> unknown;
  for (uint32_t v = 0; v < n; ++v) {
    if (!anchor[v]) unknown.push_back(v);
  }
  const auto k = static_cast<Eigen::Index>(unknown.size());
  Eigen::MatrixXd a(k, k);
  Eigen::VectorXd b(k);
  for (Eigen::Index i = 0; i < k; ++i) {
    b(i) = -g[unknown[static_cast<size_t>(i)]];
    for (Eigen::Index j = 0; j < k; ++j) {
      a(i, j) = laplacian(unknown[static_cast<size_t>(i)], unknown[static_cast<size_t>(j)]);
    }
  }
  const Eigen::VectorXd solved = a.ldlt().solve(b);
  std::vector<double> x(n, 0.0);
  for (Eigen::Index i = 0; i < k; ++i) x[unknown[static_cast<size_t>(i)]] = solved(i);
  return x;
}

std::vector<double> RandomRightHandSide(uint32_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(-1, 1);
  std::vector<double> g(n);
  for (double& v : g) v = unit(rng);
  return g;
}

// Solves with `laplacian` for a few right-hand sides (one factorisation serves them all, as
// in SolveLeastSquares) and compares each with the dense solve; anchors stay at exactly 0.
void ExpectSolvesAsDense(ChainReducedLaplacian& laplacian, uint32_t n, std::span<const Link> links,
                         const std::vector<bool>& anchor) {
  ASSERT_TRUE(laplacian.ok());
  for (unsigned seed : {1u, 2u, 3u}) {
    SCOPED_TRACE(seed);
    const std::vector<double> g = RandomRightHandSide(n, seed);
    const std::vector<double> expected = DenseSolve(n, links, anchor, g);
    std::vector<double> used_up = g, x(n, 7.0);
    laplacian.Solve(used_up, x);
    ASSERT_EQ(x.size(), n);
    for (uint32_t v = 0; v < n; ++v) {
      if (anchor[v]) {
        EXPECT_EQ(x[v], 0.0) << v;
      } else {
        EXPECT_NEAR(x[v], expected[v], 1e-9 * (1 + std::fabs(expected[v]))) << v;
      }
    }
  }
}

std::vector<bool> AnchorsAt(uint32_t n, std::initializer_list<uint32_t> anchors) {
  std::vector<bool> anchor(n, false);
  for (uint32_t v : anchors) anchor[v] = true;
  return anchor;
}

size_t Count(const std::vector<bool>& anchor) {
  return static_cast<size_t>(std::count(anchor.begin(), anchor.end(), true));
}

TEST(ChainReducedLaplacianTest, AChainIsEliminatedWhole) {
  constexpr uint32_t kN = 10;
  std::vector<Link> links;
  for (uint32_t v = 0; v + 1 < kN; ++v) links.push_back(Join(v, v + 1));
  // Anchored at an end, and in the middle (two dead ends folding towards it).
  for (uint32_t held : {0u, 5u}) {
    SCOPED_TRACE(held);
    const std::vector<bool> anchor = AnchorsAt(kN, {held});
    ChainReducedLaplacian laplacian(kN, links, anchor);
    EXPECT_EQ(laplacian.eliminated(), kN - 1);
    EXPECT_EQ(laplacian.factorised(), 0u);
    ExpectSolvesAsDense(laplacian, kN, links, anchor);
  }
}

TEST(ChainReducedLaplacianTest, ALoopThroughItsAnchorIsEliminatedWhole) {
  // A ring of 8: the last link of the chain around it joins the anchor a second time.
  constexpr uint32_t kN = 8;
  std::vector<Link> links;
  for (uint32_t v = 0; v < kN; ++v) links.push_back(Join(v, (v + 1) % kN));
  const std::vector<bool> anchor = AnchorsAt(kN, {0});
  ChainReducedLaplacian laplacian(kN, links, anchor);
  EXPECT_EQ(laplacian.eliminated(), kN - 1);
  EXPECT_EQ(laplacian.factorised(), 0u);
  ExpectSolvesAsDense(laplacian, kN, links, anchor);
}

// Four junctions, each joined to the other three (three of the six by chains), with a dead
// end off one and the anchor at the end of a tail off another: the chains, the dead end and
// the tail go; the junctions stay, and only they are factorised.
TEST(ChainReducedLaplacianTest, OnlyTheJunctionsAreFactorised) {
  std::vector<Link> links;
  uint32_t next = 4;  // 0 .. 3 are the junctions
  auto chain = [&](uint32_t from, uint32_t to, int inner) {
    uint32_t at = from;
    for (int i = 0; i < inner; ++i) {
      links.push_back(Join(at, next));
      at = next++;
    }
    links.push_back(Join(at, to));
  };
  chain(0, 1, 0);
  chain(0, 2, 3);
  chain(0, 3, 0);
  chain(1, 2, 2);
  chain(1, 3, 0);
  chain(2, 3, 5);
  // A dead end of three off junction 1; a tail of two from junction 2 to the anchor.
  uint32_t tip = 1;
  for (int i = 0; i < 3; ++i) {
    links.push_back(Join(tip, next));
    tip = next++;
  }
  tip = 2;
  for (int i = 0; i < 2; ++i) {
    links.push_back(Join(tip, next));
    tip = next++;
  }
  const uint32_t n = next;
  const std::vector<bool> anchor = AnchorsAt(n, {tip});
  ChainReducedLaplacian laplacian(n, links, anchor);
  EXPECT_EQ(laplacian.factorised(), 4u);
  EXPECT_EQ(laplacian.eliminated(), n - 4 - 1);
  ExpectSolvesAsDense(laplacian, n, links, anchor);
}

// Links given twice add their weights, in either direction; self links are no links.
TEST(ChainReducedLaplacianTest, ParallelLinksAddUpAndSelfLinksAreLeftOut) {
  // Junctions 0 and 1 of a theta graph (three paths between them), the anchor on a tail.
  std::vector<Link> links = {Join(0, 2), Join(2, 1), Join(0, 3), Join(3, 1), Join(0, 1), Join(1, 0),
                             Join(3, 2), Join(2, 3), Join(2, 2), Join(0, 4), Join(4, 4)};
  constexpr uint32_t kN = 5;
  const std::vector<bool> anchor = AnchorsAt(kN, {4});
  ChainReducedLaplacian laplacian(kN, links, anchor);
  EXPECT_EQ(laplacian.eliminated() + laplacian.factorised() + 1, kN);
  ExpectSolvesAsDense(laplacian, kN, links, anchor);
  // The same links without the self links, each parallel pair in one direction: the same
  // system, whatever order the eliminations then take.
  const std::vector<Link> once = {Join(0, 2), Join(2, 1), Join(0, 3), Join(3, 1), Join(0, 1),
                                  Join(0, 1), Join(3, 2), Join(3, 2), Join(0, 4)};
  ChainReducedLaplacian same(kN, once, anchor);
  const std::vector<double> g = RandomRightHandSide(kN, 9);
  std::vector<double> g1 = g, g2 = g, x1(kN), x2(kN);
  laplacian.Solve(g1, x1);
  same.Solve(g2, x2);
  for (uint32_t v = 0; v < kN; ++v) EXPECT_NEAR(x1[v], x2[v], 1e-12 * (1 + std::fabs(x2[v]))) << v;
}

// Parts that share nothing are solved apart, each against its own anchor; an experience
// without links is an anchor and stays at 0.
TEST(ChainReducedLaplacianTest, SeveralPartsEachWithAnAnchor) {
  std::vector<Link> links;
  // Part one: a chain 0 .. 5 anchored at 0. Part two: a ring 6 .. 15 with a chord and a
  // dead end, anchored at its lowest id. Part three: 18 alone. Part four: 16 - 17.
  for (uint32_t v = 0; v < 5; ++v) links.push_back(Join(v, v + 1));
  for (uint32_t v = 6; v < 16; ++v) links.push_back(Join(v, v == 15 ? 6 : v + 1));
  links.push_back(Join(8, 13));
  links.push_back(Join(19, 10));
  links.push_back(Join(17, 16));
  constexpr uint32_t kN = 20;
  const std::vector<bool> anchor = AnchorsAt(kN, {0, 6, 16, 18});
  ChainReducedLaplacian laplacian(kN, links, anchor);
  EXPECT_EQ(laplacian.eliminated() + laplacian.factorised() + Count(anchor), kN);
  ExpectSolvesAsDense(laplacian, kN, links, anchor);
}

// Random graphs as a route makes them: chains, closures between any two experiences and
// several parts, each anchored at its lowest id as SolveLeastSquares anchors them.
TEST(ChainReducedLaplacianTest, RandomGraphsSolveAsDense) {
  for (unsigned seed = 0; seed < 20; ++seed) {
    SCOPED_TRACE(seed);
    std::mt19937 rng(seed);
    const uint32_t n = 20 + static_cast<uint32_t>(rng() % 60);
    std::vector<Link> links;
    for (uint32_t v = 1; v < n; ++v) {
      if (rng() % 12 == 0) continue;       // a new part starts here
      const bool branch = rng() % 6 == 0;  // off an earlier experience, not the last
      links.push_back(Join(branch ? static_cast<uint32_t>(rng() % v) : v - 1, v));
    }
    const uint32_t closures = static_cast<uint32_t>(rng() % 8);
    for (uint32_t c = 0; c < closures; ++c) {
      const auto from = static_cast<uint32_t>(rng() % n);
      links.push_back(Join(from, static_cast<uint32_t>(rng() % n)));
    }
    std::vector<uint32_t> part(n);
    std::iota(part.begin(), part.end(), 0);
    auto root = [&](uint32_t v) {
      while (part[v] != v) v = part[v];
      return v;
    };
    for (const Link& l : links) {
      const uint32_t a = root(l.from), b = root(l.to);
      if (a != b) part[std::max(a, b)] = std::min(a, b);
    }
    std::vector<bool> anchor(n);
    for (uint32_t v = 0; v < n; ++v) anchor[v] = root(v) == v;
    ChainReducedLaplacian laplacian(n, links, anchor);
    EXPECT_EQ(laplacian.eliminated() + laplacian.factorised() + Count(anchor), n);
    ExpectSolvesAsDense(laplacian, n, links, anchor);
  }
}

}  // namespace
}  // namespace ratslam::internal
