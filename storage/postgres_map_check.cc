// The PostgreSQL store's checks: the invariants of every map (the database keeps its
// foreign keys and pages itself).
#include "storage/postgres_map_store_internal.h"

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "storage/sql_map_rows.h"

namespace ratslam::storage::postgres_internal {

// ---------------------------------------------------------------------------------------
// Checks

absl::StatusOr<CheckReport> PostgresMapStore::Check() {
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn,
                           pg::Transaction::Begin(*conn, "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY"));
  // PostgreSQL enforces the foreign keys itself, and checks its pages with their checksums
  // (initdb --data-checksums) or amcheck: what is left are the map's own invariants.
  RATSLAM_ASSIGN_OR_RETURN(Result maps, conn->Query("SELECT id, name FROM maps ORDER BY name COLLATE \"C\""));
  CheckReport report;
  for (int i = 0; i < maps.rows(); ++i) sql::CheckMapRows(*conn, maps.Int(i, 0), maps.Text(i, 1), report);
  report.maps = maps.rows();
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return report;
}

}  // namespace ratslam::storage::postgres_internal
