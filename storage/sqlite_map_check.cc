// The SQLite store's checks (SQLite's own and every map's invariants) and maintenance.
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "storage/sql_map_rows.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store_internal.h"

namespace ratslam::storage::sqlite_internal {

// ---------------------------------------------------------------------------------------
// Checks and maintenance

absl::StatusOr<CheckReport> SqliteMapStore::Check() {
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_, Transaction::Kind::kRead));
  CheckReport report;
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement integrity, db_.Prepare("PRAGMA integrity_check"));
    for (;;) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, integrity.Step());
      if (!row) break;
      if (std::string line = integrity.Text(0); line != "ok") report.problems.push_back("integrity: " + line);
    }
  }
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement fk, db_.Prepare("PRAGMA foreign_key_check"));
    for (;;) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, fk.Step());
      if (!row) break;
      report.problems.push_back(
          absl::StrCat("foreign key: a row of ", fk.Text(0), " refers to a missing row of ", fk.Text(2)));
    }
  }
  std::vector<std::pair<int64_t, std::string>> maps;
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement list, db_.Prepare("SELECT id, name FROM maps ORDER BY name"));
    for (;;) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, list.Step());
      if (!row) break;
      maps.emplace_back(list.Int(0), list.Text(1));
    }
  }
  for (const auto& [id, name] : maps) {
    CheckReport one;
    sql::CheckMapRows(db_, id, name, one);
    report.problems.insert(report.problems.end(), one.problems.begin(), one.problems.end());
  }
  report.maps = static_cast<int>(maps.size());
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return report;
}

absl::Status SqliteMapStore::Vacuum() {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  MutexLock lock(&mu_);
  RATSLAM_RETURN_IF_ERROR(db_.Exec("VACUUM"));
  return db_.Exec("PRAGMA wal_checkpoint(TRUNCATE)");
}

}  // namespace ratslam::storage::sqlite_internal
