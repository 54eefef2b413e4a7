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
inline constexpr int kSchemaVersion = 3;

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

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_SCHEMA_H_
