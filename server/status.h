// absl::Status to grpc::Status, once, at the edge of the server.
#ifndef RATSLAM_SERVER_STATUS_H_
#define RATSLAM_SERVER_STATUS_H_

#include <grpcpp/support/status.h>

#include "absl/status/status.h"

namespace ratslam::server {

// Same code (the two enums agree number for number), same message.
grpc::Status ToGrpcStatus(const absl::Status& status);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_STATUS_H_
