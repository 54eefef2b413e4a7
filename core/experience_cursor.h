// The per-agent cursor on the experience map, and what an agent does to the graph from it:
// a new experience, a loop closure, or a move that changes nothing (localisation). Cursors
// are independent of each other: any number of them walk one graph, and the engine keeps
// one per agent (core/agent.h).
#ifndef RATSLAM_CORE_EXPERIENCE_CURSOR_H_
#define RATSLAM_CORE_EXPERIENCE_CURSOR_H_

#include <cstdint>
#include <optional>

#include "core/experience_map.h"
#include "core/types.h"

namespace ratslam {

// One agent's place in the graph: the current experience and the odometry integrated since
// it was entered (world-frame displacement, absolute facing, elapsed time).
struct ExperienceCursor {
  std::optional<uint32_t> current;
  double accum_x = 0;
  double accum_y = 0;
  double accum_facing = 0;
  double accum_time = 0;
  double relative_rad = 0;  // view heading correction applied when it was entered

  // Dead-reckons by `odometry` over `dt` seconds (heading first, as OpenRatSLAM).
  void Integrate(const Odometry& odometry, double dt);
};

// The agent's pose: the current experience's pose plus the displacement since it, or the
// displacement from the origin before any experience exists.
Pose2D CurrentPose(const ExperienceGraph& graph, const ExperienceCursor& cursor);

// Creates an experience at the current pose, linked from the current experience (if any)
// by the accumulated odometry, and makes it current. Returns its id; `link_id` receives the
// new link's id when one was made.
uint32_t CreateExperienceAtCursor(ExperienceGraph& graph, ExperienceCursor& cursor, uint32_t template_id, double pc_x,
                                  double pc_y, double pc_th, std::optional<uint32_t>* link_id);

// Loop closure: links the current experience (if any, and not linked already) to `target`
// by the accumulated odometry with the view's `relative_rad`, then moves the cursor to
// `target`. Returns the new link's id, if one was made.
std::optional<uint32_t> LinkCursorTo(ExperienceGraph& graph, ExperienceCursor& cursor, uint32_t target,
                                     double relative_rad);

// Moves the cursor to `target` without touching the graph (localisation).
void MoveCursorTo(const ExperienceGraph& graph, ExperienceCursor& cursor, uint32_t target, double relative_rad);

}  // namespace ratslam

#endif  // RATSLAM_CORE_EXPERIENCE_CURSOR_H_
