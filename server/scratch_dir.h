// The server's own folder for the files it makes while it serves (uploads to import,
// exports on their way out): beside the database, mode 0700, emptied at start. Files are
// created with O_EXCL under names nobody can guess, so that no other user of the machine
// can plant a link there or read a map passing through.
#ifndef RATSLAM_SERVER_SCRATCH_DIR_H_
#define RATSLAM_SERVER_SCRATCH_DIR_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace ratslam::server {

class ScratchDir {
 public:
  // `<db>.tmp/` for a database file, or a new folder in the system's temp folder for an
  // in-memory database. Creates it, or takes the existing one when it is a real folder
  // (not a link) of this user, closed to others, and removes what a killed run left there.
  static absl::StatusOr<ScratchDir> Prepare(const std::string& db_path);

  const std::string& path() const { return path_; }

  // A new file (mode 0600) named `prefix` plus a random part, holding `data`; its path.
  // ResourceExhausted when the disk is full (and nothing is left behind).
  absl::StatusOr<std::string> WriteNewFile(absl::string_view prefix, absl::string_view data) const;
  // A new empty folder (mode 0700) named `prefix` plus a random part; its path.
  absl::StatusOr<std::string> CreateFolder(absl::string_view prefix) const;

 private:
  explicit ScratchDir(std::string path) : path_(std::move(path)) {}
  std::string path_;
};

// Removes a database file made in a scratch folder, with its journal files.
void RemoveDatabaseFiles(const std::string& path);

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_SCRATCH_DIR_H_
