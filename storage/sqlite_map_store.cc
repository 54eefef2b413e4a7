// The SQLite map store: opening, maps, loading, sessions and statistics. The writer,
// export and import, and the checks are in sqlite_map_writer.cc, sqlite_map_transfer.cc
// and sqlite_map_check.cc.
#include "storage/sqlite_map_store.h"

#include <algorithm>
#include <array>
#include <cstring>
#include <filesystem>
#include <system_error>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "core/adaptive_thresholds.h"
#include "storage/schema.h"
#include "storage/sql_map_rows.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store_internal.h"

namespace ratslam::storage {
namespace sqlite_internal {
namespace {

namespace fs = std::filesystem;

}  // namespace

// ---------------------------------------------------------------------------------------
// Opening

absl::StatusOr<std::unique_ptr<MapStore>> SqliteMapStore::Open(const std::string& path, const OpenOptions& options) {
  RATSLAM_RETURN_IF_ERROR(ValidateStoreOptions(options.store));
  const bool in_memory = path == ":memory:" || path.empty();
  if (!in_memory) {
    std::error_code ec;
    const bool exists = fs::exists(path, ec);
    if (!exists && (options.read_only || !options.create)) {
      return absl::NotFoundError(absl::StrCat("no map database at ", path));
    }
    if (exists && fs::is_directory(path, ec)) {
      return absl::FailedPreconditionError(absl::StrCat(path, " is a directory, not a map database"));
    }
  }
  RATSLAM_ASSIGN_OR_RETURN(Database db,
                           Database::Open(in_memory ? ":memory:" : path, {options.read_only, options.create}));
  sqlite3_busy_timeout(db.get(), static_cast<int>(options.store.busy_timeout_ms()));
  if (!options.read_only && db.read_only()) {
    return absl::FailedPreconditionError(absl::StrCat(
        path, " can only be read (file permissions or a read-only file system); open it read-only to inspect it"));
  }
  auto context = [&](const absl::Status& s) { return WithContext(s, path); };
  // Before anything that could write: refuse files that are not ours.
  RATSLAM_RETURN_IF_ERROR(context(db.Exec("PRAGMA foreign_keys = ON; PRAGMA trusted_schema = OFF")));
  RATSLAM_RETURN_IF_ERROR(context(PrepareSchema(db, options.read_only)));
  if (!options.read_only) {
    RATSLAM_RETURN_IF_ERROR(context(db.Exec("PRAGMA journal_mode = WAL")));
    RATSLAM_RETURN_IF_ERROR(context(db.Exec(options.store.synchronous() == StoreOptions::SYNCHRONOUS_FULL
                                                ? "PRAGMA synchronous = FULL"
                                                : "PRAGMA synchronous = NORMAL")));
    if (options.store.max_size_mib() > 0) {
      RATSLAM_ASSIGN_OR_RETURN(const int64_t page_size, db.QueryInt("PRAGMA page_size"));
      const int64_t pages = static_cast<int64_t>(options.store.max_size_mib()) * 1024 * 1024 / page_size;
      RATSLAM_ASSIGN_OR_RETURN(const int64_t set, db.QueryInt(absl::StrCat("PRAGMA max_page_count = ", pages)));
      if (set != pages) {
        return absl::FailedPreconditionError(
            absl::StrCat(path, " is already larger than max_size_mib = ", options.store.max_size_mib()));
      }
    }
  }
  RATSLAM_RETURN_IF_ERROR(context(db.Exec(absl::StrCat("PRAGMA cache_size = -", options.store.cache_size_kib()))));
  return std::unique_ptr<MapStore>(new SqliteMapStore(in_memory ? ":memory:" : path, options, std::move(db)));
}

absl::Status SqliteMapStore::RequireWritable() const {
  if (options_.read_only) {
    return absl::FailedPreconditionError(absl::StrCat(path_, " was opened read-only"));
  }
  return absl::OkStatus();
}

absl::StatusOr<int64_t> SqliteMapStore::MapId(absl::string_view name) {
  std::optional<int64_t> id;
  RATSLAM_RETURN_IF_ERROR(db_.ForEachRow("SELECT id FROM maps WHERE name = ?1", {sql::Text{name}},
                                         [&](const sql::Row& row) {
                                           id = row.Int(0);
                                           return absl::OkStatus();
                                         })
                              .status());
  if (!id) return absl::NotFoundError(absl::StrCat("no map named '", name, "' in ", path_));
  return *id;
}

// ---------------------------------------------------------------------------------------
// Maps

absl::StatusOr<MapInfo> SqliteMapStore::ReadMapInfo(Statement& stmt) const {
  MapInfo info;
  info.name = stmt.Text(0);
  info.created_at = stmt.Text(1);
  info.updated_at = stmt.Text(2);
  const auto blob = stmt.Blob(3);
  if (!info.options.ParseFromArray(blob.data(), static_cast<int>(blob.size()))) {
    return absl::DataLossError(absl::StrCat("map '", info.name, "' in ", path_, ": its options do not parse"));
  }
  return info;
}

absl::StatusOr<MapInfo> SqliteMapStore::CreateMap(absl::string_view name, const RatSlamOptions& options) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  RATSLAM_RETURN_IF_ERROR(ValidateMapName(name));
  RATSLAM_RETURN_IF_ERROR(ValidateOptions(options));
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  if (const absl::StatusOr<int64_t> existing = MapId(name); existing.ok()) {
    return absl::AlreadyExistsError(absl::StrCat("a map named '", name, "' already exists"));
  } else if (!absl::IsNotFound(existing.status())) {
    return existing.status();
  }
  RATSLAM_ASSIGN_OR_RETURN(
      Statement insert,
      db_.Prepare(absl::StrCat("INSERT INTO maps (name, created_at, updated_at, options) VALUES (?1, ", kNow, ", ",
                               kNow, ", ?2) RETURNING name, created_at, updated_at, options")));
  const std::string blob = options.SerializeAsString();
  insert.Bind(1, name).BindBlob(2, absl::string_view(blob));
  RATSLAM_ASSIGN_OR_RETURN(const bool row, insert.Step());
  if (!row) return absl::InternalError("INSERT ... RETURNING returned no row");
  RATSLAM_ASSIGN_OR_RETURN(MapInfo info, ReadMapInfo(insert));
  insert.Reset();
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return info;
}

absl::StatusOr<std::vector<MapInfo>> SqliteMapStore::ListMaps() {
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                           db_.Prepare("SELECT name, created_at, updated_at, options FROM maps ORDER BY name"));
  std::vector<MapInfo> maps;
  for (;;) {
    RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) break;
    RATSLAM_ASSIGN_OR_RETURN(MapInfo info, ReadMapInfo(stmt));
    maps.push_back(std::move(info));
  }
  return maps;
}

absl::StatusOr<MapInfo> SqliteMapStore::GetMap(absl::string_view name) {
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                           db_.Prepare("SELECT name, created_at, updated_at, options FROM maps WHERE name = ?1"));
  stmt.Bind(1, name);
  RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
  if (!row) return absl::NotFoundError(absl::StrCat("no map named '", name, "' in ", path_));
  return ReadMapInfo(stmt);
}

absl::Status SqliteMapStore::DeleteRowsLocked(int64_t map_id) {
  // Children before parents, so that every foreign key holds after each statement.
  for (const char* table : {"places", "links", "experiences", "templates", "agent_states", "sessions", "maps"}) {
    RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                             db_.Prepare(absl::StrCat("DELETE FROM ", table, " WHERE ",
                                                      std::string_view(table) == "maps" ? "id" : "map_id", " = ?1")));
    stmt.Bind(1, map_id);
    RATSLAM_RETURN_IF_ERROR(stmt.Run());
  }
  return absl::OkStatus();
}

absl::Status SqliteMapStore::DeleteMap(absl::string_view name) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(name));
  if (writers_.contains(map_id)) {
    return absl::FailedPreconditionError(
        absl::StrCat("map '", name, "' is open for mapping; close its sessions first"));
  }
  RATSLAM_RETURN_IF_ERROR(DeleteRowsLocked(map_id));
  return txn.Commit();
}

absl::StatusOr<std::unique_ptr<Map>> SqliteMapStore::LoadMap(absl::string_view name) {
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_, Transaction::Kind::kRead));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(name));
  absl::StatusOr<std::unique_ptr<Map>> map = sql::LoadMapRows(db_, map_id, name);
  if (!map.ok()) return WithContext(map.status(), absl::StrCat("loading map '", name, "' from ", path_));
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return map;
}

// ---------------------------------------------------------------------------------------
// Writing

absl::StatusOr<std::unique_ptr<MapWriter>> SqliteMapStore::OpenWriter(absl::string_view name, const Map& map) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_, Transaction::Kind::kRead));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(name));
  if (writers_.contains(map_id)) {
    return absl::FailedPreconditionError(absl::StrCat("map '", name, "' already has a writer"));
  }
  RATSLAM_RETURN_IF_ERROR(sql::CheckRowCounts(db_, map_id, name, map));
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  writers_.insert(map_id);
  return std::unique_ptr<MapWriter>(new SqliteMapWriter(this, map_id, map));
}

void SqliteMapStore::ReleaseWriter(int64_t map_id) {
  MutexLock lock(&mu_);
  writers_.erase(map_id);
}

absl::Status SqliteMapStore::SaveAgentStateLocked(int64_t map_id, uint32_t session_id, const v1::AgentState& state) {
  return sql::SaveAgentState(db_, map_id, session_id, state, state_buffer_);
}

// ---------------------------------------------------------------------------------------
// Sessions

absl::StatusOr<OpenedSession> SqliteMapStore::OpenSession(absl::string_view map, absl::string_view client_name,
                                                          SessionMode mode, bool resume, bool write_access) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  if (client_name.size() > 256) return FieldError("client_name", "client_name is longer than 256 bytes");
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(map));
  OpenedSession opened;
  if (resume) {
    RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                             db_.Prepare("SELECT s.id, a.state FROM sessions s JOIN agent_states a ON "
                                         "a.map_id = s.map_id AND a.session_id = s.id WHERE s.map_id = ?1 AND "
                                         "s.client_name = ?2 AND s.mode = ?3 AND s.write_access = ?4 "
                                         "ORDER BY s.id DESC LIMIT 1"));
    stmt.Bind(1, map_id).Bind(2, client_name).Bind(3, static_cast<int64_t>(mode)).Bind(4, int64_t{write_access});
    RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (row) {
      RATSLAM_ASSIGN_OR_RETURN(opened.session.resumed_from, StoredId(stmt.Int(0), "sessions.id"));
      const auto blob = stmt.Blob(1);
      v1::AgentState state;
      if (!state.ParseFromArray(blob.data(), static_cast<int>(blob.size()))) {
        return absl::DataLossError(
            absl::StrCat("the saved agent state of session ", stmt.Int(0), " of map '", map, "' does not parse"));
      }
      opened.resume_state = std::move(state);
    }
  }
  RATSLAM_ASSIGN_OR_RETURN(
      Statement insert,
      db_.Prepare(absl::StrCat("INSERT INTO sessions (map_id, id, client_name, mode, started_at, resumed_from, "
                               "write_access) VALUES (?1, (SELECT coalesce(max(id), 0) + 1 FROM sessions WHERE "
                               "map_id = ?1), ?2, ?3, ",
                               kNow, ", ?4, ?5) RETURNING id, started_at")));
  insert.Bind(1, map_id)
      .Bind(2, client_name)
      .Bind(3, static_cast<int64_t>(mode))
      .Bind(4, opened.session.resumed_from)
      .Bind(5, int64_t{write_access});
  RATSLAM_ASSIGN_OR_RETURN(const bool row, insert.Step());
  if (!row) return absl::InternalError("INSERT ... RETURNING returned no row");
  opened.session.id = static_cast<uint32_t>(insert.Int(0));
  opened.session.started_at = insert.Text(1);
  insert.Reset();
  opened.session.client_name = std::string(client_name);
  opened.session.mode = mode;
  opened.session.write_access = write_access;
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return opened;
}

absl::Status SqliteMapStore::CloseSession(absl::string_view map, uint32_t session_id, const v1::AgentState* final_state,
                                          bool cleanly) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(map));
  RATSLAM_ASSIGN_OR_RETURN(
      Statement close,
      db_.Prepare(absl::StrCat("UPDATE sessions SET ended_at = ", kNow,
                               ", closed_cleanly = ?3 WHERE map_id = ?1 AND id = ?2 AND ended_at IS NULL")));
  close.Bind(1, map_id).Bind(2, static_cast<int64_t>(session_id)).Bind(3, int64_t{cleanly ? 1 : 0});
  RATSLAM_RETURN_IF_ERROR(close.Run());
  if (db_.changes() != 1) {
    RATSLAM_ASSIGN_OR_RETURN(
        const int64_t exists,
        db_.QueryInt(absl::StrCat("SELECT count(*) FROM sessions WHERE map_id = ", map_id, " AND id = ", session_id)));
    if (exists == 0) return absl::NotFoundError(absl::StrCat("no session ", session_id, " on map '", map, "'"));
    return absl::FailedPreconditionError(absl::StrCat("session ", session_id, " of map '", map, "' is already closed"));
  }
  if (final_state != nullptr) RATSLAM_RETURN_IF_ERROR(SaveAgentStateLocked(map_id, session_id, *final_state));
  return txn.Commit();
}

absl::StatusOr<std::vector<SessionInfo>> SqliteMapStore::ListSessions(absl::string_view map) {
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(map));
  RATSLAM_ASSIGN_OR_RETURN(
      Statement stmt,
      db_.Prepare(
          "SELECT s.id, s.client_name, s.mode, s.started_at, s.ended_at, s.closed_cleanly, s.frames, "
          "s.resumed_from, a.session_id IS NOT NULL, s.write_access FROM sessions s LEFT JOIN agent_states a ON "
          "a.map_id = s.map_id AND a.session_id = s.id WHERE s.map_id = ?1 ORDER BY s.id"));
  stmt.Bind(1, map_id);
  std::vector<SessionInfo> sessions;
  for (;;) {
    RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) break;
    SessionInfo& s = sessions.emplace_back();
    RATSLAM_ASSIGN_OR_RETURN(s.id, StoredId(stmt.Int(0), "sessions.id"));
    s.client_name = stmt.Text(1);
    s.mode = SessionModeFromInt(stmt.Int(2));
    s.started_at = stmt.Text(3);
    if (!stmt.IsNull(4)) s.ended_at = stmt.Text(4);
    s.closed_cleanly = stmt.Int(5) != 0;
    s.frames = static_cast<uint64_t>(stmt.Int(6));
    if (!stmt.IsNull(7)) {
      RATSLAM_ASSIGN_OR_RETURN(s.resumed_from, StoredId(stmt.Int(7), "sessions.resumed_from"));
    }
    s.has_agent_state = stmt.Int(8) != 0;
    s.write_access = stmt.Int(9) != 0;
  }
  return sessions;
}

absl::StatusOr<int> SqliteMapStore::EndAbandonedSessions() {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  MutexLock lock(&mu_);
  RATSLAM_RETURN_IF_ERROR(
      db_.Exec(absl::StrCat("UPDATE sessions SET ended_at = ", kNow, ", closed_cleanly = 0 WHERE ended_at IS NULL")));
  return db_.changes();
}

// ---------------------------------------------------------------------------------------
// Statistics

absl::StatusOr<MapStats> SqliteMapStore::GetStats(absl::string_view map) {
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_, Transaction::Kind::kRead));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(map));
  // A table's pages, its indexes' included.
  auto table_bytes = [&](absl::string_view table) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return db_.SelectInt(
        "SELECT coalesce(sum(d.pgsize), 0) FROM dbstat AS d JOIN sqlite_schema AS s ON s.name = "
        "d.name WHERE s.tbl_name = ?1 AND d.aggregate = 1",
        {sql::Text{table}});
  };
  RATSLAM_ASSIGN_OR_RETURN(MapStats stats, sql::ReadMapStats(db_, map_id, map, table_bytes));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t page_count, db_.QueryInt("PRAGMA page_count"));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t page_size, db_.QueryInt("PRAGMA page_size"));
  stats.database_bytes = static_cast<uint64_t>(page_count * page_size);
  if (path_ != ":memory:") {
    std::error_code ec;
    const auto wal = fs::file_size(path_ + "-wal", ec);
    if (!ec) stats.database_bytes += wal;
  }
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return stats;
}
}  // namespace sqlite_internal

absl::StatusOr<std::unique_ptr<MapStore>> OpenSqliteMapStore(const std::string& path, const OpenOptions& options) {
  return sqlite_internal::SqliteMapStore::Open(path, options);
}

}  // namespace ratslam::storage
