// The server's own folder for the files it makes while it serves (uploads to import,
// exports on their way out): beside the database, mode 0700, emptied at start. Files are
// created with O_EXCL under names nobody can guess, so that no other user of the machine
// can plant a link there or read a map passing through.
#ifndef RATSLAM_SERVER_SCRATCH_DIR_H_
#define RATSLAM_SERVER_SCRATCH_DIR_H_

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace ratslam::server {

// A file being written in a scratch folder: removed (with its journal files) when this
// goes, unless Release()d.
class ScratchFile {
 public:
  ScratchFile() = default;
  ScratchFile(std::string path, int fd) : path_(std::move(path)), fd_(fd) {}
  ScratchFile(ScratchFile&& other) noexcept;
  ScratchFile& operator=(ScratchFile&& other) noexcept;
  ~ScratchFile();

  const std::string& path() const { return path_; }
  // Appends `data`; ResourceExhausted when the disk is full.
  absl::Status Append(absl::string_view data);
  // Closes the descriptor (the file stays until this goes).
  absl::Status Close();

 private:
  void Remove();
  std::string path_;
  int fd_ = -1;
};

class ScratchDir {
 public:
  // `<db>.tmp/` for a database file, or a new folder in the system's temp folder for an
  // in-memory database. Creates it, or takes the existing one when it is a real folder
  // (not a link) of this user, closed to others, and removes what a killed run left there.
  // The folder is locked (flock) for as long as this or a copy lives: a second server given
  // the same database is refused with FailedPrecondition before it touches anything, where
  // it used to clear the first one's uploads and end its open sessions as abandoned.
  static absl::StatusOr<ScratchDir> Prepare(const std::string& db_path);

  const std::string& path() const { return path_; }

  // A new empty file (mode 0600, O_EXCL) named `prefix` plus a random part, open for
  // appending.
  absl::StatusOr<ScratchFile> CreateFile(absl::string_view prefix) const;
  // A new empty folder (mode 0700) named `prefix` plus a random part; its path.
  absl::StatusOr<std::string> CreateFolder(absl::string_view prefix) const;

 private:
  struct Lock;
  ScratchDir(std::string path, std::shared_ptr<const Lock> lock) : path_(std::move(path)), lock_(std::move(lock)) {}
  std::string path_;
  // The locked folder's descriptor, closed with the last copy (which removes the folder).
  std::shared_ptr<const Lock> lock_;
};

// Removes a database file made in a scratch folder, with its journal files.
void RemoveDatabaseFiles(const std::string& path);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_SCRATCH_DIR_H_
