// A map's content on the wire: its experiences, links and landmarks as GetMapGraph pages
// and WatchMap events carry them.
#ifndef RATSLAM_SERVER_MAP_CONTENT_H_
#define RATSLAM_SERVER_MAP_CONTENT_H_

#include <cstdint>

#include "core/map.h"
#include "ratslam/v1/slam.pb.h"

namespace ratslam::server {

void ToGraphExperience(const Map& map, uint32_t id, v1::GraphExperience* out);
void ToGraphLink(const Map& map, uint32_t id, v1::GraphLink* out);
void ToGraphLandmark(const Map& map, uint32_t id, v1::GraphLandmark* out);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_MAP_CONTENT_H_
