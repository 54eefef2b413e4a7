#include "server/map_content.h"

#include <cmath>
#include <numeric>
#include <span>

namespace ratslam::server {

void ToGraphExperience(const Map& map, uint32_t id, v1::GraphExperience* out) {
  const Experience& e = map.graph().experience(id);
  out->set_id(id);
  out->mutable_pose()->set_x(e.x);
  out->mutable_pose()->set_y(e.y);
  out->mutable_pose()->set_theta(e.th);
  out->set_landmark_id(e.template_id);
}

void ToGraphLink(const Map& map, uint32_t id, v1::GraphLink* out) {
  const Link& l = map.graph().links()[id];
  out->set_id(id);
  out->set_from(l.from);
  out->set_to(l.to);
  // In from's frame: the direction of travel is `heading` off from's heading.
  out->set_dx(l.d * std::cos(l.heading));
  out->set_dy(l.d * std::sin(l.heading));
  out->set_dtheta(l.facing);
  out->set_loop_closure(l.kind == LinkKind::kLoopClosure);
}

void ToGraphLandmark(const Map& map, uint32_t id, v1::GraphLandmark* out) {
  const std::span<const uint8_t> cells = map.templates().cells(id);
  out->set_id(id);
  out->set_experiences(map.template_experiences(id).size());
  const uint64_t sum = std::accumulate(cells.begin(), cells.end(), uint64_t{0});
  out->set_mean_intensity(cells.empty() ? 0.0 : static_cast<double>(sum) / (255.0 * cells.size()));
}

}  // namespace ratslam::server
