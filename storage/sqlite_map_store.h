// The MapStore on one SQLite database file (schema in storage/schema.cc). Many maps per
// file, each by its unique name.
#ifndef RATSLAM_STORAGE_SQLITE_MAP_STORE_H_
#define RATSLAM_STORAGE_SQLITE_MAP_STORE_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "storage/map_store.h"
#include "storage/open_map_store.h"

namespace ratslam::storage {

// Opens `path` (":memory:" for a private in-memory database), creating the schema in a new
// file and migrating an older one. Errors name the path:
//   NotFound when the file is missing and `create` is false;
//   FailedPrecondition for a file that is not a map database, is from a newer schema, or
//     is read-only on disk when writing was asked for;
//   DataLoss for a corrupt file or one that is not SQLite at all.
// No failure modifies the file.
//
// Thread safety: every method may be called from any thread; calls are serialised on the
// one connection.
absl::StatusOr<std::unique_ptr<MapStore>> OpenSqliteMapStore(const std::string& path, const OpenOptions& options);

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_SQLITE_MAP_STORE_H_
