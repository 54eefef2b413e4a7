// The gRPC services (callback API): SlamService streams frames into map workers, MapService
// manages maps. This is where each call is registered; each family of calls has its
// handler in server/handlers/, and what they share is ServiceContext
// (server/service_context.h). gRPC's threads only check requests and move messages; the
// engine runs on the map workers and everything that touches the database on the control
// and transfers executors.
#ifndef RATSLAM_SERVER_SERVICE_H_
#define RATSLAM_SERVER_SERVICE_H_

#include <grpcpp/grpcpp.h>

#include "ratslam/v1/slam.grpc.pb.h"
#include "server/service_context.h"

namespace ratslam::server {

class SlamServiceImpl final : public v1::SlamService::CallbackService {
 public:
  explicit SlamServiceImpl(ServiceContext& context) : context_(context) {}
  grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>* Stream(grpc::CallbackServerContext* call) override;

 private:
  ServiceContext& context_;
};

class MapServiceImpl final : public v1::MapService::CallbackService {
 public:
  explicit MapServiceImpl(ServiceContext& context) : context_(context) {}

  grpc::ServerUnaryReactor* CreateMap(grpc::CallbackServerContext* call, const v1::CreateMapRequest* request,
                                      v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* ListMaps(grpc::CallbackServerContext* call, const v1::ListMapsRequest* request,
                                     v1::ListMapsResponse* response) override;
  grpc::ServerUnaryReactor* GetMap(grpc::CallbackServerContext* call, const v1::GetMapRequest* request,
                                   v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* DeleteMap(grpc::CallbackServerContext* call, const v1::DeleteMapRequest* request,
                                      v1::DeleteMapResponse* response) override;
  grpc::ServerUnaryReactor* GetMapStats(grpc::CallbackServerContext* call, const v1::GetMapStatsRequest* request,
                                        v1::MapStats* response) override;
  grpc::ServerWriteReactor<v1::MapChunk>* ExportMap(grpc::CallbackServerContext* call,
                                                    const v1::ExportMapRequest* request) override;
  grpc::ServerReadReactor<v1::ImportMapRequest>* ImportMap(grpc::CallbackServerContext* call,
                                                           v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* Localize(grpc::CallbackServerContext* call, const v1::LocalizeRequest* request,
                                     v1::LocalizeResponse* response) override;
  grpc::ServerUnaryReactor* GetMapGraph(grpc::CallbackServerContext* call, const v1::GetMapGraphRequest* request,
                                        v1::MapGraph* response) override;
  grpc::ServerWriteReactor<v1::MapEvent>* WatchMap(grpc::CallbackServerContext* call,
                                                   const v1::WatchMapRequest* request) override;
  grpc::ServerUnaryReactor* GetMetrics(grpc::CallbackServerContext* call, const v1::GetMetricsRequest* request,
                                       v1::Metrics* response) override;
  grpc::ServerUnaryReactor* GetLandmark(grpc::CallbackServerContext* call, const v1::GetLandmarkRequest* request,
                                        v1::Landmark* response) override;

 private:
  ServiceContext& context_;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_SERVICE_H_
