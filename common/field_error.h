// INVALID_ARGUMENT that names the request field at fault, as google.rpc.BadRequest: the
// detail rides on the absl::Status as a payload keyed by its type URL, so it survives
// every layer that passes a status on, and the server's edge (server/status.h) sends each
// payload as a detail of the gRPC status.
#ifndef RATSLAM_COMMON_FIELD_ERROR_H_
#define RATSLAM_COMMON_FIELD_ERROR_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace ratslam {

inline constexpr char kBadRequestTypeUrl[] = "type.googleapis.com/google.rpc.BadRequest";

// InvalidArgument with `message`, naming `field` (a path from the message being checked:
// `local_view.vt_match_threshold`, `image.data`) with `message` as the violation's
// description: write it from the request's values alone.
absl::Status FieldError(absl::string_view field, absl::string_view message);

// `status` with `prefix` put before every field it names: what a message's own check
// found, as a path from the request that holds the message (`options.`, `frame.`).
// Statuses that name no field are returned as they are.
absl::Status WithFieldPrefix(absl::Status status, absl::string_view prefix);

// `status`, naming `field` with `description` if it is an InvalidArgument that names none
// yet: for checks deeper down that know what is wrong but not where it came from. The
// description is given, not the status's message, which may hold what the request does
// not (a server path).
absl::Status NamingField(absl::Status status, absl::string_view field, absl::string_view description);

// `status` with `prefix` put before its message (`frame 12: `), its payloads kept.
absl::Status WithMessagePrefix(const absl::Status& status, absl::string_view prefix);

// The fields `status` names, in order; empty if it names none.
std::vector<std::string> ViolatedFields(const absl::Status& status);

}  // namespace ratslam

#endif  // RATSLAM_COMMON_FIELD_ERROR_H_
