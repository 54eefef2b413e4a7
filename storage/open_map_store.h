// Opening the map store a server or tool is told to use, whichever database holds it: the
// one entry point that knows every backend (storage/sqlite_map_store.h,
// storage/postgres_map_store.h), and the options every backend is opened with.
#ifndef RATSLAM_STORAGE_OPEN_MAP_STORE_H_
#define RATSLAM_STORAGE_OPEN_MAP_STORE_H_

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "ratslam/v1/store.pb.h"
#include "storage/map_store.h"

namespace ratslam::storage {

using ::ratslam::v1::StoreOptions;

// InvalidArgument naming the key when `options` are out of range (the PostgreSQL ones
// included, when set).
absl::Status ValidateStoreOptions(const StoreOptions& options);

struct OpenOptions {
  StoreOptions store;
  // Opens for reading only: every method that writes fails with FailedPrecondition, and
  // the database is never modified (not even migrated).
  bool read_only = false;
  // Creates a SQLite file when it does not exist (never with read_only).
  bool create = true;
};

// True for a location that names a PostgreSQL database rather than a SQLite file
// (postgresql:// or postgres://).
bool IsPostgresUri(const std::string& location);

// A PostgreSQL URI (or key=value connection string) with any password replaced by "***",
// for logs and messages.
std::string RedactUri(absl::string_view uri);

// PostgreSQL when `options.store.postgresql` is set (its URI) or `location` is a
// PostgreSQL URI (which then wins), the SQLite file at `location` otherwise. The errors
// are the backend's (OpenSqliteMapStore, OpenPostgresMapStore); Unimplemented for
// PostgreSQL in a build without it (RATSLAM_WITH_POSTGRESQL=OFF).
absl::StatusOr<std::unique_ptr<MapStore>> OpenMapStore(const std::string& location, const OpenOptions& options);

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_OPEN_MAP_STORE_H_
