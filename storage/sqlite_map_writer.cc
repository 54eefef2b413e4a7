// The SQLite store's writer: each commit writes what a map gained since the last one, in
// one transaction; a checkpoint adds the poses that moved and the sessions' agent states.
#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "storage/map_delta.h"
#include "storage/sql_map_rows.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store_internal.h"

namespace ratslam::storage::sqlite_internal {

SqliteMapWriter::SqliteMapWriter(SqliteMapStore* store, int64_t map_id, const Map& map)
    : store_(store), map_id_(map_id), delta_(map) {}

SqliteMapWriter::~SqliteMapWriter() { store_->ReleaseWriter(map_id_); }

void SqliteMapWriter::Record(uint32_t session_id, uint64_t frame, const FrameResult& result) {
  delta_.Record(session_id, frame, result);
}

absl::Status SqliteMapWriter::Commit(const Map& map) { return Write(map, {}, false); }

absl::Status SqliteMapWriter::Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) {
  return Write(map, sessions, true);
}

absl::Status SqliteMapWriter::SaveStates(const Map& map, std::span<const SessionCheckpoint> sessions) {
  return Write(map, sessions, false);
}

absl::Status SqliteMapWriter::Write(const Map& map, std::span<const SessionCheckpoint> sessions, bool poses) {
  RATSLAM_RETURN_IF_ERROR(delta_.Plan(map, poses));
  if (!delta_.changes_map() && sessions.empty()) return absl::OkStatus();
  MutexLock lock(&store_->mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(store_->db_));
  RATSLAM_RETURN_IF_ERROR(sql::WriteMapRows(store_->db_, map_id_, delta_, map, sessions, store_->state_buffer_));
  RATSLAM_RETURN_IF_ERROR(store_->db_.Flush());
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  delta_.Written(map);  // only now does the database hold it
  return absl::OkStatus();
}

}  // namespace ratslam::storage::sqlite_internal
