#include "common/file_util.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <system_error>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace ratslam {

namespace {

using File = std::unique_ptr<FILE, int (*)(FILE*)>;

// `path` opened in `mode`, or why not ("read" or "write" naming the action).
absl::StatusOr<File> Open(const std::string& path, const char* mode, const char* action) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    return absl::FailedPreconditionError(absl::StrCat(path, " is a directory, not a file"));
  }
  File file(std::fopen(path.c_str(), mode), &std::fclose);
  if (file == nullptr) {
    const int error = errno;
    const std::string message = absl::StrCat("cannot ", action, " ", path, ": ", std::strerror(error));
    if (error == ENOENT || error == ENOTDIR) return absl::NotFoundError(message);
    if (error == EACCES || error == EPERM || error == EROFS) return absl::PermissionDeniedError(message);
    return absl::FailedPreconditionError(message);
  }
  return file;
}

}  // namespace

absl::StatusOr<std::string> ReadFileToString(const std::string& path) {
  absl::StatusOr<File> opened = Open(path, "rb", "read");
  if (!opened.ok()) return opened.status();
  const File file = *std::move(opened);
  std::string bytes;
  char buffer[1 << 16];
  for (;;) {
    const size_t n = std::fread(buffer, 1, sizeof buffer, file.get());
    bytes.append(buffer, n);
    if (n < sizeof buffer) break;
  }
  if (std::ferror(file.get())) {
    return absl::DataLossError(absl::StrCat("reading ", path, " failed part way: ", std::strerror(errno)));
  }
  return bytes;
}

absl::Status WriteStringToFile(const std::string& path, std::string_view bytes) {
  absl::StatusOr<File> opened = Open(path, "wb", "write");
  if (!opened.ok()) return opened.status();
  File file = *std::move(opened);
  const bool written = std::fwrite(bytes.data(), 1, bytes.size(), file.get()) == bytes.size();
  // fclose flushes: a full disk may show only there.
  const bool closed = std::fclose(file.release()) == 0;
  if (!written || !closed) {
    return absl::DataLossError(absl::StrCat("writing ", path, " failed part way: ", std::strerror(errno)));
  }
  return absl::OkStatus();
}

absl::Status WriteFileAtomically(const std::string& path, std::string_view bytes, bool replace) {
  const std::filesystem::path target(path);
  std::error_code ec;
  if (std::filesystem::is_directory(target, ec)) {
    return absl::FailedPreconditionError(absl::StrCat(path, " is a directory, not a file"));
  }
  const std::filesystem::path folder = target.has_parent_path() ? target.parent_path() : ".";
  std::string temp = (folder / absl::StrCat(".", target.filename().string(), ".XXXXXX")).string();
  const int fd = mkstemp(temp.data());
  if (fd < 0) {
    const int error = errno;
    const std::string message = absl::StrCat("cannot write ", path, ": ", std::strerror(error));
    if (error == ENOENT || error == ENOTDIR) return absl::NotFoundError(message);
    if (error == EACCES || error == EPERM || error == EROFS) return absl::PermissionDeniedError(message);
    return absl::FailedPreconditionError(message);
  }
  bool written = true;
  for (size_t done = 0; written && done < bytes.size();) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    written = n > 0;
    if (written) done += static_cast<size_t>(n);
  }
  const int error = errno;
  written = written && ::fsync(fd) == 0;
  written = ::close(fd) == 0 && written;
  if (!written) {
    ::unlink(temp.c_str());
    return absl::DataLossError(absl::StrCat("writing ", path, " failed part way: ", std::strerror(error)));
  }
  // link() refuses a name that is taken, where rename() would replace it.
  const bool placed = replace ? ::rename(temp.c_str(), path.c_str()) == 0 : ::link(temp.c_str(), path.c_str()) == 0;
  const int place_error = errno;
  if (!replace || !placed) ::unlink(temp.c_str());
  if (!placed) {
    if (place_error == EEXIST) return absl::AlreadyExistsError(absl::StrCat(path, " exists"));
    return absl::FailedPreconditionError(absl::StrCat("cannot write ", path, ": ", std::strerror(place_error)));
  }
  return absl::OkStatus();
}

}  // namespace ratslam
