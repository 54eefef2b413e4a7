// One client's state on a map: its pose cells, its place in the experience graph, its
// visual-odometry history and its clock. Agents are independent of each other; any number
// of them can share one Map.
#ifndef RATSLAM_CORE_AGENT_H_
#define RATSLAM_CORE_AGENT_H_

#include <cstdint>
#include <optional>
#include <vector>

#include "absl/status/statusor.h"
#include "core/experience_cursor.h"
#include "core/options.h"
#include "core/place_sequence.h"
#include "core/pose_cells.h"
#include "core/visual_odometry.h"
#include "ratslam/v1/state.pb.h"

namespace ratslam {

struct Agent {
  PoseCellState pose_cells;
  ExperienceCursor cursor;
  VisualOdometryState visual_odometry;
  std::optional<double> last_timestamp;
  uint64_t frames = 0;

  // Mapping: the run of places this session lays down (core/place_index.h), the runs it
  // laid before that, oldest first (a run pauses on a route the index holds and the next
  // place begins a new one: Engine::LayPlace), how far along them the session is, and how
  // far it came since its last place (none before the first, and while the run pauses).
  // All of them are the session's own: their recent places are no candidates for its
  // matches, and a closure onto any of them must pass loop_closure_max_drift.
  std::optional<uint32_t> place_run;
  std::vector<uint32_t> earlier_place_runs;
  double place_distance = 0;
  std::optional<double> since_place;
  // The frames recognition matches as a sequence (localisation, and mapping's loop
  // closures). Not saved: a resumed session refills it within sequence_length frames,
  // so a sequence closure due in those frames comes later or not at all, and those frames
  // lay places where the session, recognising its route, would have laid none
  // (places_where_recognised). Those are the ways a resumed mapping session does not
  // continue exactly; saving the history would cost sequence_length floats a place.
  PlaceHistory place_history;
};

// Exports everything an agent needs to continue exactly.
v1::AgentState AgentToState(const Agent& agent);

// Rebuilds an agent exported by AgentToState, checking it against the options it will run
// under (pose-cell dimensions) and the map it belongs to (`template_count` templates,
// `experience_count` experiences): InvalidArgument when anything does not fit.
absl::StatusOr<Agent> AgentFromState(const v1::AgentState& state, const RatSlamOptions& options,
                                     uint32_t template_count, uint32_t experience_count);

}  // namespace ratslam

#endif  // RATSLAM_CORE_AGENT_H_
