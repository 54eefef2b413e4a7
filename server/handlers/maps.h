// MapService's unary calls on maps: CreateMap, ListMaps, GetMap, DeleteMap and GetMapStats.
// Each runs on the control executor, which the store's calls may block.
#ifndef RATSLAM_SERVER_HANDLERS_MAPS_H_
#define RATSLAM_SERVER_HANDLERS_MAPS_H_

#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "ratslam/v1/slam.pb.h"
#include "server/service_context.h"

namespace ratslam::server {

grpc::ServerUnaryReactor* CreateMap(ServiceContext& context, grpc::CallbackServerContext* call,
                                    const v1::CreateMapRequest* request, v1::MapInfo* response);
grpc::ServerUnaryReactor* ListMaps(ServiceContext& context, grpc::CallbackServerContext* call,
                                   v1::ListMapsResponse* response);
grpc::ServerUnaryReactor* GetMap(ServiceContext& context, grpc::CallbackServerContext* call,
                                 const v1::GetMapRequest* request, v1::MapInfo* response);
grpc::ServerUnaryReactor* DeleteMap(ServiceContext& context, grpc::CallbackServerContext* call,
                                    const v1::DeleteMapRequest* request);
grpc::ServerUnaryReactor* GetMapStats(ServiceContext& context, grpc::CallbackServerContext* call,
                                      const v1::GetMapStatsRequest* request, v1::MapStats* response);

// GetMapStats's answer for `map` (control executor: it reads the store).
absl::Status FillMapStats(ServiceContext& context, const std::string& map, v1::MapStats* response);

// `info` as MapService answers it, with the sessions open on the map now.
void FillMapInfo(const storage::MapInfo& info, int open_sessions, v1::MapInfo* out);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_HANDLERS_MAPS_H_
