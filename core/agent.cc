#include "core/agent.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace ratslam {
namespace {

absl::Status Invalid(absl::string_view what) { return absl::InvalidArgumentError(absl::StrCat("agent state: ", what)); }

}  // namespace

v1::AgentState AgentToState(const Agent& agent) {
  v1::AgentState s;
  const PoseCellState& pc = agent.pose_cells;
  s.set_pc_dim_xy(static_cast<uint32_t>(pc.dim_xy));
  s.set_pc_dim_th(static_cast<uint32_t>(pc.dim_th));
  for (size_t i = 0; i < pc.activity.size(); ++i) {
    if (pc.activity[i] != 0) {
      s.add_pc_active_index(static_cast<uint32_t>(i));
      s.add_pc_active_value(pc.activity[i]);
    }
  }
  s.set_pc_best_x(pc.best_x);
  s.set_pc_best_y(pc.best_y);
  s.set_pc_best_th(pc.best_th);
  s.set_pc_vt_delta_th(pc.vt_delta_th);
  for (const TemplateDecay& d : pc.decays) {
    v1::TemplateDecay* out = s.add_decays();
    out->set_template_id(d.template_id);
    out->set_decay(d.decay);
  }
  if (pc.current_template) s.set_current_template(*pc.current_template);
  if (pc.previous_template) s.set_previous_template(*pc.previous_template);

  const ExperienceCursor& c = agent.cursor;
  if (c.current) s.set_current_experience(*c.current);
  s.set_accum_x(c.accum_x);
  s.set_accum_y(c.accum_y);
  s.set_accum_facing(c.accum_facing);
  s.set_accum_time(c.accum_time);
  s.set_relative_rad(c.relative_rad);

  const VisualOdometryState& vo = agent.visual_odometry;
  s.set_vo_has_previous(vo.has_previous);
  for (double v : vo.vtrans_profile) s.add_vo_vtrans_profile(v);
  for (double v : vo.vrot_profile) s.add_vo_vrot_profile(v);

  if (agent.last_timestamp) s.set_last_timestamp(*agent.last_timestamp);
  s.set_frames(agent.frames);
  if (agent.place_run) s.set_place_run(*agent.place_run);
  s.mutable_earlier_place_runs()->Add(agent.earlier_place_runs.begin(), agent.earlier_place_runs.end());
  s.set_place_distance(agent.place_distance);
  if (agent.since_place) s.set_since_place(*agent.since_place);
  return s;
}

absl::StatusOr<Agent> AgentFromState(const v1::AgentState& s, const RatSlamOptions& options, uint32_t template_count,
                                     uint32_t experience_count) {
  const int dim_xy = options.pose_cells().pc_dim_xy();
  const int dim_th = options.pose_cells().pc_dim_th();
  if (s.pc_dim_xy() != static_cast<uint32_t>(dim_xy) || s.pc_dim_th() != static_cast<uint32_t>(dim_th)) {
    return Invalid(absl::StrCat("pose cells are ", s.pc_dim_xy(), "x", s.pc_dim_xy(), "x", s.pc_dim_th(),
                                ", the options say ", dim_xy, "x", dim_xy, "x", dim_th));
  }
  if (s.pc_active_index_size() != s.pc_active_value_size()) {
    return Invalid("pose-cell indices and values differ in number");
  }
  Agent agent;
  PoseCellState& pc = agent.pose_cells;
  pc.dim_xy = dim_xy;
  pc.dim_th = dim_th;
  pc.activity.assign(static_cast<size_t>(dim_xy) * dim_xy * dim_th, 0.0);
  int64_t previous = -1;
  for (int i = 0; i < s.pc_active_index_size(); ++i) {
    const uint32_t index = s.pc_active_index(i);
    const double value = s.pc_active_value(i);
    if (index >= pc.activity.size() || int64_t{index} <= previous) {
      return Invalid("pose-cell indices must ascend within the network");
    }
    if (!(value >= 0) || !std::isfinite(value)) return Invalid("pose-cell activity must be finite and >= 0");
    pc.activity[index] = value;
    previous = index;
  }
  for (double v : {s.pc_best_x(), s.pc_best_y(), s.pc_best_th(), s.pc_vt_delta_th(), s.accum_x(), s.accum_y(),
                   s.accum_facing(), s.accum_time(), s.relative_rad()}) {
    if (!std::isfinite(v)) return Invalid("non-finite pose-cell or odometry value");
  }
  pc.best_x = s.pc_best_x();
  pc.best_y = s.pc_best_y();
  pc.best_th = s.pc_best_th();
  pc.vt_delta_th = s.pc_vt_delta_th();
  int64_t previous_id = -1;
  for (const v1::TemplateDecay& d : s.decays()) {
    if (d.template_id() >= template_count || int64_t{d.template_id()} <= previous_id || !std::isfinite(d.decay())) {
      return Invalid("template decays must name existing templates in ascending order");
    }
    pc.decays.push_back({d.template_id(), d.decay()});
    previous_id = d.template_id();
  }
  if (s.has_current_template()) {
    if (s.current_template() >= template_count) return Invalid("current template does not exist");
    pc.current_template = s.current_template();
  }
  if (s.has_previous_template()) {
    if (s.previous_template() >= template_count) return Invalid("previous template does not exist");
    pc.previous_template = s.previous_template();
  }

  ExperienceCursor& c = agent.cursor;
  if (s.has_current_experience()) {
    if (s.current_experience() >= experience_count) return Invalid("current experience does not exist");
    c.current = s.current_experience();
  }
  c.accum_x = s.accum_x();
  c.accum_y = s.accum_y();
  c.accum_facing = s.accum_facing();
  c.accum_time = s.accum_time();
  c.relative_rad = s.relative_rad();

  VisualOdometryState& vo = agent.visual_odometry;
  for (const auto* profile : {&s.vo_vtrans_profile(), &s.vo_vrot_profile()}) {
    for (double v : *profile) {
      if (!(v >= 0 && v <= 1)) return Invalid("visual-odometry profiles must hold intensities in [0, 1]");
    }
  }
  vo.has_previous = s.vo_has_previous();
  vo.vtrans_profile.assign(s.vo_vtrans_profile().begin(), s.vo_vtrans_profile().end());
  vo.vrot_profile.assign(s.vo_vrot_profile().begin(), s.vo_vrot_profile().end());

  if (s.has_last_timestamp()) {
    if (!std::isfinite(s.last_timestamp())) return Invalid("last timestamp is not finite");
    agent.last_timestamp = s.last_timestamp();
  }
  agent.frames = s.frames();
  // A run the map does not have (a map restored without its places) is not refused: the
  // engine begins a new one when it lays the next place.
  if (!(std::isfinite(s.place_distance()) && s.place_distance() >= 0) ||
      (s.has_since_place() && !(std::isfinite(s.since_place()) && s.since_place() >= 0))) {
    return Invalid("place distances must be finite and not negative");
  }
  if (s.has_place_run()) agent.place_run = s.place_run();
  // Runs are numbered as they begin, so a session's are ascending and its current one the
  // last: anything else did not come from AgentToState.
  for (int i = 0; i < s.earlier_place_runs_size(); ++i) {
    const uint32_t run = s.earlier_place_runs(i);
    if ((i > 0 && run <= s.earlier_place_runs(i - 1)) || !s.has_place_run() || run >= s.place_run()) {
      return Invalid("earlier place runs must be ascending and below place_run");
    }
  }
  agent.earlier_place_runs.assign(s.earlier_place_runs().begin(), s.earlier_place_runs().end());
  agent.place_distance = s.place_distance();
  if (s.has_since_place()) agent.since_place = s.since_place();
  return agent;
}

}  // namespace ratslam
