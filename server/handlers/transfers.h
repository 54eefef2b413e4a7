// MapService.ExportMap and ImportMap: whole maps as SQLite files, streamed in chunks
// through a scratch file, with a SHA-256 over the file; read and written on the
// `transfers` executor.
#ifndef RATSLAM_SERVER_HANDLERS_TRANSFERS_H_
#define RATSLAM_SERVER_HANDLERS_TRANSFERS_H_

#include <grpcpp/grpcpp.h>

#include "ratslam/v1/slam.pb.h"
#include "server/service_context.h"

namespace ratslam::server {

grpc::ServerWriteReactor<v1::MapChunk>* NewExportReactor(ServiceContext& context, grpc::CallbackServerContext* call,
                                                         const v1::ExportMapRequest& request);
grpc::ServerReadReactor<v1::ImportMapRequest>* NewImportReactor(ServiceContext& context,
                                                                grpc::CallbackServerContext* call,
                                                                v1::MapInfo* response);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_HANDLERS_TRANSFERS_H_
