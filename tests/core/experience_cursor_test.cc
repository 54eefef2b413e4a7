// The per-agent cursor: dead reckoning, and the experiences, links and moves it makes in
// the graph.
#include "core/experience_cursor.h"

#include <cmath>
#include <optional>

#include "core/angles.h"
#include "core/experience_map.h"
#include "gtest/gtest.h"

namespace ratslam {
namespace {

TEST(ExperienceCursorTest, CursorDeadReckonsHeadingFirst) {
  ExperienceCursor c;
  c.accum_facing = 0;
  c.Integrate({1.0, kPi / 2}, 1.0);  // turn a quarter, then go 1 m
  EXPECT_NEAR(c.accum_x, 0, 1e-12);
  EXPECT_NEAR(c.accum_y, 1, 1e-12);
  EXPECT_NEAR(c.accum_facing, kPi / 2, 1e-12);
  EXPECT_EQ(c.accum_time, 1.0);
}

TEST(ExperienceCursorTest, CreatedExperiencesAreLinkedByTheirOdometry) {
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

TEST(ExperienceCursorTest, LinksAreNeverDuplicated) {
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

TEST(ExperienceCursorTest, CurrentPoseIsTheExperiencesPositionPlusTheDisplacement) {
  ExperienceGraph g;
  ExperienceCursor c;
  // Before any experience: the displacement from the origin, with the facing as heading.
  c.Integrate({2.0, 0.5}, 1.0);
  Pose2D pose = CurrentPose(g, c);
  EXPECT_NEAR(pose.x, 2 * std::cos(0.5), 1e-12);
  EXPECT_NEAR(pose.y, 2 * std::sin(0.5), 1e-12);
  EXPECT_NEAR(pose.theta, 0.5, 1e-12);
  // At an experience: its position, the facing it was entered with (its heading and the
  // view's correction), and what was driven since.
  Experience e;
  e.x = 5, e.y = -2, e.th = 1.0;
  const uint32_t id = g.AddExperience(e);
  MoveCursorTo(g, c, id, 0.25);
  pose = CurrentPose(g, c);
  EXPECT_EQ(pose.x, 5);
  EXPECT_EQ(pose.y, -2);
  EXPECT_NEAR(pose.theta, 1.25, 1e-12);
  c.Integrate({2.0, 0}, 1.0);
  pose = CurrentPose(g, c);
  EXPECT_NEAR(pose.x, 5 + 2 * std::cos(1.25), 1e-12);
  EXPECT_NEAR(pose.y, -2 + 2 * std::sin(1.25), 1e-12);
  EXPECT_NEAR(pose.theta, 1.25, 1e-12);
}

TEST(ExperienceCursorTest, MovingTheCursorLeavesTheGraphAlone) {
  ExperienceGraph g;
  ExperienceCursor c;
  std::optional<uint32_t> link;
  CreateExperienceAtCursor(g, c, 0, 0, 0, 0, &link);
  c.Integrate({1.0, 0}, 3.0);
  CreateExperienceAtCursor(g, c, 0, 0, 0, 0, &link);
  c.Integrate({1.0, 0.2}, 1.0);
  MoveCursorTo(g, c, 0, -0.5);
  EXPECT_EQ(g.size(), 2u);
  EXPECT_EQ(g.links().size(), 1u);
  EXPECT_EQ(*c.current, 0u);
  EXPECT_EQ(c.accum_x, 0);
  EXPECT_EQ(c.accum_y, 0);
  EXPECT_EQ(c.accum_time, 0);
  EXPECT_NEAR(c.accum_facing, -0.5, 1e-12);
  EXPECT_EQ(c.relative_rad, -0.5);
}

TEST(ExperienceCursorTest, ALoopClosureLinksByTheOdometryAndTheViewsHeading) {
  ExperienceGraph g;
  ExperienceCursor c;
  std::optional<uint32_t> link;
  CreateExperienceAtCursor(g, c, 0, 0, 0, 0, &link);
  c.Integrate({1.0, 0}, 2.0);
  CreateExperienceAtCursor(g, c, 0, 0, 0, 0, &link);
  c.Integrate({1.0, 0}, 2.0);
  CreateExperienceAtCursor(g, c, 0, 0, 0, 0, &link);  // at (4, 0), heading 0
  c.Integrate({0.0, kPi / 2}, 1.0);                   // a quarter turn left, then 1 m
  c.Integrate({1.0, 0}, 1.0);
  const std::optional<uint32_t> closure = LinkCursorTo(g, c, 0, 0.3);
  ASSERT_TRUE(closure.has_value());
  const Link& l = g.links()[*closure];
  EXPECT_EQ(l.from, 2u);
  EXPECT_EQ(l.to, 0u);
  EXPECT_NEAR(l.d, 1.0, 1e-12);
  EXPECT_NEAR(l.heading, kPi / 2, 1e-12);
  EXPECT_NEAR(l.facing, kPi / 2 + 0.3, 1e-12);  // the facing corrected by the view
  EXPECT_EQ(l.dt, 2.0);
  EXPECT_EQ(l.kind, LinkKind::kLoopClosure);
  EXPECT_EQ(*c.current, 0u);
  EXPECT_EQ(c.accum_x, 0);
  EXPECT_NEAR(c.accum_facing, 0.3, 1e-12);
  EXPECT_EQ(c.relative_rad, 0.3);
  // Closing on the experience it is at links nothing, and enters it again.
  c.Integrate({1.0, 0}, 1.0);
  EXPECT_FALSE(LinkCursorTo(g, c, 0, 0.1).has_value());
  EXPECT_EQ(g.links().size(), 3u);
  EXPECT_EQ(c.accum_x, 0);
  EXPECT_NEAR(c.accum_facing, 0.1, 1e-12);
}

}  // namespace
}  // namespace ratslam
