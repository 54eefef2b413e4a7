#include "server/service.h"

#include "server/handlers/graph.h"
#include "server/handlers/localize.h"
#include "server/handlers/maps.h"
#include "server/handlers/stream.h"
#include "server/handlers/transfers.h"
#include "server/handlers/watch.h"

namespace ratslam::server {

grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>* SlamServiceImpl::Stream(
    grpc::CallbackServerContext* call) {
  return NewStreamReactor(context_, call);
}

grpc::ServerUnaryReactor* MapServiceImpl::CreateMap(grpc::CallbackServerContext* call,
                                                    const v1::CreateMapRequest* request, v1::MapInfo* response) {
  return server::CreateMap(context_, call, request, response);
}

grpc::ServerUnaryReactor* MapServiceImpl::ListMaps(grpc::CallbackServerContext* call,
                                                   const v1::ListMapsRequest* request, v1::ListMapsResponse* response) {
  return server::ListMaps(context_, call, request, response);
}

grpc::ServerUnaryReactor* MapServiceImpl::GetMap(grpc::CallbackServerContext* call, const v1::GetMapRequest* request,
                                                 v1::MapInfo* response) {
  return server::GetMap(context_, call, request, response);
}

grpc::ServerUnaryReactor* MapServiceImpl::DeleteMap(grpc::CallbackServerContext* call,
                                                    const v1::DeleteMapRequest* request, v1::DeleteMapResponse*) {
  return server::DeleteMap(context_, call, request);
}

grpc::ServerUnaryReactor* MapServiceImpl::GetMapStats(grpc::CallbackServerContext* call,
                                                      const v1::GetMapStatsRequest* request, v1::MapStats* response) {
  return server::GetMapStats(context_, call, request, response);
}

grpc::ServerWriteReactor<v1::MapChunk>* MapServiceImpl::ExportMap(grpc::CallbackServerContext* call,
                                                                  const v1::ExportMapRequest* request) {
  return NewExportReactor(context_, call, *request);
}

grpc::ServerReadReactor<v1::ImportMapRequest>* MapServiceImpl::ImportMap(grpc::CallbackServerContext* call,
                                                                         v1::MapInfo* response) {
  return NewImportReactor(context_, call, response);
}

grpc::ServerUnaryReactor* MapServiceImpl::Localize(grpc::CallbackServerContext* call,
                                                   const v1::LocalizeRequest* request, v1::LocalizeResponse* response) {
  return server::Localize(context_, call, request, response);
}

grpc::ServerUnaryReactor* MapServiceImpl::GetMapGraph(grpc::CallbackServerContext* call,
                                                      const v1::GetMapGraphRequest* request, v1::MapGraph* response) {
  return server::GetMapGraph(context_, call, request, response);
}

grpc::ServerUnaryReactor* MapServiceImpl::GetLandmark(grpc::CallbackServerContext* call,
                                                      const v1::GetLandmarkRequest* request, v1::Landmark* response) {
  return server::GetLandmark(context_, call, request, response);
}

grpc::ServerWriteReactor<v1::MapEvent>* MapServiceImpl::WatchMap(grpc::CallbackServerContext* call,
                                                                 const v1::WatchMapRequest* request) {
  return NewWatchReactor(context_, call, *request);
}

grpc::ServerUnaryReactor* MapServiceImpl::GetMetrics(grpc::CallbackServerContext* call, const v1::GetMetricsRequest*,
                                                     v1::Metrics* response) {
  return server::GetMetrics(context_, call, response);
}

}  // namespace ratslam::server
