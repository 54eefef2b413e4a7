#include "core/experience_cursor.h"

#include <cmath>

#include "core/angles.h"

namespace ratslam {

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
Link LinkFromCursor(const ExperienceGraph& graph, const ExperienceCursor& cursor, uint32_t to, double relative_rad,
                    LinkKind kind) {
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

void Enter(const ExperienceGraph& graph, ExperienceCursor& cursor, uint32_t id, double relative_rad) {
  cursor.current = id;
  cursor.accum_x = 0;
  cursor.accum_y = 0;
  cursor.accum_facing = WrapToPi(graph.experience(id).th + relative_rad);
  cursor.accum_time = 0;
  cursor.relative_rad = relative_rad;
}

}  // namespace

uint32_t CreateExperienceAtCursor(ExperienceGraph& graph, ExperienceCursor& cursor, uint32_t template_id, double pc_x,
                                  double pc_y, double pc_th, std::optional<uint32_t>* link_id) {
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

std::optional<uint32_t> LinkCursorTo(ExperienceGraph& graph, ExperienceCursor& cursor, uint32_t target,
                                     double relative_rad) {
  std::optional<uint32_t> link_id;
  if (cursor.current && *cursor.current != target) {
    link_id = graph.AddLink(LinkFromCursor(graph, cursor, target, relative_rad, LinkKind::kLoopClosure));
  }
  Enter(graph, cursor, target, relative_rad);
  return link_id;
}

void MoveCursorTo(const ExperienceGraph& graph, ExperienceCursor& cursor, uint32_t target, double relative_rad) {
  Enter(graph, cursor, target, relative_rad);
}

}  // namespace ratslam
