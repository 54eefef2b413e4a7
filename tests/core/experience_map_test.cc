#include "core/experience_map.h"

#include <cmath>
#include <vector>

#include "core/angles.h"
#include "gtest/gtest.h"
#include "eval/ate.h"

namespace ratslam {
namespace {

TEST(ExperienceMapTest, CursorDeadReckonsHeadingFirst) {
  ExperienceCursor c;
  c.accum_facing = 0;
  c.Integrate({1.0, kPi / 2}, 1.0);  // turn a quarter, then go 1 m
  EXPECT_NEAR(c.accum_x, 0, 1e-12);
  EXPECT_NEAR(c.accum_y, 1, 1e-12);
  EXPECT_NEAR(c.accum_facing, kPi / 2, 1e-12);
  EXPECT_EQ(c.accum_time, 1.0);
}

TEST(ExperienceMapTest, CreatedExperiencesAreLinkedByTheirOdometry) {
  ExperienceGraph g;
  ExperienceCursor c;
  c.accum_facing = kPi / 2;
  std::optional<uint32_t> link;
  EXPECT_EQ(CreateExperienceAtCursor(g, c, 0, 1, 2, 3, &link), 0u);
  EXPECT_FALSE(link.has_value());
  c.Integrate({2.0, 0}, 1.5);
  EXPECT_EQ(CreateExperienceAtCursor(g, c, 1, 4, 5, 6, &link), 1u);
  ASSERT_TRUE(link.has_value());
  const Link& l = g.links()[*link];
  EXPECT_EQ(l.from, 0u);
  EXPECT_EQ(l.to, 1u);
  EXPECT_NEAR(l.d, 3.0, 1e-12);
  EXPECT_NEAR(l.heading, 0, 1e-12);
  EXPECT_NEAR(l.facing, 0, 1e-12);
  EXPECT_EQ(l.dt, 1.5);
  EXPECT_EQ(l.kind, LinkKind::kOdometry);
  EXPECT_NEAR(g.experience(1).x, 0, 1e-12);
  EXPECT_NEAR(g.experience(1).y, 3, 1e-12);
  EXPECT_EQ(g.experience(1).template_id, 1u);
  EXPECT_EQ(g.experience(1).pc_x, 4);
  EXPECT_EQ(*c.current, 1u);
  EXPECT_EQ(c.accum_x, 0);
  EXPECT_EQ(c.accum_time, 0);  // OpenRatSLAM never resets it: link times grow forever
}

TEST(ExperienceMapTest, LinksAreNeverDuplicated) {
  ExperienceGraph g;
  ExperienceCursor c;
  std::optional<uint32_t> link;
  CreateExperienceAtCursor(g, c, 0, 0, 0, 0, &link);
  c.Integrate({1, 0}, 1);
  CreateExperienceAtCursor(g, c, 0, 0, 0, 0, &link);
  EXPECT_FALSE(LinkCursorTo(g, c, 0, 0).has_value());  // 0 -> 1 exists already
  EXPECT_EQ(*c.current, 0u);
  EXPECT_EQ(g.links().size(), 1u);
  EXPECT_TRUE(g.Linked(1, 0));
}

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
  return eval::ComputePlanarAte(sq.truth, estimate).value().mean;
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

}  // namespace
}  // namespace ratslam
