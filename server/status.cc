#include "server/status.h"

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"

#include <string>

namespace ratslam::server {

std::string ForLog(absl::string_view text, size_t max) {
  const bool cut = text.size() > max;
  std::string out = absl::CHexEscape(text.substr(0, max));
  if (cut) absl::StrAppend(&out, "...(", text.size(), " bytes)");
  return out;
}

std::string ForLog(const absl::Status& status) {
  return absl::StrCat(absl::StatusCodeToString(status.code()), ": ", ForLog(status.message(), 1000));
}

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), std::string(status.message()));
}

}  // namespace ratslam::server
