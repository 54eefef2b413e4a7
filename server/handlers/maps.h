// MapService's unary calls on maps: CreateMap, ListMaps, GetMap, DeleteMap and GetMapStats,
// each on the control executor, which the store's calls may block; and GetMetrics, which
// reads no store and answers at once, so that a scrape is answered while the control
// thread is busy.
#ifndef RATSLAM_SERVER_HANDLERS_MAPS_H_
#define RATSLAM_SERVER_HANDLERS_MAPS_H_

#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "ratslam/v1/slam.pb.h"
#include "server/service_context.h"

namespace ratslam::server {

grpc::ServerUnaryReactor* CreateMap(ServiceContext& context, grpc::CallbackServerContext* call,
                                    const v1::CreateMapRequest* request, v1::MapInfo* response);
grpc::ServerUnaryReactor* ListMaps(ServiceContext& context, grpc::CallbackServerContext* call,
                                   const v1::ListMapsRequest* request, v1::ListMapsResponse* response);
grpc::ServerUnaryReactor* GetMap(ServiceContext& context, grpc::CallbackServerContext* call,
                                 const v1::GetMapRequest* request, v1::MapInfo* response);
grpc::ServerUnaryReactor* DeleteMap(ServiceContext& context, grpc::CallbackServerContext* call,
                                    const v1::DeleteMapRequest* request);
grpc::ServerUnaryReactor* GetMapStats(ServiceContext& context, grpc::CallbackServerContext* call,
                                      const v1::GetMapStatsRequest* request, v1::MapStats* response);
grpc::ServerUnaryReactor* GetMetrics(ServiceContext& context, grpc::CallbackServerContext* call,
                                     v1::Metrics* response);

// The map a request names: `map`, or for older clients its old spelling `name`;
// InvalidArgument when both are set and differ, or the name is not one a map may have
// (empty, unless `may_be_empty`: an import takes the name in its file).
absl::StatusOr<std::string> RequestedMap(const std::string& map, const std::string& name, bool may_be_empty = false);
// The same for any request with both fields. The deprecated field is read here only.
template <typename Request>
absl::StatusOr<std::string> RequestedMap(const Request& request, bool may_be_empty = false) {
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
  return RequestedMap(request.map(), request.name(), may_be_empty);
#pragma GCC diagnostic pop
}

// GetMapStats's answer for `map` (control executor: it reads the store).
absl::Status FillMapStats(ServiceContext& context, const std::string& map, v1::MapStats* response);

// `info` as MapService answers it, with the sessions open on the map now.
void FillMapInfo(const storage::MapInfo& info, int open_sessions, v1::MapInfo* out);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_HANDLERS_MAPS_H_
