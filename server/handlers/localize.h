// MapService.Localize: one image recognised against a map's landmarks, without a session
// and without changing the map; runs on the map's worker between its frames.
#ifndef RATSLAM_SERVER_HANDLERS_LOCALIZE_H_
#define RATSLAM_SERVER_HANDLERS_LOCALIZE_H_

#include <grpcpp/grpcpp.h>

#include "ratslam/v1/slam.pb.h"
#include "server/service_context.h"

namespace ratslam::server {

grpc::ServerUnaryReactor* Localize(ServiceContext& context, grpc::CallbackServerContext* call,
                                   const v1::LocalizeRequest* request, v1::LocalizeResponse* response);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_HANDLERS_LOCALIZE_H_
