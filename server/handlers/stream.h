// SlamService.Stream: one session per stream, its frames applied by the map's worker.
#ifndef RATSLAM_SERVER_HANDLERS_STREAM_H_
#define RATSLAM_SERVER_HANDLERS_STREAM_H_

#include <grpcpp/grpcpp.h>

#include "ratslam/v1/slam.pb.h"
#include "server/service_context.h"

namespace ratslam::server {

grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>* NewStreamReactor(ServiceContext& context,
                                                                                 grpc::CallbackServerContext* call);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_HANDLERS_STREAM_H_
