// Reading and writing a whole file, with errors a person can act on.
#ifndef RATSLAM_COMMON_FILE_UTIL_H_
#define RATSLAM_COMMON_FILE_UTIL_H_

#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace ratslam {

// The bytes of the file at `path`. NotFound when there is no such file, PermissionDenied
// when it may not be read, FailedPrecondition for a directory, DataLoss when reading fails
// part way; every message names the path and the system's reason.
absl::StatusOr<std::string> ReadFileToString(const std::string& path);

// Writes `bytes` to the file at `path`, replacing what it held. The errors of
// ReadFileToString, and DataLoss when writing fails part way (a full disk).
absl::Status WriteStringToFile(const std::string& path, std::string_view bytes);

// Writes `bytes` as the file at `path` whole or not at all: into a new file beside it,
// synced, then moved into place, so that an interrupted write never leaves a part. Unless
// `replace`, a file already at `path` is kept and the answer is AlreadyExists (checked as
// the file is put in place, so no race can write over one). Other errors as above.
absl::Status WriteFileAtomically(const std::string& path, std::string_view bytes, bool replace);

}  // namespace ratslam

#endif  // RATSLAM_COMMON_FILE_UTIL_H_
