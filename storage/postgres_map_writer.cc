// The PostgreSQL store's writer: the lease on a map (an epoch every commit checks in its own
// transaction) and the commits of what a map gained.
#include "storage/postgres_map_store_internal.h"

#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"
#include "storage/sql_map_rows.h"

namespace ratslam::storage::postgres_internal {

absl::StatusOr<std::unique_ptr<MapWriter>> PostgresMapStore::OpenWriter(absl::string_view name, const Map& map) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn, pg::Transaction::Begin(*conn));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(*conn, name));
  RATSLAM_RETURN_IF_ERROR(sql::CheckRowCounts(*conn, map_id, name, map));
  Params p;
  // Noted before the lease is taken, so that the renewer never lets go of it meanwhile.
  {
    MutexLock lock(&mu_);
    if (!writing_.insert(map_id).second) {
      return absl::FailedPreconditionError(absl::StrCat("map '", name, "' already has a writer in this process"));
    }
  }
  struct Unnote {
    PostgresMapStore* store;
    int64_t map_id;
    bool keep = false;
    ~Unnote() {
      if (keep) return;
      MutexLock lock(&store->mu_);
      store->writing_.erase(map_id);
    }
  } unnote{this, map_id};
  // Take the lease unless a live one is held, by another process or by this one.
  p.Clear();
  p.Int(map_id).Text(name_).Int(absl::ToInt64Milliseconds(lease_));
  RATSLAM_ASSIGN_OR_RETURN(
      Result taken, conn->Query("UPDATE maps SET writer_epoch = writer_epoch + 1, writer = $2, writer_expires_at = "
                                "now() + $3 * interval '1 millisecond' WHERE id = $1 AND (writer IS NULL OR "
                                "writer_expires_at <= now()) RETURNING writer_epoch",
                                p));
  if (taken.rows() == 0) {
    p.Clear();
    p.Int(map_id);
    RATSLAM_ASSIGN_OR_RETURN(
        Result holder,
        conn->Query("SELECT m.writer, to_char(m.writer_expires_at AT TIME ZONE 'UTC', "
                    "'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"'), r.address FROM maps m LEFT JOIN replicas r ON r.name = "
                    "m.writer AND r.expires_at > now() WHERE m.id = $1",
                    p));
    const bool known = holder.rows() == 1;
    // Unavailable, for a while: the lease either goes on being renewed, and then the
    // payload below says where the map is served, or it runs out (its writer died, or
    // withdrew and is letting go), and then a retry takes it over.
    absl::Status held = absl::UnavailableError(
        absl::StrCat("map '", name, "' already has a writer (", known && !holder.IsNull(0, 0) ? holder.Text(0, 0) : "?",
                     ", its lease runs to ", known && !holder.IsNull(0, 1) ? holder.Text(0, 1) : "?", "); try again"));
    // Another process's, serving it where it advertised: calls for the map go there.
    if (known && !holder.IsNull(0, 2) && holder.Text(0, 0) != name_) {
      held.SetPayload(kOwnerAddressPayload, absl::Cord(holder.Text(0, 2)));
    }
    return held;
  }
  const int64_t epoch = taken.Int(0, 0);
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  unnote.keep = true;
  return std::unique_ptr<MapWriter>(new PostgresMapWriter(this, std::string(name), map_id, epoch, map));
}

void PostgresMapStore::ReleaseWriter(int64_t map_id, int64_t epoch) {
  {
    MutexLock lock(&mu_);
    writing_.erase(map_id);
  }
  absl::StatusOr<Pool::Handle> conn = pool_.Acquire();
  if (!conn.ok()) return;  // the renewer lets go of it, or it passes by itself
  Params p;
  p.Int(map_id).Int(epoch);
  (void)(*conn)->Query("UPDATE maps SET writer = NULL, writer_expires_at = NULL WHERE id = $1 AND writer_epoch = $2",
                       p);
}

// ---------------------------------------------------------------------------------------
// Writing

PostgresMapWriter::~PostgresMapWriter() { store_->ReleaseWriter(map_id_, epoch_); }

namespace {

// The fencing check: the lease's epoch is still ours, and FOR SHARE keeps another process
// from taking the map (which updates this row) until the transaction ends. It travels with
// the commit's rows, which the server runs before this process could read an answer, so a
// lost lease has to stop them in the server: SQL has no RAISE, but casting a text that is
// no number fails the statement, and the server skips the rest of the commit, COMMIT
// included. The text, in the server's log, says what the check found: the epoch that
// superseded ours, or no row.
constexpr char kCheckEpoch[] =
    "SELECT CAST(coalesce((SELECT CASE WHEN writer_epoch = ?2 THEN writer_epoch::text ELSE 'lease lost to epoch ' || "
    "writer_epoch END FROM maps WHERE id = ?1 FOR SHARE), 'no such map') AS BIGINT)";

}  // namespace

absl::Status PostgresMapWriter::Write(const Map& map, std::span<const SessionCheckpoint> sessions, bool poses) {
  RATSLAM_RETURN_IF_ERROR(delta_.Plan(map, poses));
  if (!delta_.changes_map() && sessions.empty()) return absl::OkStatus();
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, store_->pool_.Acquire());
  // BEGIN, the check, the rows and COMMIT, sent together: one round trip and one flush
  // of the WAL for the commit.
  absl::Status queued = conn->Queue("BEGIN", {}, "BEGIN");
  if (queued.ok()) queued = conn->Queue(kCheckEpoch, {map_id_, epoch_}, "checking the lease");
  if (queued.ok()) queued = sql::WriteMapRows(*conn, map_id_, delta_, map, sessions, state_buffer_);
  if (queued.ok()) queued = conn->Queue("COMMIT", {}, "COMMIT");
  // Flushed even when queueing stopped part way, so that the connection takes statements
  // again; without its COMMIT the transaction is still open, and goes below.
  const absl::Status written = conn->Flush();
  if (queued.ok() && written.ok()) {
    delta_.Written(map);  // only now does the database hold it
    return absl::OkStatus();
  }
  if (conn->healthy() && conn->in_transaction()) (void)conn->Exec("ROLLBACK");
  absl::Status failed = queued.ok() ? written : queued;
  if (!conn->healthy()) return failed;
  // Nothing was written. Whether for a lost lease, or for another reason while the lease
  // was still ours, the epoch says, read again now that the commit's answers are in.
  std::optional<int64_t> epoch;
  if (!conn->ForEachRow("SELECT writer_epoch FROM maps WHERE id = ?1", {map_id_},
                        [&](const sql::Row& row) {
                          epoch = row.Int(0);
                          return absl::OkStatus();
                        })
           .ok()) {
    return failed;
  }
  if (!epoch) {
    return absl::NotFoundError(
        absl::StrCat("map '", name_, "' is no longer in the database; nothing of this commit was written"));
  }
  if (*epoch != epoch_) {
    return absl::AbortedError(absl::StrCat("this process lost its lease on map '", name_, "' to another writer (epoch ",
                                           *epoch, ", ours ", epoch_, "); nothing of this commit was written"));
  }
  return failed;
}

}  // namespace ratslam::storage::postgres_internal
