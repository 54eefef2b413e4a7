// MapService's calls on a map's content: GetMapGraph (the experience graph and its
// landmarks, paged) and GetLandmark (one template as a picture). Both read the map on its
// worker thread, between frames, so that what they report is what is committed.
#ifndef RATSLAM_SERVER_HANDLERS_GRAPH_H_
#define RATSLAM_SERVER_HANDLERS_GRAPH_H_

#include <cstdint>

#include <grpcpp/grpcpp.h>

#include "ratslam/v1/slam.pb.h"
#include "server/service_context.h"

namespace ratslam::server {

grpc::ServerUnaryReactor* GetMapGraph(ServiceContext& context, grpc::CallbackServerContext* call,
                                      const v1::GetMapGraphRequest* request, v1::MapGraph* response);
grpc::ServerUnaryReactor* GetLandmark(ServiceContext& context, grpc::CallbackServerContext* call,
                                      const v1::GetLandmarkRequest* request, v1::Landmark* response);

// GetMapGraph's page sizes: the default and the most one page holds.
inline constexpr uint32_t kDefaultGraphPageSize = 5000;
inline constexpr uint32_t kMaxGraphPageSize = 20000;
// GetLandmark's largest scale, and the width its automatic scale reaches at least.
inline constexpr uint32_t kMaxLandmarkScale = 32;
inline constexpr uint32_t kLandmarkMinWidth = 240;
// GetLandmark's largest picture, pixels.
inline constexpr uint64_t kMaxLandmarkPixels = 1 << 22;

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_HANDLERS_GRAPH_H_
