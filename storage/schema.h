// The map database's schema: its identity (PRAGMA application_id), its version (PRAGMA
// user_version) and the ordered forward migrations that bring any older database to the
// current version.
#ifndef RATSLAM_STORAGE_SCHEMA_H_
#define RATSLAM_STORAGE_SCHEMA_H_

#include <cstdint>
#include <span>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "storage/sqlite.h"

namespace ratslam::storage {

// "RSLM" in ASCII: marks a SQLite file as a RatSLAM map database.
inline constexpr int32_t kApplicationId = 0x52534c4d;
inline constexpr int kSchemaVersion = 5;

// Migration i (0-based) takes a database from version i to version i + 1.
std::span<const absl::string_view> Migrations();

// Checks that `db` is a map database this build understands and brings it to
// kSchemaVersion in one transaction:
//   - an empty database (no tables, application_id 0) gets the whole schema;
//   - a database with another application_id, or with tables but no application_id, is
//     not ours: FailedPrecondition, untouched;
//   - a newer user_version than kSchemaVersion: FailedPrecondition, untouched;
//   - an older one is migrated, unless `read_only`, which gives FailedPrecondition.
// A failure leaves the file exactly as it was.
absl::Status PrepareSchema(Database& db, bool read_only);

// For a database this process did not write (an upload to import): InvalidArgument unless
// its schema (every table and index, as `sqlite_schema` holds it) is exactly the current
// one of a database PrepareSchema made, with no view or trigger, so that the queries run
// on it are ours and cost what its rows do. Reads the schema only; run it first.
absl::Status CheckSchemaIsExactlyOurs(const Database& db, absl::string_view schema = "main");

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_SCHEMA_H_
