#include "server/status.h"

#include "absl/strings/cord.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "google/rpc/status.pb.h"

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
  const auto code = static_cast<grpc::StatusCode>(status.code());
  google::rpc::Status rich;
  status.ForEachPayload([&rich](absl::string_view type_url, const absl::Cord& payload) {
    google::protobuf::Any* detail = rich.add_details();
    detail->set_type_url(std::string(type_url));
    detail->set_value(std::string(payload));
  });
  if (rich.details().empty()) return grpc::Status(code, std::string(status.message()));
  rich.set_code(static_cast<int32_t>(code));
  rich.set_message(std::string(status.message()));
  return grpc::Status(code, std::string(status.message()), rich.SerializeAsString());
}

std::string CodeName(grpc::StatusCode code) {
  return absl::StatusCodeToString(static_cast<absl::StatusCode>(code));  // the same numbers
}

}  // namespace ratslam::server
