// The SQLite store's export (a standalone database of one map) and import (of such a
// file, untrusted: checked before the store is locked, and again as it is copied).
#include <algorithm>
#include <array>
#include <filesystem>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "common/status_macros.h"
#include "storage/schema.h"
#include "storage/sql_map_rows.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store_internal.h"

namespace ratslam::storage::sqlite_internal {
namespace {

namespace fs = std::filesystem;

// The columns of every per-map table after map_id, in the order a copy lists them.
// Copying a map to another database replaces map_id and keeps everything else.
struct TableColumns {
  const char* table;
  const char* columns;
  const char* order;
};
constexpr std::array<TableColumns, 6> kMapTables = {{
    {"sessions", "id, client_name, mode, started_at, ended_at, closed_cleanly, frames, resumed_from, write_access",
     "id"},
    {"templates", "id, width, height, mean, cells, pc_x, pc_y, pc_th, session_id, frame", "id"},
    {"experiences", "id, x, y, th, template_id, pc_x, pc_y, pc_th, session_id, frame, solved_x, solved_y, solved_th",
     "id"},
    {"links", "id, from_id, to_id, d, heading, facing, dt, kind", "id"},
    {"places", "id, cells, experience_id, run, distance, session_id, frame", "id"},
    {"agent_states", "session_id, saved_at, state", "session_id"},
}};

// Copies every row of map `from_id` in schema `from_schema` to map `to_id` in `to_schema`
// (both attached to `db`), inside the caller's transaction.
absl::Status CopyMapRows(Database& db, absl::string_view from_schema, int64_t from_id, absl::string_view to_schema,
                         int64_t to_id) {
  for (const TableColumns& t : kMapTables) {
    RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                             db.Prepare(absl::StrCat("INSERT INTO ", to_schema, ".", t.table, " (map_id, ", t.columns,
                                                     ") SELECT ?1, ", t.columns, " FROM ", from_schema, ".", t.table,
                                                     " WHERE map_id = ?2 ORDER BY ", t.order)));
    stmt.Bind(1, to_id).Bind(2, from_id);
    RATSLAM_RETURN_IF_ERROR(WithContext(stmt.Run(), absl::StrCat("copying ", t.table)));
  }
  return absl::OkStatus();
}

// Detaches a database when it goes out of scope (after its transaction has ended).
class Attachment {
 public:
  Attachment(Database& db, const char* schema) : db_(db), schema_(schema) {}
  ~Attachment() {
    if (attached_) db_.Exec(absl::StrCat("DETACH DATABASE ", schema_)).IgnoreError();
  }
  absl::Status Attach(const std::string& path) {
    RATSLAM_ASSIGN_OR_RETURN(Statement stmt, db_.Prepare(absl::StrCat("ATTACH DATABASE ?1 AS ", schema_)));
    stmt.Bind(1, absl::string_view(path));
    RATSLAM_RETURN_IF_ERROR(stmt.Run());
    attached_ = true;
    return absl::OkStatus();
  }

 private:
  Database& db_;
  const char* schema_;
  bool attached_ = false;
};

// The status for a step on an upload that `interrupt` may have stopped.
absl::Status Stopped(const ScopedInterrupt& interrupt, const absl::Status& status, const ImportOptions& options,
                     absl::string_view step) {
  if (interrupt.by_stop()) return absl::CancelledError("the import was cancelled; nothing was imported");
  if (interrupt.stopped()) {
    return absl::DeadlineExceededError(
        absl::StrCat(step, " took longer than ", absl::FormatDuration(options.timeout), "; nothing was imported"));
  }
  return status;
}

// What an import reads before it goes near the store: the file on a connection of its own,
// as SQLite advises for databases from elsewhere. The schema first (a view or trigger
// could make any later query endless), then the b-trees and the foreign keys.
absl::Status CheckUpload(const std::string& path, const ImportOptions& options) {
  absl::Status status = [&]() -> absl::Status {
    RATSLAM_ASSIGN_OR_RETURN(Database db, Database::Open(path, {.read_only = true, .create = false}));
    ScopedInterrupt interrupt(db, absl::Now() + options.timeout, options.cancelled);
    const absl::Status stop = absl::DeadlineExceededError("stopped");  // what Stopped rewords
    absl::Status s = [&]() -> absl::Status {
      RATSLAM_RETURN_IF_ERROR(PrepareSchema(db, /*read_only=*/true));
      RATSLAM_RETURN_IF_ERROR(CheckSchemaIsExactlyOurs(db));
      // ATTACH needs the store's text encoding.
      RATSLAM_ASSIGN_OR_RETURN(Statement encoding, db.Prepare("PRAGMA encoding"));
      RATSLAM_ASSIGN_OR_RETURN(const bool has_encoding, encoding.Step());
      if (!has_encoding || encoding.Text(0) != "UTF-8") {
        return absl::InvalidArgumentError("its text encoding is not UTF-8");
      }
      encoding.Reset();
      // One step of SQLite's (linear in the file's size, which the caller bounds).
      if (interrupt.Poll()) return stop;
      RATSLAM_ASSIGN_OR_RETURN(Statement integrity, db.Prepare("PRAGMA integrity_check(10)"));
      for (;;) {
        RATSLAM_ASSIGN_OR_RETURN(const bool row, integrity.Step());
        if (!row) break;
        if (std::string line = integrity.Text(0); line != "ok") {
          return absl::InvalidArgumentError(absl::StrCat("it fails SQLite's integrity check: ", line));
        }
      }
      if (interrupt.Poll()) return stop;
      RATSLAM_ASSIGN_OR_RETURN(Statement fk, db.Prepare("PRAGMA foreign_key_check"));
      RATSLAM_ASSIGN_OR_RETURN(const bool broken, fk.Step());
      if (broken) {
        return absl::InvalidArgumentError(
            absl::StrCat("a row of its table ", fk.Text(0), " refers to a missing row of ", fk.Text(2)));
      }
      return absl::OkStatus();
    }();
    return Stopped(interrupt, s, options, "checking the file");
  }();
  if (status.ok() || absl::IsCancelled(status) || absl::IsDeadlineExceeded(status)) return status;
  return absl::InvalidArgumentError(
      absl::StrCat("the file is not a map database this store can import: ", status.message()));
}

}  // namespace

absl::Status SqliteMapStore::ExportMap(absl::string_view map, const std::string& path) {
  if (path_ == ":memory:") return absl::FailedPreconditionError("an in-memory database cannot be exported");
  std::error_code ec;
  if (fs::exists(path, ec)) {
    return absl::AlreadyExistsError(absl::StrCat(path, " already exists; export never overwrites a file"));
  }
  RATSLAM_RETURN_IF_ERROR(GetMap(map).status());
  // The copy runs on a connection of the new file with this database attached, so that a
  // read-only store can export too. It is built under a temporary name and renamed when
  // complete: the file appears whole or not at all.
  const std::string partial = absl::StrCat(path, ".partial");
  fs::remove(partial, ec);
  absl::Status status = [&]() -> absl::Status {
    RATSLAM_ASSIGN_OR_RETURN(Database out, Database::Open(partial, {.read_only = false, .create = true}));
    RATSLAM_RETURN_IF_ERROR(out.Exec("PRAGMA foreign_keys = ON"));
    RATSLAM_RETURN_IF_ERROR(PrepareSchema(out, false));
    Attachment attachment(out, "source_db");
    RATSLAM_RETURN_IF_ERROR(attachment.Attach(path_));
    RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(out));
    RATSLAM_ASSIGN_OR_RETURN(Statement source_id, out.Prepare("SELECT id FROM source_db.maps WHERE name = ?1"));
    source_id.Bind(1, map);
    RATSLAM_ASSIGN_OR_RETURN(const bool found, source_id.Step());
    if (!found) return absl::NotFoundError(absl::StrCat("no map named '", map, "'"));
    const int64_t from_id = source_id.Int(0);
    source_id.Reset();
    RATSLAM_RETURN_IF_ERROR(out.Exec(absl::StrCat(
        "INSERT INTO main.maps (name, created_at, updated_at, options, adaptive_thresholds) "
        "SELECT name, created_at, updated_at, options, adaptive_thresholds FROM source_db.maps WHERE id = ",
        from_id)));
    RATSLAM_RETURN_IF_ERROR(CopyMapRows(out, "source_db", from_id, "main", out.last_insert_rowid()));
    return txn.Commit();
  }();
  return FinishExport(status, partial, path, map);
}

absl::StatusOr<MapInfo> SqliteMapStore::ImportMap(const std::string& path, const ImportOptions& options) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  RATSLAM_RETURN_IF_ERROR(CheckUpload(path, options));
  std::string source_name = options.source_map;
  absl::Status read = [&]() -> absl::Status {
    OpenOptions source_options;
    source_options.read_only = true;
    RATSLAM_ASSIGN_OR_RETURN(std::unique_ptr<MapStore> source, Open(path, source_options));
    RATSLAM_ASSIGN_OR_RETURN(std::vector<MapInfo> maps, source->ListMaps());
    if (source_name.empty()) {
      if (maps.size() != 1) {
        return absl::InvalidArgumentError(
            absl::StrCat("the file holds ", maps.size(), " maps; say which one to import"));
      }
      source_name = maps[0].name;
    }
    const auto it = std::find_if(maps.begin(), maps.end(), [&](const MapInfo& m) { return m.name == source_name; });
    if (it == maps.end()) return absl::NotFoundError(absl::StrCat("no map named '", source_name, "' in the file"));
    // Before anything costs what the options say (an agent state's pose cells, say).
    if (options.check_options) {
      if (absl::Status s = options.check_options(it->options); !s.ok()) {
        return absl::Status(s.code(), absl::StrCat("map '", source_name, "' of the file: ", s.message()));
      }
    }
    return absl::OkStatus();
  }();
  if (!read.ok()) {
    // Whatever the file does wrong is the sender's: only its own verdicts keep their codes.
    if (absl::IsNotFound(read) || absl::IsResourceExhausted(read) || absl::IsInvalidArgument(read)) return read;
    return absl::InvalidArgumentError(absl::StrCat("the file does not read as a map database: ", read.message()));
  }
  const std::string target = options.as_name.empty() ? source_name : options.as_name;
  if (absl::Status s = ValidateMapName(target); !s.ok()) {
    // A name from the file is no field of the request: its message alone.
    if (options.as_name.empty()) return absl::InvalidArgumentError(absl::StrCat("the file's map: ", s.message()));
    return s;
  }

  MutexLock lock(&mu_);
  Attachment attachment(db_, "import_db");
  if (absl::Status s = attachment.Attach(path); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("attaching the file: ", s.message()));
  }
  // The file may have changed since it was checked; its schema is checked again as attached.
  RATSLAM_RETURN_IF_ERROR(WithContext(CheckSchemaIsExactlyOurs(db_, "import_db"), "the file"));
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  // Declared after the transaction, so that its rollback is never interrupted.
  ScopedInterrupt interrupt(db_, absl::Now() + options.timeout, options.cancelled);
  absl::StatusOr<MapInfo> imported = [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) -> absl::StatusOr<MapInfo> {
    // Absent is NotFound; any other failure to look is the store's, not "absent".
    const absl::StatusOr<int64_t> existing = MapId(target);
    if (!existing.ok() && !absl::IsNotFound(existing.status())) return existing.status();
    if (existing.ok()) {
      if (!options.replace) return ImportNameTaken(target);
      if (writers_.contains(*existing)) {
        return absl::FailedPreconditionError(absl::StrCat("map '", target, "' is open for mapping"));
      }
      RATSLAM_RETURN_IF_ERROR(DeleteRowsLocked(*existing));
    }
    RATSLAM_ASSIGN_OR_RETURN(Statement source_id, db_.Prepare("SELECT id FROM import_db.maps WHERE name = ?1"));
    source_id.Bind(1, absl::string_view(source_name));
    RATSLAM_ASSIGN_OR_RETURN(const bool found, source_id.Step());
    if (!found) return absl::NotFoundError(absl::StrCat("no map named '", source_name, "' in the file"));
    const int64_t from_id = source_id.Int(0);
    source_id.Reset();
    RATSLAM_ASSIGN_OR_RETURN(Statement insert,
                             db_.Prepare("INSERT INTO main.maps (name, created_at, updated_at, options, "
                                         "adaptive_thresholds) SELECT ?1, created_at, updated_at, options, "
                                         "adaptive_thresholds FROM import_db.maps WHERE id = ?2"));
    insert.Bind(1, absl::string_view(target)).Bind(2, from_id);
    RATSLAM_RETURN_IF_ERROR(insert.Run());
    const int64_t to_id = db_.last_insert_rowid();
    RATSLAM_RETURN_IF_ERROR(CopyMapRows(db_, "import_db", from_id, "main", to_id));
    // Its sessions run nowhere here.
    RATSLAM_RETURN_IF_ERROR(db_.Exec(absl::StrCat("UPDATE sessions SET ended_at = ", kNow,
                                                  ", closed_cleanly = 0 WHERE ended_at IS NULL AND map_id = ", to_id)));
    // Nothing that `ratslam-map check` would refuse gets in.
    CheckReport report;
    sql::CheckMapRows(db_, to_id, target, report);
    if (!report.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("map '", source_name, "' of the file does not pass the checks: ", report.problems.front(),
                       report.problems.size() > 1 ? absl::StrCat(" (and ", report.problems.size() - 1, " more)") : ""));
    }
    RATSLAM_ASSIGN_OR_RETURN(Statement info, db_.Prepare("SELECT name, created_at, updated_at, options FROM maps "
                                                         "WHERE id = ?1"));
    info.Bind(1, to_id);
    RATSLAM_ASSIGN_OR_RETURN(const bool row, info.Step());
    if (!row) return absl::InternalError("the imported map vanished");
    RATSLAM_ASSIGN_OR_RETURN(MapInfo result, ReadMapInfo(info));
    info.Reset();
    return result;
  }();
  if (!imported.ok()) return Stopped(interrupt, imported.status(), options, "copying the map");
  RATSLAM_RETURN_IF_ERROR(Stopped(interrupt, txn.Commit(), options, "copying the map"));
  return imported;
}

}  // namespace ratslam::storage::sqlite_internal
