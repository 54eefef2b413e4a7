// The MapStore on a PostgreSQL database (schema in storage/postgres_schema.cc), for maps
// shared by several server processes (docs/scale-out.md). The same concepts, contract and
// checks as the SQLite store, with two additions for sharing:
//   - a map's writer holds a lease on it in the database (an epoch that every commit
//     checks in its own transaction), so at most one process writes a map at a time, and
//     one that lost its lease (paused, cut off, slow) can never commit again;
//   - each process registers itself, and EndAbandonedSessions ends only the sessions of
//     processes whose registration expired.
// Export and import read and write the SQLite file format, so a map moves between the
// two stores.
//
// Thread safety: every method may be called from any thread; calls run on a pool of
// connections.
#ifndef RATSLAM_STORAGE_POSTGRES_MAP_STORE_H_
#define RATSLAM_STORAGE_POSTGRES_MAP_STORE_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "ratslam/v1/store.pb.h"
#include "storage/map_store.h"
#include "storage/open_map_store.h"

namespace ratslam::storage {

// InvalidArgument naming the key when `options` are out of range or the URI is missing
// (defined in storage/open_map_store.cc, with the other stores' checks).
absl::Status ValidatePostgresqlOptions(const v1::PostgresqlOptions& options);

// Connects to `options.uri` and creates or migrates the schema there (in one
// transaction, under an advisory lock, so processes starting together agree).
// Unavailable when the server cannot be reached; FailedPrecondition for a database of a
// newer schema. `name` identifies this process in the database (its leases and
// sessions); empty for a random one. With `read_only`, nothing is written: no migration,
// no registration, and every method that writes fails with FailedPrecondition.
// Unimplemented in a build without PostgreSQL (HavePostgresMapStore() false).
absl::StatusOr<std::unique_ptr<MapStore>> OpenPostgresMapStore(const v1::PostgresqlOptions& options,
                                                               const std::string& name = "", bool read_only = false);

// Whether this build has the store (RATSLAM_WITH_POSTGRESQL).
bool HavePostgresMapStore();

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_POSTGRES_MAP_STORE_H_
