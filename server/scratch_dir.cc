#include "server/scratch_dir.h"

#include <fcntl.h>
#include <sys/file.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <system_error>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"

namespace ratslam::server {
namespace {

namespace fs = std::filesystem;

absl::Status Errno(absl::string_view what, const std::string& path) {
  return absl::FailedPreconditionError(absl::StrCat(what, " ", path, ": ", std::strerror(errno)));
}

}  // namespace

// The scratch folder's descriptor and its flock. Once this server holds the folder
// (`owned`), the folder goes with the lock: empty by then, so rmdir is enough, and it
// happens while the lock is still held (see Prepare's check).
struct ScratchDir::Lock {
  Lock(int descriptor, std::string folder) : fd(descriptor), path(std::move(folder)) {}
  Lock(const Lock&) = delete;
  Lock& operator=(const Lock&) = delete;
  ~Lock() {
    if (owned) rmdir(path.c_str());
    if (fd >= 0) close(fd);
  }
  const int fd;
  const std::string path;
  bool owned = false;
};

absl::StatusOr<ScratchDir> ScratchDir::Prepare(const std::string& db_path) {
  std::string path;
  if (db_path == ":memory:" || db_path.empty()) {
    std::string pattern = (fs::temp_directory_path() / "ratslam-server-XXXXXX").string();
    if (mkdtemp(pattern.data()) == nullptr) return Errno("cannot create the scratch folder", pattern);
    auto temporary = std::make_shared<Lock>(-1, pattern);  // nobody else can know its name: no flock
    temporary->owned = true;
    return ScratchDir(pattern, std::move(temporary));
  }
  path = db_path + ".tmp";
  std::shared_ptr<const Lock> lock;
  // A server that stops removes its (empty) folder while it holds the lock, so a folder
  // opened before that and locked after is not the one at the path any more: again.
  for (int attempt = 0; lock == nullptr; ++attempt) {
    if (mkdir(path.c_str(), 0700) != 0 && errno != EEXIST) return Errno("cannot create the scratch folder", path);
    struct stat st {};
    if (lstat(path.c_str(), &st) != 0) return Errno("cannot inspect the scratch folder", path);
    if (!S_ISDIR(st.st_mode) || st.st_uid != geteuid()) {
      return absl::FailedPreconditionError(
          absl::StrCat(path, " must be a folder of the server's user (not a link); remove it and start again"));
    }
    if ((st.st_mode & 077) != 0 && chmod(path.c_str(), 0700) != 0) return Errno("cannot close", path);
    const int fd = open(path.c_str(), O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
    if (fd < 0) return Errno("cannot open the scratch folder", path);
    auto held = std::make_shared<Lock>(fd, path);
    if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
      if (errno != EWOULDBLOCK) return Errno("cannot lock the scratch folder", path);
      return absl::FailedPreconditionError(absl::StrCat(
          "another ratslam-server serves ", db_path, " (it holds ", path,
          "): two servers on one database would end each other's sessions and remove each other's uploads. Give "
          "each server its own db; maps that several servers share live in PostgreSQL (docs/scale-out.md)"));
    }
    struct stat locked {}, now {};
    if (fstat(fd, &locked) == 0 && lstat(path.c_str(), &now) == 0 && locked.st_dev == now.st_dev &&
        locked.st_ino == now.st_ino) {
      held->owned = true;
      lock = std::move(held);
    } else if (attempt == 3) {
      return absl::FailedPreconditionError(absl::StrCat(path, " keeps being replaced while this server starts"));
    }
  }
  // What a killed server left: uploads and exports that never finished.
  std::error_code ec;
  std::vector<fs::path> left;
  for (const fs::directory_entry& entry : fs::directory_iterator(path, ec)) left.push_back(entry.path());
  if (ec) return absl::FailedPreconditionError(absl::StrCat("cannot list ", path, ": ", ec.message()));
  for (const fs::path& p : left) {
    fs::remove_all(p, ec);
    if (ec) return absl::FailedPreconditionError(absl::StrCat("cannot remove ", p.string(), ": ", ec.message()));
  }
  return ScratchDir(path, std::move(lock));
}

absl::StatusOr<ScratchFile> ScratchDir::CreateFile(absl::string_view prefix) const {
  std::string pattern = absl::StrCat(path_, "/", prefix, "XXXXXX");
  const int fd = mkstemp(pattern.data());  // O_CREAT | O_EXCL, mode 0600
  if (fd < 0) return Errno("cannot create a file in", path_);
  return ScratchFile(std::move(pattern), fd);
}

ScratchFile::ScratchFile(ScratchFile&& other) noexcept
    : path_(std::move(other.path_)), fd_(std::exchange(other.fd_, -1)) {
  other.path_.clear();
}

ScratchFile& ScratchFile::operator=(ScratchFile&& other) noexcept {
  if (this != &other) {
    Remove();
    path_ = std::move(other.path_);
    other.path_.clear();
    fd_ = std::exchange(other.fd_, -1);
  }
  return *this;
}

ScratchFile::~ScratchFile() { Remove(); }

void ScratchFile::Remove() {
  if (fd_ >= 0) close(fd_);
  fd_ = -1;
  if (!path_.empty()) RemoveDatabaseFiles(path_);
  path_.clear();
}

absl::Status ScratchFile::Append(absl::string_view data) {
  if (fd_ < 0) return absl::FailedPreconditionError("the file is closed");
  size_t written = 0;
  while (written < data.size()) {
    const ssize_t n = write(fd_, data.data() + written, data.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      return absl::ResourceExhaustedError(
          absl::StrCat("cannot write to the server's scratch folder: ", std::strerror(errno)));
    }
    written += static_cast<size_t>(n);
  }
  return absl::OkStatus();
}

absl::Status ScratchFile::Close() {
  if (fd_ < 0) return absl::OkStatus();
  const int rc = close(fd_);
  fd_ = -1;
  if (rc != 0) return absl::ResourceExhaustedError("cannot write to the server's scratch folder");
  return absl::OkStatus();
}

absl::StatusOr<std::string> ScratchDir::CreateFolder(absl::string_view prefix) const {
  std::string pattern = absl::StrCat(path_, "/", prefix, "XXXXXX");
  if (mkdtemp(pattern.data()) == nullptr) return Errno("cannot create a folder in", path_);
  return pattern;
}

void RemoveDatabaseFiles(const std::string& path) {
  std::error_code ec;
  for (const char* suffix : {"", "-wal", "-shm", "-journal", ".partial"}) fs::remove(path + suffix, ec);
}

}  // namespace ratslam::server
