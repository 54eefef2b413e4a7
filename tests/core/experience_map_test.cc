#include "core/experience_map.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "core/angles.h"
#include "core/experience_cursor.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

// Drives a 10 m square with a biased gyro, one experience per metre, and closes the loop
// back to the first experience at the end.
struct Square {
  ExperienceGraph graph;
  std::vector<Pose2D> truth;  // of each experience
};

Square DriveSquare(double gyro_bias) {
  Square sq;
  ExperienceCursor c;
  std::optional<uint32_t> link;
  Pose2D truth{0, 0, 0};
  CreateExperienceAtCursor(sq.graph, c, 0, 0, 0, 0, &link);
  sq.truth.push_back(truth);
  for (int side = 0; side < 4; ++side) {
    for (int metre = 0; metre < 10; ++metre) {
      const bool corner = metre == 9;
      const double turn = corner ? kPi / 2 : 0;
      // True motion: 1 m ahead, then turn at the corner.
      truth.x += std::cos(truth.theta);
      truth.y += std::sin(truth.theta);
      c.Integrate({1.0, gyro_bias}, 1.0);
      if (side == 3 && corner) {
        c.Integrate({0.0, turn}, 1.0);
        LinkCursorTo(sq.graph, c, 0, 0);  // back at the start, facing as then: loop closure
        break;
      }
      CreateExperienceAtCursor(sq.graph, c, 0, 0, 0, 0, &link);
      truth.theta = WrapToPi(truth.theta + turn);
      c.Integrate({0.0, turn}, 1.0);  // the turn on the spot, measured exactly
      sq.truth.push_back(truth);
    }
  }
  return sq;
}

double MeanError(const Square& sq) {
  std::vector<Pose2D> estimate;
  for (const Experience& e : sq.graph.experiences()) estimate.push_back({e.x, e.y, e.th});
  return testing::AlignedMeanError(sq.truth, estimate);
}

TEST(ExperienceMapTest, ABiasedSquareClosesItsLoopAndRelaxationReducesTheError) {
  Square sq = DriveSquare(/*gyro_bias=*/0.02);
  ASSERT_EQ(sq.graph.size(), 40u);
  ASSERT_EQ(sq.graph.links().size(), 40u);
  EXPECT_EQ(sq.graph.links().back().kind, LinkKind::kLoopClosure);
  const double before = MeanError(sq);
  EXPECT_GT(before, 1.0) << "the bias should have bent the square";
  sq.graph.Relax(200, 0.5);
  const double after = MeanError(sq);
  EXPECT_LT(after, before * 0.5) << "before " << before << " after " << after;
}

TEST(ExperienceMapTest, RelaxationLeavesAConsistentMapAlone) {
  Square sq = DriveSquare(0.0);
  const double before = MeanError(sq);
  EXPECT_LT(before, 1e-9);
  sq.graph.Relax(50, 0.5);
  EXPECT_LT(MeanError(sq), 1e-6);
}

TEST(ExperienceMapTest, LeastSquaresStraightensABiasedSquare) {
  Square sq = DriveSquare(/*gyro_bias=*/0.02);
  const double before = MeanError(sq);
  Square relaxed = sq;
  relaxed.graph.Relax(200, 0.5);
  sq.graph.SolveLeastSquares();
  const double after = MeanError(sq);
  EXPECT_LT(after, before * 0.5) << "before " << before << " after " << after;
  // Not the same poses as relaxation (the loop disagrees with itself), but as good a map.
  EXPECT_LT(after, MeanError(relaxed) * 1.5) << "relaxation's " << MeanError(relaxed);
}

// A graph with loops whose links come from true poses while the experiences sit at noisy
// ones: `chords` links across a ring of `n` as well as the ring itself.
ExperienceGraph NoisyRing(int n, int chords, double pose_noise, double link_noise, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0, 1);
  std::vector<Pose2D> truth;
  for (int i = 0; i < n; ++i) {
    const double a = kTwoPi * i / n;
    truth.push_back({20 * std::cos(a), 20 * std::sin(a), WrapToPi(a + kPi / 2)});
  }
  ExperienceGraph g;
  for (const Pose2D& p : truth) {
    Experience e;
    e.x = p.x + pose_noise * noise(rng);
    e.y = p.y + pose_noise * noise(rng);
    e.th = WrapToPi(p.theta + 0.1 * pose_noise * noise(rng));
    g.AddExperience(e);
  }
  auto link = [&](int f, int t) {
    const Pose2D& a = truth[static_cast<size_t>(f)];
    const Pose2D& b = truth[static_cast<size_t>(t)];
    Link l;
    l.from = static_cast<uint32_t>(f);
    l.to = static_cast<uint32_t>(t);
    l.d = std::hypot(b.x - a.x, b.y - a.y) * (1 + link_noise * noise(rng));
    l.heading = WrapToPi(std::atan2(b.y - a.y, b.x - a.x) - a.theta + link_noise * noise(rng));
    l.facing = WrapToPi(b.theta - a.theta + link_noise * noise(rng));
    g.AddLink(l);
  };
  for (int i = 0; i < n; ++i) link(i, (i + 1) % n);
  for (int c = 0; c < chords; ++c) link(c * n / chords, (c * n / chords + n / 3) % n);
  return g;
}

// OpenRatSLAM's link update as written there, with a sine and cosine per link: what
// Relax computes without them.
void RelaxAsOpenRatSlam(ExperienceGraph& graph, std::vector<Experience>& poses, int loops, double correction) {
  for (int loop = 0; loop < loops; ++loop) {
    for (Experience& from : poses) {
      for (uint32_t link_id : from.links_from) {
        const Link& link = graph.links()[link_id];
        Experience& to = poses[link.to];
        const double ex = (to.x - (from.x + link.d * std::cos(from.th + link.heading))) * correction;
        const double ey = (to.y - (from.y + link.d * std::sin(from.th + link.heading))) * correction;
        from.x += ex, from.y += ey, to.x -= ex, to.y -= ey;
        const double df = SignedDeltaAngle(from.th + link.facing, to.th) * correction;
        from.th = WrapToPi(from.th + df);
        to.th = WrapToPi(to.th - df);
      }
    }
  }
}

TEST(ExperienceMapTest, RelaxationMovesExperiencesAsOpenRatSlamsUpdateDoes) {
  // Loops that disagree, and headings far enough off that some updates turn by more than
  // the small-angle series covers, over one call and over many.
  for (const double pose_noise : {0.05, 3.0}) {
    for (const int loops : {1, 20, 400}) {
      const ExperienceGraph start = NoisyRing(300, 7, pose_noise, 0.02, 11);
      ExperienceGraph graph = start;
      std::vector<Experience> expected(start.experiences().begin(), start.experiences().end());
      for (Experience& e : expected) e.links_from.clear();
      for (const Link& l : graph.links())
        expected[l.from].links_from.push_back(static_cast<uint32_t>(&l - graph.links().data()));
      RelaxAsOpenRatSlam(graph, expected, loops, 0.5);
      graph.Relax(loops, 0.5);
      double largest = 0, moved = 0;
      for (uint32_t i = 0; i < graph.size(); ++i) {
        const Experience& e = graph.experience(i);
        largest = std::max({largest, std::abs(e.x - expected[i].x), std::abs(e.y - expected[i].y),
                            std::abs(SignedDeltaAngle(e.th, expected[i].th))});
        moved = std::max(moved, std::abs(e.x - start.experience(i).x));
      }
      EXPECT_LT(largest, 1e-9) << "pose noise " << pose_noise << ", " << loops << " passes";
      EXPECT_GT(moved, 1e-3) << "the relaxation should have moved the ring";
    }
  }
}

TEST(ExperienceMapTest, RelaxationOfAGraphWithNoLinksChangesNothing) {
  ExperienceGraph graph;
  Experience e;
  e.x = 1, e.y = 2, e.th = 3;
  graph.AddExperience(e);
  graph.Relax(20, 0.5);
  EXPECT_EQ(graph.experience(0).x, 1);
  EXPECT_EQ(graph.experience(0).th, 3);
}

TEST(ExperienceMapTest, RelaxingARegionThatReachesTheWholeGraphIsRelaxBitForBit) {
  const ExperienceGraph start = NoisyRing(300, 7, 0.05, 0.02, 12);
  for (const uint32_t center : {0u, 150u, 299u}) {
    ExperienceGraph whole = start, around = start;
    whole.Relax(20, 0.5);
    around.RelaxAround(center, 300, 20, 0.5);
    for (uint32_t i = 0; i < whole.size(); ++i) {
      ASSERT_EQ(around.experience(i).x, whole.experience(i).x) << "center " << center << ", experience " << i;
      ASSERT_EQ(around.experience(i).y, whole.experience(i).y) << "center " << center << ", experience " << i;
      ASSERT_EQ(around.experience(i).th, whole.experience(i).th) << "center " << center << ", experience " << i;
    }
  }
}

TEST(ExperienceMapTest, RelaxingARegionMovesItAgainstTheMapAroundIt) {
  // A ring without chords: the 21 experiences nearest experience 150 are 140..160. They
  // relax as Relax would with the links that reach them, 139->140 to 160->161 in that
  // order, while 139 and 161 hold still; nothing else moves.
  const ExperienceGraph start = NoisyRing(300, 0, 0.05, 0.02, 13);
  std::vector<Experience> expected(start.experiences().begin(), start.experiences().end());
  auto inside = [](uint32_t id) { return id >= 140 && id <= 160; };
  for (int loop = 0; loop < 20; ++loop) {
    for (uint32_t i = 139; i <= 160; ++i) {
      const Link& link = start.links()[i];
      ASSERT_EQ(link.from, i);
      Experience& from = expected[link.from];
      Experience& to = expected[link.to];
      const double ex = (to.x - (from.x + link.d * std::cos(from.th + link.heading))) * 0.5;
      const double ey = (to.y - (from.y + link.d * std::sin(from.th + link.heading))) * 0.5;
      const double df = SignedDeltaAngle(from.th + link.facing, to.th) * 0.5;
      if (inside(link.from)) from.x += ex, from.y += ey, from.th = WrapToPi(from.th + df);
      if (inside(link.to)) to.x -= ex, to.y -= ey, to.th = WrapToPi(to.th - df);
    }
  }
  ExperienceGraph graph = start;
  graph.RelaxAround(150, 21, 20, 0.5);
  for (uint32_t i = 0; i < graph.size(); ++i) {
    const Experience& e = graph.experience(i);
    if (!inside(i)) {
      EXPECT_EQ(e.x, start.experience(i).x) << i;
      EXPECT_EQ(e.y, start.experience(i).y) << i;
      EXPECT_EQ(e.th, start.experience(i).th) << i;
      continue;
    }
    EXPECT_NEAR(e.x, expected[i].x, 1e-9) << i;
    EXPECT_NEAR(e.y, expected[i].y, 1e-9) << i;
    EXPECT_NEAR(SignedDeltaAngle(e.th, expected[i].th), 0, 1e-9) << i;
  }
  EXPECT_GT(std::abs(graph.experience(150).x - start.experience(150).x), 1e-3) << "the region should have moved";
  // Calls keep their own searches apart: a second region beside the first (159..165) is
  // what the same call makes on a graph with the same poses that never searched before.
  ExperienceGraph fresh;
  for (const Experience& e : graph.experiences()) fresh.AddExperience(e);
  for (const Link& l : graph.links()) ASSERT_TRUE(fresh.AddLink(l).has_value());
  EXPECT_TRUE(graph.RelaxAround(162, 7, 20, 0.5));
  EXPECT_TRUE(fresh.RelaxAround(162, 7, 20, 0.5));
  for (uint32_t i = 0; i < graph.size(); ++i) {
    EXPECT_EQ(graph.experience(i).x, fresh.experience(i).x) << i;
    EXPECT_EQ(graph.experience(i).th, fresh.experience(i).th) << i;
  }
  EXPECT_NE(graph.experience(162).x, start.experience(162).x);
}

TEST(ExperienceMapTest, RelaxingARegionOfAnUnknownOrLonelyExperienceChangesNothing) {
  ExperienceGraph graph = NoisyRing(20, 0, 0.05, 0.02, 14);
  Experience lonely;
  lonely.x = 7;
  graph.AddExperience(lonely);
  const ExperienceGraph start = graph;
  EXPECT_FALSE(graph.RelaxAround(20, 100, 20, 0.5));  // no links reach it
  EXPECT_FALSE(graph.RelaxAround(21, 100, 20, 0.5));  // no such experience
  EXPECT_FALSE(graph.RelaxAround(3, 0, 20, 0.5));     // an empty region
  for (uint32_t i = 0; i < graph.size(); ++i) EXPECT_EQ(graph.experience(i).x, start.experience(i).x) << i;
  // A region of one relaxes it against its neighbours alone.
  EXPECT_TRUE(graph.RelaxAround(3, 1, 20, 0.5));
  for (uint32_t i = 0; i < graph.size(); ++i) {
    if (i == 3) {
      EXPECT_NE(graph.experience(i).x, start.experience(i).x);
    } else {
      EXPECT_EQ(graph.experience(i).x, start.experience(i).x) << i;
    }
  }
}

double LargestLinkResidual(const ExperienceGraph& g) {
  double largest = 0;
  for (const Link& l : g.links()) {
    const Experience& a = g.experience(l.from);
    const Experience& b = g.experience(l.to);
    largest = std::max({largest, std::abs(b.x - a.x - l.d * std::cos(a.th + l.heading)),
                        std::abs(b.y - a.y - l.d * std::sin(a.th + l.heading)),
                        std::abs(SignedDeltaAngle(a.th + l.facing, b.th))});
  }
  return largest;
}

TEST(ExperienceMapTest, LeastSquaresAndRelaxationReachTheSameMapWhenTheLinksAgree) {
  ExperienceGraph solved = NoisyRing(60, 6, /*pose_noise=*/0.5, /*link_noise=*/0, 3);
  ExperienceGraph relaxed = solved;
  ASSERT_GT(LargestLinkResidual(solved), 0.1);
  double mean_x = 0, mean_y = 0;
  for (const Experience& e : solved.experiences()) {
    mean_x += e.x / solved.size();
    mean_y += e.y / solved.size();
  }
  solved.SolveLeastSquares();
  EXPECT_LT(LargestLinkResidual(solved), 1e-9);
  double after_x = 0, after_y = 0;
  for (const Experience& e : solved.experiences()) {
    after_x += e.x / solved.size();
    after_y += e.y / solved.size();
  }
  EXPECT_NEAR(after_x, mean_x, 1e-9);  // the mean stays, as under relaxation
  EXPECT_NEAR(after_y, mean_y, 1e-9);
  relaxed.Relax(20000, 0.5);
  for (uint32_t i = 0; i < solved.size(); ++i) {
    EXPECT_NEAR(relaxed.experience(i).x, solved.experience(i).x, 1e-6) << i;
    EXPECT_NEAR(relaxed.experience(i).y, solved.experience(i).y, 1e-6) << i;
    EXPECT_NEAR(SignedDeltaAngle(relaxed.experience(i).th, solved.experience(i).th), 0, 1e-6) << i;
  }
}

// At a least-squares minimum each experience's heading residuals sum to zero, and so do
// its position residuals given the headings.
void ExpectNoGradient(const ExperienceGraph& g) {
  std::vector<double> th(g.size()), x(g.size()), y(g.size());
  for (const Link& l : g.links()) {
    const Experience& a = g.experience(l.from);
    const Experience& b = g.experience(l.to);
    const double rt = SignedDeltaAngle(a.th + l.facing, b.th);
    const double rx = b.x - a.x - l.d * std::cos(a.th + l.heading);
    const double ry = b.y - a.y - l.d * std::sin(a.th + l.heading);
    th[l.to] += rt, th[l.from] -= rt;
    x[l.to] += rx, x[l.from] -= rx;
    y[l.to] += ry, y[l.from] -= ry;
  }
  for (uint32_t i = 0; i < g.size(); ++i) {
    EXPECT_NEAR(th[i], 0, 1e-9) << i;
    EXPECT_NEAR(x[i], 0, 1e-9) << i;
    EXPECT_NEAR(y[i], 0, 1e-9) << i;
  }
}

TEST(ExperienceMapTest, LeastSquaresLeavesNoGradientWhenTheLinksDisagree) {
  ExperienceGraph g = NoisyRing(200, 10, 0.5, /*link_noise=*/0.02, 5);
  g.SolveLeastSquares();
  ExpectNoGradient(g);
  EXPECT_GT(LargestLinkResidual(g), 1e-3);  // the links do disagree
}

// The solve eliminates dead ends and chains before factorising what is left: every shape
// those steps meet must still give the minimum, each part keeping its mean.
TEST(ExperienceMapTest, LeastSquaresSolvesTreesChainsSeveralPartsAndSelfLinks) {
  ExperienceGraph g = NoisyRing(120, 7, 0.5, /*link_noise=*/0.02, 11);
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> unit(-1, 1);
  auto add = [&](uint32_t from) {
    Experience e;
    e.x = 30 * unit(rng), e.y = 30 * unit(rng), e.th = 3 * unit(rng);
    const uint32_t id = g.AddExperience(e);
    if (from != id) {
      Link l;
      l.from = from, l.to = id, l.d = 1 + unit(rng), l.heading = unit(rng), l.facing = unit(rng);
      EXPECT_TRUE(g.AddLink(l).has_value());
    }
    return id;
  };
  auto link = [&](uint32_t from, uint32_t to) {
    Link l;
    l.from = from, l.to = to, l.d = 2 + unit(rng), l.heading = unit(rng), l.facing = unit(rng);
    g.AddLink(l);
  };
  // A tree off the ring: a chain with a fork and a dead end on each branch.
  uint32_t tip = add(7);
  for (int i = 0; i < 5; ++i) tip = add(tip);
  const uint32_t fork = tip;
  for (int i = 0; i < 4; ++i) tip = add(tip);
  tip = fork;
  for (int i = 0; i < 3; ++i) tip = add(tip);
  // A second part: a ring of 12 closed twice, with a tail, and a self link.
  const uint32_t first = add(g.size());
  uint32_t last = first;
  for (int i = 0; i < 11; ++i) last = add(last);
  link(last, first);
  link(first + 3, first + 8);
  tip = add(first + 5);
  add(tip);
  link(first + 2, first + 2);
  // A third part of one experience, with nothing to solve.
  const uint32_t alone = add(g.size());
  const Experience alone_before = g.experience(alone);

  const ExperienceGraph before = g;
  g.SolveLeastSquares();
  ExpectNoGradient(g);
  EXPECT_EQ(g.experience(alone).x, alone_before.x);
  EXPECT_EQ(g.experience(alone).th, alone_before.th);
  // Each part's mean stays where it was.
  const std::pair<uint32_t, uint32_t> parts[] = {{0, first}, {first, alone}};
  for (auto [begin, end] : parts) {
    double dx = 0, dy = 0, dth = 0;
    for (uint32_t i = begin; i < end; ++i) {
      dx += g.experience(i).x - before.experience(i).x;
      dy += g.experience(i).y - before.experience(i).y;
      dth += SignedDeltaAngle(before.experience(i).th, g.experience(i).th);
    }
    EXPECT_NEAR(dx, 0, 1e-9) << begin;
    EXPECT_NEAR(dy, 0, 1e-9) << begin;
    // (Each heading's change is seen wrapped, and some turn by more than pi.)
    EXPECT_NEAR(std::remainder(dth, kTwoPi), 0, 1e-9) << begin;
  }
}

}  // namespace
}  // namespace ratslam
