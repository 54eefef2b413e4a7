// absl::Status to grpc::Status, once, at the edge of the server; and text from clients as
// the log may show it.
#ifndef RATSLAM_SERVER_STATUS_H_
#define RATSLAM_SERVER_STATUS_H_

#include <grpcpp/support/status.h>

#include <string>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace ratslam::server {

// Same code (the two enums agree number for number), same message; the status's payloads
// (a google.rpc.BadRequest from FieldError) become the details of a google.rpc.Status in
// the `grpc-status-details-bin` trailer.
grpc::Status ToGrpcStatus(const absl::Status& status);

// `text` (a client or map name, a message that may echo one) for one log line: control
// characters, quotes and non-ASCII bytes escaped (C style), so that no client can forge a
// line, and at most `max` bytes of it.
std::string ForLog(absl::string_view text, size_t max = 200);
std::string ForLog(const absl::Status& status);

// "INVALID_ARGUMENT" and so on, as Abseil and gRPC spell the code: a metric's `code`
// label, the HTTP API's error "code".
std::string CodeName(grpc::StatusCode code);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_STATUS_H_
