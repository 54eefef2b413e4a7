// MapService.WatchMap: a map's changes as they happen, to a client that may read them
// slower than they come.
#ifndef RATSLAM_SERVER_HANDLERS_WATCH_H_
#define RATSLAM_SERVER_HANDLERS_WATCH_H_

#include <grpcpp/grpcpp.h>

#include "ratslam/v1/slam.pb.h"
#include "server/service_context.h"

namespace ratslam::server {

grpc::ServerWriteReactor<v1::MapEvent>* NewWatchReactor(ServiceContext& context, grpc::CallbackServerContext* call,
                                                        const v1::WatchMapRequest& request);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_HANDLERS_WATCH_H_
