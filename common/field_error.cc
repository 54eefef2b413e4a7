#include "common/field_error.h"

#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "google/rpc/error_details.pb.h"

namespace ratslam {
namespace {

std::optional<google::rpc::BadRequest> BadRequestOf(const absl::Status& status) {
  const auto payload = status.GetPayload(kBadRequestTypeUrl);  // an absl::optional
  if (!payload) return std::nullopt;
  google::rpc::BadRequest detail;
  if (!detail.ParseFromString(std::string(*payload))) return std::nullopt;
  return detail;
}

void SetBadRequest(absl::Status& status, const google::rpc::BadRequest& detail) {
  status.SetPayload(kBadRequestTypeUrl, absl::Cord(detail.SerializeAsString()));
}

// `status` with one violation as its BadRequest.
absl::Status NameField(absl::Status status, absl::string_view field, absl::string_view description) {
  google::rpc::BadRequest detail;
  google::rpc::BadRequest::FieldViolation* violation = detail.add_field_violations();
  violation->set_field(std::string(field));
  violation->set_description(std::string(description));
  SetBadRequest(status, detail);
  return status;
}

}  // namespace

absl::Status FieldError(absl::string_view field, absl::string_view message) {
  return NameField(absl::InvalidArgumentError(message), field, message);
}

absl::Status WithFieldPrefix(absl::Status status, absl::string_view prefix) {
  std::optional<google::rpc::BadRequest> detail = BadRequestOf(status);
  if (!detail) return status;
  for (google::rpc::BadRequest::FieldViolation& violation : *detail->mutable_field_violations()) {
    violation.set_field(absl::StrCat(prefix, violation.field()));
  }
  SetBadRequest(status, *detail);
  return status;
}

absl::Status NamingField(absl::Status status, absl::string_view field, absl::string_view description) {
  if (!absl::IsInvalidArgument(status) || status.GetPayload(kBadRequestTypeUrl)) return status;
  return NameField(std::move(status), field, description);
}

absl::Status WithMessagePrefix(const absl::Status& status, absl::string_view prefix) {
  if (status.ok()) return status;
  absl::Status out(status.code(), absl::StrCat(prefix, status.message()));
  status.ForEachPayload(
      [&out](absl::string_view type_url, const absl::Cord& payload) { out.SetPayload(type_url, payload); });
  return out;
}

std::vector<std::string> ViolatedFields(const absl::Status& status) {
  std::vector<std::string> fields;
  if (std::optional<google::rpc::BadRequest> detail = BadRequestOf(status)) {
    for (const auto& violation : detail->field_violations()) fields.push_back(violation.field());
  }
  return fields;
}

}  // namespace ratslam
