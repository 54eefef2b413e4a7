#include "storage/sqlite_map_store.h"

#include <algorithm>
#include <array>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <system_error>
#include <utility>

#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/strings/ascii.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/adaptive_thresholds.h"
#include "core/status_macros.h"
#include "storage/schema.h"
#include "storage/sqlite.h"

namespace ratslam::storage {
namespace {

namespace fs = std::filesystem;

constexpr char kNow[] = "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')";

// The columns of every per-map table after map_id, in the order a copy lists them.
// Copying a map to another database replaces map_id and keeps everything else.
struct TableColumns {
  const char* table;
  const char* columns;
  const char* order;
};
constexpr std::array<TableColumns, 5> kMapTables = {{
    {"sessions", "id, client_name, mode, started_at, ended_at, closed_cleanly, frames, resumed_from, write_access",
     "id"},
    {"templates", "id, width, height, mean, cells, pc_x, pc_y, pc_th, session_id, frame", "id"},
    {"experiences", "id, x, y, th, template_id, pc_x, pc_y, pc_th, session_id, frame, solved_x, solved_y, solved_th",
     "id"},
    {"links", "id, from_id, to_id, d, heading, facing, dt, kind", "id"},
    {"agent_states", "session_id, saved_at, state", "session_id"},
}};

absl::Status WithContext(const absl::Status& status, absl::string_view context) {
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(context, ": ", status.message()));
}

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

bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof(double)) == 0; }

SessionMode ModeFromInt(int64_t value) {
  return value == static_cast<int64_t>(SessionMode::kLocalization) ? SessionMode::kLocalization
                                                                     : SessionMode::kMapping;
}

class SqliteMapStore;

class SqliteMapWriter final : public MapWriter {
 public:
  SqliteMapWriter(SqliteMapStore* store, int64_t map_id, const Map& map);
  ~SqliteMapWriter() override;

  void Record(uint32_t session_id, uint64_t frame, const FrameResult& result) override;
  absl::Status Commit(const Map& map) override;
  absl::Status Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) override;

 private:
  friend class SqliteMapStore;
  struct Provenance {
    uint32_t session_id;
    uint64_t frame;
  };

  SqliteMapStore* store_;
  int64_t map_id_;
  // What the database holds: counts, and every experience's pose as last written.
  uint32_t templates_ = 0;
  uint32_t experiences_ = 0;
  uint32_t links_ = 0;
  std::vector<std::array<double, 3>> poses_;
  std::vector<std::array<double, 3>> solved_;  // the solved poses as written
  absl::flat_hash_map<uint32_t, Provenance> template_from_;
  absl::flat_hash_map<uint32_t, Provenance> experience_from_;
  std::vector<uint32_t> moved_;   // scratch: experiences whose pose a checkpoint rewrites
  std::vector<uint32_t> resolved_;  // scratch: and those whose solved pose it rewrites
  // The adaptive thresholds' state as the database holds it (serialized), and scratch.
  std::string adaptive_written_;
  std::string adaptive_buffer_;
  bool changed_since_checkpoint_ = false;
};

class SqliteMapStore final : public MapStore {
 public:
  static absl::StatusOr<std::unique_ptr<MapStore>> Open(const std::string& path, const OpenOptions& options);

  absl::StatusOr<MapInfo> CreateMap(absl::string_view name, const RatSlamOptions& options) override;
  absl::StatusOr<std::vector<MapInfo>> ListMaps() override;
  absl::StatusOr<MapInfo> GetMap(absl::string_view name) override;
  absl::Status DeleteMap(absl::string_view name) override;
  absl::StatusOr<std::unique_ptr<Map>> LoadMap(absl::string_view name) override;
  absl::StatusOr<std::unique_ptr<MapWriter>> OpenWriter(absl::string_view name, const Map& map) override;
  absl::StatusOr<OpenedSession> OpenSession(absl::string_view map, absl::string_view client_name, SessionMode mode,
                                            bool resume, bool write_access) override;
  absl::Status CloseSession(absl::string_view map, uint32_t session_id, const v1::AgentState* final_state,
                            bool cleanly) override;
  absl::StatusOr<std::vector<SessionInfo>> ListSessions(absl::string_view map) override;
  absl::StatusOr<int> EndAbandonedSessions() override;
  absl::StatusOr<MapStats> GetStats(absl::string_view map) override;
  absl::Status ExportMap(absl::string_view map, const std::string& path) override;
  absl::StatusOr<MapInfo> ImportMap(const std::string& path, const ImportOptions& options) override;
  absl::StatusOr<CheckReport> Check() override;
  absl::Status Vacuum() override;

  // For SqliteMapWriter.
  absl::Status Write(SqliteMapWriter& writer, const Map& map, std::span<const SessionCheckpoint> sessions,
                     bool poses);
  void ReleaseWriter(int64_t map_id);

 private:
  SqliteMapStore(std::string path, OpenOptions options, Database db)
      : path_(std::move(path)), options_(std::move(options)), db_(std::move(db)) {}

  absl::Status PrepareStatements();
  absl::Status RequireWritable() const;
  // The id of map `name`: NotFound naming it otherwise. Callers hold mu_.
  absl::StatusOr<int64_t> MapId(absl::string_view name);
  absl::StatusOr<MapInfo> ReadMapInfo(Statement& stmt) const;
  absl::StatusOr<std::unique_ptr<Map>> LoadMapLocked(int64_t map_id, absl::string_view name);
  absl::Status DeleteRowsLocked(int64_t map_id);
  absl::Status SaveAgentStateLocked(int64_t map_id, uint32_t session_id, const v1::AgentState& state);
  void CheckMapLocked(int64_t map_id, const std::string& name, CheckReport& report);

  const std::string path_;
  const OpenOptions options_;
  std::mutex mu_;
  Database db_;
  absl::flat_hash_set<int64_t> writers_;  // maps with a live writer

  // Reused on the hot paths (every frame, every checkpoint).
  Statement find_map_;
  Statement insert_template_;
  Statement insert_experience_;
  Statement insert_link_;
  Statement update_pose_;
  Statement update_solved_;
  Statement upsert_agent_state_;
  Statement update_session_frames_;
  Statement touch_map_;
  Statement update_adaptive_;
  std::string state_buffer_;
};

// ---------------------------------------------------------------------------------------
// Opening

absl::StatusOr<std::unique_ptr<MapStore>> SqliteMapStore::Open(const std::string& path,
                                                               const OpenOptions& options) {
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
    RATSLAM_RETURN_IF_ERROR(context(db.Exec(
        options.store.synchronous() == StoreOptions::SYNCHRONOUS_FULL ? "PRAGMA synchronous = FULL"
                                                                      : "PRAGMA synchronous = NORMAL")));
    if (options.store.max_size_mib() > 0) {
      RATSLAM_ASSIGN_OR_RETURN(const int64_t page_size, db.QueryInt("PRAGMA page_size"));
      const int64_t pages = static_cast<int64_t>(options.store.max_size_mib()) * 1024 * 1024 / page_size;
      RATSLAM_ASSIGN_OR_RETURN(const int64_t set, db.QueryInt(absl::StrCat("PRAGMA max_page_count = ", pages)));
      if (set != pages) {
        return absl::FailedPreconditionError(absl::StrCat(path, " is already larger than max_size_mib = ",
                                                          options.store.max_size_mib()));
      }
    }
  }
  RATSLAM_RETURN_IF_ERROR(
      context(db.Exec(absl::StrCat("PRAGMA cache_size = -", options.store.cache_size_kib()))));
  std::unique_ptr<SqliteMapStore> store(new SqliteMapStore(in_memory ? ":memory:" : path, options, std::move(db)));
  RATSLAM_RETURN_IF_ERROR(context(store->PrepareStatements()));
  return std::unique_ptr<MapStore>(std::move(store));
}

absl::Status SqliteMapStore::PrepareStatements() {
  RATSLAM_ASSIGN_OR_RETURN(find_map_, db_.Prepare("SELECT id FROM maps WHERE name = ?1"));
  RATSLAM_ASSIGN_OR_RETURN(touch_map_, db_.Prepare(absl::StrCat("UPDATE maps SET updated_at = ", kNow,
                                                                " WHERE id = ?1")));
  if (options_.read_only) return absl::OkStatus();
  RATSLAM_ASSIGN_OR_RETURN(insert_template_,
                           db_.Prepare("INSERT INTO templates (map_id, id, width, height, mean, cells, pc_x, pc_y, "
                                       "pc_th, session_id, frame) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)"));
  RATSLAM_ASSIGN_OR_RETURN(insert_experience_,
                           db_.Prepare("INSERT INTO experiences (map_id, id, x, y, th, template_id, pc_x, pc_y, pc_th, "
                                       "session_id, frame) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)"));
  RATSLAM_ASSIGN_OR_RETURN(insert_link_,
                           db_.Prepare("INSERT INTO links (map_id, id, from_id, to_id, d, heading, facing, dt, kind) "
                                       "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)"));
  RATSLAM_ASSIGN_OR_RETURN(update_pose_,
                           db_.Prepare("UPDATE experiences SET x = ?3, y = ?4, th = ?5 WHERE map_id = ?1 AND id = ?2"));
  RATSLAM_ASSIGN_OR_RETURN(update_solved_, db_.Prepare("UPDATE experiences SET solved_x = ?3, solved_y = ?4, "
                                                       "solved_th = ?5 WHERE map_id = ?1 AND id = ?2"));
  RATSLAM_ASSIGN_OR_RETURN(upsert_agent_state_,
                           db_.Prepare(absl::StrCat("INSERT INTO agent_states (map_id, session_id, saved_at, state) "
                                                    "VALUES (?1, ?2, ",
                                                    kNow,
                                                    ", ?3) ON CONFLICT (map_id, session_id) DO UPDATE SET "
                                                    "saved_at = excluded.saved_at, state = excluded.state")));
  RATSLAM_ASSIGN_OR_RETURN(update_session_frames_,
                           db_.Prepare("UPDATE sessions SET frames = ?3 WHERE map_id = ?1 AND id = ?2"));
  RATSLAM_ASSIGN_OR_RETURN(update_adaptive_, db_.Prepare("UPDATE maps SET adaptive_thresholds = ?2 WHERE id = ?1"));
  return absl::OkStatus();
}

absl::Status SqliteMapStore::RequireWritable() const {
  if (options_.read_only) {
    return absl::FailedPreconditionError(absl::StrCat(path_, " was opened read-only"));
  }
  return absl::OkStatus();
}

absl::StatusOr<int64_t> SqliteMapStore::MapId(absl::string_view name) {
  find_map_.Bind(1, name);
  RATSLAM_ASSIGN_OR_RETURN(const bool found, find_map_.Step());
  if (!found) return absl::NotFoundError(absl::StrCat("no map named '", name, "' in ", path_));
  const int64_t id = find_map_.Int(0);
  find_map_.Reset();
  return id;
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
  std::lock_guard lock(mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  if (MapId(name).ok()) return absl::AlreadyExistsError(absl::StrCat("a map named '", name, "' already exists"));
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
  std::lock_guard lock(mu_);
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
  std::lock_guard lock(mu_);
  RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                           db_.Prepare("SELECT name, created_at, updated_at, options FROM maps WHERE name = ?1"));
  stmt.Bind(1, name);
  RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
  if (!row) return absl::NotFoundError(absl::StrCat("no map named '", name, "' in ", path_));
  return ReadMapInfo(stmt);
}

absl::Status SqliteMapStore::DeleteRowsLocked(int64_t map_id) {
  // Children before parents, so that every foreign key holds after each statement.
  for (const char* table : {"links", "experiences", "templates", "agent_states", "sessions", "maps"}) {
    RATSLAM_ASSIGN_OR_RETURN(
        Statement stmt,
        db_.Prepare(absl::StrCat("DELETE FROM ", table, " WHERE ", std::string_view(table) == "maps" ? "id" : "map_id",
                                 " = ?1")));
    stmt.Bind(1, map_id);
    RATSLAM_RETURN_IF_ERROR(stmt.Run());
  }
  return absl::OkStatus();
}

absl::Status SqliteMapStore::DeleteMap(absl::string_view name) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  std::lock_guard lock(mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(name));
  if (writers_.contains(map_id)) {
    return absl::FailedPreconditionError(absl::StrCat("map '", name, "' is open for mapping; close its sessions first"));
  }
  RATSLAM_RETURN_IF_ERROR(DeleteRowsLocked(map_id));
  return txn.Commit();
}

absl::StatusOr<std::unique_ptr<Map>> SqliteMapStore::LoadMapLocked(int64_t map_id, absl::string_view name) {
  v1::MapSnapshot snapshot;
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement stmt, db_.Prepare("SELECT options, adaptive_thresholds FROM maps WHERE id = ?1"));
    stmt.Bind(1, map_id);
    RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) return absl::NotFoundError(absl::StrCat("no map named '", name, "'"));
    const auto blob = stmt.Blob(0);
    if (!snapshot.mutable_options()->ParseFromArray(blob.data(), static_cast<int>(blob.size()))) {
      return absl::DataLossError("its options do not parse");
    }
    // NULL until the first checkpoint of an adaptive map: its thresholds start afresh.
    if (!stmt.IsNull(1)) {
      const auto state = stmt.Blob(1);
      if (!snapshot.mutable_adaptive_thresholds()->ParseFromArray(state.data(), static_cast<int>(state.size()))) {
        return absl::DataLossError("its adaptive threshold state does not parse");
      }
    }
  }
  RATSLAM_ASSIGN_OR_RETURN(const int64_t template_count,
                           db_.QueryInt(absl::StrCat("SELECT count(*) FROM templates WHERE map_id = ", map_id)));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t experience_count,
                           db_.QueryInt(absl::StrCat("SELECT count(*) FROM experiences WHERE map_id = ", map_id)));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t link_count,
                           db_.QueryInt(absl::StrCat("SELECT count(*) FROM links WHERE map_id = ", map_id)));
  snapshot.mutable_templates()->Reserve(static_cast<int>(template_count));
  snapshot.mutable_experiences()->Reserve(static_cast<int>(experience_count));
  snapshot.mutable_links()->Reserve(static_cast<int>(link_count));
  {
    RATSLAM_ASSIGN_OR_RETURN(
        Statement stmt,
        db_.Prepare("SELECT id, cells, pc_x, pc_y, pc_th FROM templates WHERE map_id = ?1 ORDER BY id"));
    stmt.Bind(1, map_id);
    for (;;) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
      if (!row) break;
      v1::TemplateRecord* t = snapshot.add_templates();
      t->set_id(static_cast<uint32_t>(stmt.Int(0)));
      const auto cells = stmt.Blob(1);
      t->set_cells(cells.data(), cells.size());
      t->set_pc_x(stmt.Double(2));
      t->set_pc_y(stmt.Double(3));
      t->set_pc_th(stmt.Double(4));
    }
  }
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                             db_.Prepare("SELECT id, x, y, th, template_id, pc_x, pc_y, pc_th, solved_x, solved_y, "
                                         "solved_th FROM experiences WHERE map_id = ?1 ORDER BY id"));
    stmt.Bind(1, map_id);
    for (;;) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
      if (!row) break;
      v1::ExperienceRecord* e = snapshot.add_experiences();
      e->set_id(static_cast<uint32_t>(stmt.Int(0)));
      e->set_x(stmt.Double(1));
      e->set_y(stmt.Double(2));
      e->set_th(stmt.Double(3));
      e->set_template_id(static_cast<uint32_t>(stmt.Int(4)));
      e->set_pc_x(stmt.Double(5));
      e->set_pc_y(stmt.Double(6));
      e->set_pc_th(stmt.Double(7));
      if (!stmt.IsNull(8)) e->set_solved_x(stmt.Double(8));
      if (!stmt.IsNull(9)) e->set_solved_y(stmt.Double(9));
      if (!stmt.IsNull(10)) e->set_solved_th(stmt.Double(10));
    }
  }
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                             db_.Prepare("SELECT from_id, to_id, d, heading, facing, dt, kind, id FROM links "
                                         "WHERE map_id = ?1 ORDER BY id"));
    stmt.Bind(1, map_id);
    for (int64_t expected = 0;; ++expected) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
      if (!row) break;
      if (stmt.Int(7) != expected) {
        stmt.Reset();
        return absl::DataLossError(absl::StrCat("link ids are not dense: ", stmt.Int(7), " where ", expected,
                                                " was expected"));
      }
      v1::LinkRecord* l = snapshot.add_links();
      l->set_from(static_cast<uint32_t>(stmt.Int(0)));
      l->set_to(static_cast<uint32_t>(stmt.Int(1)));
      l->set_d(stmt.Double(2));
      l->set_heading(stmt.Double(3));
      l->set_facing(stmt.Double(4));
      l->set_dt(stmt.Double(5));
      l->set_kind(stmt.Int(6) == v1::LINK_KIND_LOOP_CLOSURE ? v1::LINK_KIND_LOOP_CLOSURE : v1::LINK_KIND_ODOMETRY);
    }
  }
  absl::StatusOr<std::unique_ptr<Map>> map = Map::FromSnapshot(snapshot);
  // What the store holds should always rebuild: anything else is damage.
  if (!map.ok()) return absl::DataLossError(map.status().message());
  return map;
}

absl::StatusOr<std::unique_ptr<Map>> SqliteMapStore::LoadMap(absl::string_view name) {
  std::lock_guard lock(mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_, Transaction::Kind::kRead));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(name));
  absl::StatusOr<std::unique_ptr<Map>> map = LoadMapLocked(map_id, name);
  if (!map.ok()) return WithContext(map.status(), absl::StrCat("loading map '", name, "' from ", path_));
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return map;
}

// ---------------------------------------------------------------------------------------
// Writing

absl::StatusOr<std::unique_ptr<MapWriter>> SqliteMapStore::OpenWriter(absl::string_view name, const Map& map) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  std::lock_guard lock(mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_, Transaction::Kind::kRead));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(name));
  if (writers_.contains(map_id)) {
    return absl::FailedPreconditionError(absl::StrCat("map '", name, "' already has a writer"));
  }
  std::array<int64_t, 3> counts{};
  const std::array<const char*, 3> tables = {"templates", "experiences", "links"};
  for (size_t i = 0; i < tables.size(); ++i) {
    RATSLAM_ASSIGN_OR_RETURN(counts[i], db_.QueryInt(absl::StrCat("SELECT count(*) FROM ", tables[i],
                                                                  " WHERE map_id = ", map_id)));
  }
  if (counts[0] != int64_t{map.templates().size()} || counts[1] != int64_t{map.graph().size()} ||
      counts[2] != static_cast<int64_t>(map.graph().links().size())) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "map '%s' in memory (%d templates, %d experiences, %d links) is not what the store holds (%d, %d, %d)",
        std::string(name), map.templates().size(), map.graph().size(), map.graph().links().size(), counts[0],
        counts[1], counts[2]));
  }
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  writers_.insert(map_id);
  return std::unique_ptr<MapWriter>(new SqliteMapWriter(this, map_id, map));
}

void SqliteMapStore::ReleaseWriter(int64_t map_id) {
  std::lock_guard lock(mu_);
  writers_.erase(map_id);
}

absl::Status SqliteMapStore::SaveAgentStateLocked(int64_t map_id, uint32_t session_id,
                                                  const v1::AgentState& state) {
  state_buffer_.clear();
  state.AppendToString(&state_buffer_);
  upsert_agent_state_.Bind(1, map_id).Bind(2, static_cast<int64_t>(session_id)).BindBlob(3, absl::string_view(state_buffer_));
  RATSLAM_RETURN_IF_ERROR(upsert_agent_state_.Run());
  update_session_frames_.Bind(1, map_id)
      .Bind(2, static_cast<int64_t>(session_id))
      .Bind(3, static_cast<int64_t>(state.frames()));
  RATSLAM_RETURN_IF_ERROR(update_session_frames_.Run());
  if (db_.changes() != 1) {
    return absl::NotFoundError(absl::StrCat("no session ", session_id, " on this map"));
  }
  return absl::OkStatus();
}

absl::Status SqliteMapStore::Write(SqliteMapWriter& w, const Map& map, std::span<const SessionCheckpoint> sessions,
                                   bool poses) {
  const uint32_t template_count = map.templates().size();
  const auto experiences = map.graph().experiences();
  const auto links = map.graph().links();
  const uint32_t experience_count = static_cast<uint32_t>(experiences.size());
  const uint32_t link_count = static_cast<uint32_t>(links.size());
  if (template_count < w.templates_ || experience_count < w.experiences_ || link_count < w.links_) {
    return absl::FailedPreconditionError("the map has fewer elements than were already written; wrong map?");
  }
  w.moved_.clear();
  w.resolved_.clear();
  const std::span<const Pose2D> solved = map.solved_poses();
  if (poses) {
    for (uint32_t id = 0; id < w.experiences_; ++id) {
      const Experience& e = experiences[id];
      const auto& p = w.poses_[id];
      if (!SameBits(e.x, p[0]) || !SameBits(e.y, p[1]) || !SameBits(e.th, p[2])) w.moved_.push_back(id);
    }
    for (uint32_t id = 0; id < solved.size(); ++id) {
      const Pose2D& p = solved[id];
      if (id >= w.solved_.size() || !SameBits(p.x, w.solved_[id][0]) || !SameBits(p.y, w.solved_[id][1]) ||
          !SameBits(p.theta, w.solved_[id][2])) {
        w.resolved_.push_back(id);
      }
    }
  }
  bool adaptive_changed = false;
  if (poses && map.adaptive_thresholds() != nullptr) {
    w.adaptive_buffer_.clear();
    map.adaptive_thresholds()->ToProto().AppendToString(&w.adaptive_buffer_);
    adaptive_changed = w.adaptive_buffer_ != w.adaptive_written_;
  }
  const bool changes_map = template_count > w.templates_ || experience_count > w.experiences_ ||
                           link_count > w.links_ || !w.moved_.empty() || !w.resolved_.empty() || adaptive_changed;
  if (!changes_map && sessions.empty()) return absl::OkStatus();

  std::lock_guard lock(mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  const int64_t map_id = w.map_id_;
  const int width = map.options().local_view().template_x_size();
  const int height = map.options().local_view().template_y_size();
  for (uint32_t id = w.templates_; id < template_count; ++id) {
    const auto cells = map.templates().cells(id);
    uint64_t sum = 0;
    for (uint8_t c : cells) sum += c;
    const TemplateInfo& info = map.template_info(id);
    Statement& s = insert_template_;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, int64_t{width}).Bind(4, int64_t{height});
    s.Bind(5, cells.empty() ? 0.0 : static_cast<double>(sum) / (255.0 * static_cast<double>(cells.size())));
    s.BindBlob(6, cells).Bind(7, info.pc_x).Bind(8, info.pc_y).Bind(9, info.pc_th);
    if (auto it = w.template_from_.find(id); it != w.template_from_.end()) {
      s.Bind(10, static_cast<int64_t>(it->second.session_id)).Bind(11, static_cast<int64_t>(it->second.frame));
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing template ", id)));
  }
  for (uint32_t id = w.experiences_; id < experience_count; ++id) {
    const Experience& e = experiences[id];
    Statement& s = insert_experience_;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, e.x).Bind(4, e.y).Bind(5, e.th);
    s.Bind(6, static_cast<int64_t>(e.template_id)).Bind(7, e.pc_x).Bind(8, e.pc_y).Bind(9, e.pc_th);
    if (auto it = w.experience_from_.find(id); it != w.experience_from_.end()) {
      s.Bind(10, static_cast<int64_t>(it->second.session_id)).Bind(11, static_cast<int64_t>(it->second.frame));
    }
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing experience ", id)));
  }
  for (uint32_t id = w.links_; id < link_count; ++id) {
    const Link& l = links[id];
    Statement& s = insert_link_;
    s.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, static_cast<int64_t>(l.from));
    s.Bind(4, static_cast<int64_t>(l.to)).Bind(5, l.d).Bind(6, l.heading).Bind(7, l.facing).Bind(8, l.dt);
    s.Bind(9, int64_t{l.kind == LinkKind::kLoopClosure ? v1::LINK_KIND_LOOP_CLOSURE : v1::LINK_KIND_ODOMETRY});
    RATSLAM_RETURN_IF_ERROR(WithContext(s.Run(), absl::StrCat("storing link ", id)));
  }
  for (uint32_t id : w.moved_) {
    const Experience& e = experiences[id];
    update_pose_.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, e.x).Bind(4, e.y).Bind(5, e.th);
    RATSLAM_RETURN_IF_ERROR(update_pose_.Run());
  }
  for (uint32_t id : w.resolved_) {
    const Pose2D& p = solved[id];
    update_solved_.Bind(1, map_id).Bind(2, static_cast<int64_t>(id)).Bind(3, p.x).Bind(4, p.y).Bind(5, p.theta);
    RATSLAM_RETURN_IF_ERROR(update_solved_.Run());
  }
  if (adaptive_changed) {
    update_adaptive_.Bind(1, map_id).BindBlob(2, absl::string_view(w.adaptive_buffer_));
    RATSLAM_RETURN_IF_ERROR(WithContext(update_adaptive_.Run(), "storing the adaptive thresholds"));
  }
  for (const SessionCheckpoint& session : sessions) {
    RATSLAM_RETURN_IF_ERROR(SaveAgentStateLocked(map_id, session.session_id, *session.state));
  }
  // The map's updated_at is written at checkpoints only: rewriting the maps row with every
  // commit costs a third of a commit (an extra page in the log).
  const bool touch = poses && (changes_map || w.changed_since_checkpoint_);
  if (touch) {
    touch_map_.Bind(1, map_id);
    RATSLAM_RETURN_IF_ERROR(touch_map_.Run());
  }
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  w.changed_since_checkpoint_ = (w.changed_since_checkpoint_ || changes_map) && !touch;

  // Only now does the database hold it.
  w.poses_.resize(experience_count);
  for (uint32_t id : w.moved_) w.poses_[id] = {experiences[id].x, experiences[id].y, experiences[id].th};
  w.solved_.resize(std::max(w.solved_.size(), solved.size()));
  for (uint32_t id : w.resolved_) w.solved_[id] = {solved[id].x, solved[id].y, solved[id].theta};
  for (uint32_t id = w.experiences_; id < experience_count; ++id) {
    w.poses_[id] = {experiences[id].x, experiences[id].y, experiences[id].th};
  }
  w.templates_ = template_count;
  w.experiences_ = experience_count;
  w.links_ = link_count;
  w.template_from_.clear();
  w.experience_from_.clear();
  if (adaptive_changed) std::swap(w.adaptive_written_, w.adaptive_buffer_);
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------------------
// Sessions

absl::StatusOr<OpenedSession> SqliteMapStore::OpenSession(absl::string_view map, absl::string_view client_name,
                                                          SessionMode mode, bool resume, bool write_access) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  if (client_name.size() > 256) return absl::InvalidArgumentError("client_name is longer than 256 bytes");
  std::lock_guard lock(mu_);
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
      opened.session.resumed_from = static_cast<uint32_t>(stmt.Int(0));
      const auto blob = stmt.Blob(1);
      v1::AgentState state;
      if (!state.ParseFromArray(blob.data(), static_cast<int>(blob.size()))) {
        return absl::DataLossError(absl::StrCat("the saved agent state of session ", stmt.Int(0), " of map '", map,
                                                "' does not parse"));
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
  insert.Bind(1, map_id).Bind(2, client_name).Bind(3, static_cast<int64_t>(mode)).Bind(4, opened.session.resumed_from)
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

absl::Status SqliteMapStore::CloseSession(absl::string_view map, uint32_t session_id,
                                          const v1::AgentState* final_state, bool cleanly) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  std::lock_guard lock(mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(map));
  RATSLAM_ASSIGN_OR_RETURN(
      Statement close,
      db_.Prepare(absl::StrCat("UPDATE sessions SET ended_at = ", kNow,
                               ", closed_cleanly = ?3 WHERE map_id = ?1 AND id = ?2 AND ended_at IS NULL")));
  close.Bind(1, map_id).Bind(2, static_cast<int64_t>(session_id)).Bind(3, int64_t{cleanly ? 1 : 0});
  RATSLAM_RETURN_IF_ERROR(close.Run());
  if (db_.changes() != 1) {
    RATSLAM_ASSIGN_OR_RETURN(const int64_t exists,
                             db_.QueryInt(absl::StrCat("SELECT count(*) FROM sessions WHERE map_id = ", map_id,
                                                       " AND id = ", session_id)));
    if (exists == 0) return absl::NotFoundError(absl::StrCat("no session ", session_id, " on map '", map, "'"));
    return absl::FailedPreconditionError(absl::StrCat("session ", session_id, " of map '", map, "' is already closed"));
  }
  if (final_state != nullptr) RATSLAM_RETURN_IF_ERROR(SaveAgentStateLocked(map_id, session_id, *final_state));
  return txn.Commit();
}

absl::StatusOr<std::vector<SessionInfo>> SqliteMapStore::ListSessions(absl::string_view map) {
  std::lock_guard lock(mu_);
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(map));
  RATSLAM_ASSIGN_OR_RETURN(
      Statement stmt,
      db_.Prepare("SELECT s.id, s.client_name, s.mode, s.started_at, s.ended_at, s.closed_cleanly, s.frames, "
                  "s.resumed_from, a.session_id IS NOT NULL, s.write_access FROM sessions s LEFT JOIN agent_states a ON "
                  "a.map_id = s.map_id AND a.session_id = s.id WHERE s.map_id = ?1 ORDER BY s.id"));
  stmt.Bind(1, map_id);
  std::vector<SessionInfo> sessions;
  for (;;) {
    RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) break;
    SessionInfo& s = sessions.emplace_back();
    s.id = static_cast<uint32_t>(stmt.Int(0));
    s.client_name = stmt.Text(1);
    s.mode = ModeFromInt(stmt.Int(2));
    s.started_at = stmt.Text(3);
    if (!stmt.IsNull(4)) s.ended_at = stmt.Text(4);
    s.closed_cleanly = stmt.Int(5) != 0;
    s.frames = static_cast<uint64_t>(stmt.Int(6));
    if (!stmt.IsNull(7)) s.resumed_from = static_cast<uint32_t>(stmt.Int(7));
    s.has_agent_state = stmt.Int(8) != 0;
    s.write_access = stmt.Int(9) != 0;
  }
  return sessions;
}

absl::StatusOr<int> SqliteMapStore::EndAbandonedSessions() {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  std::lock_guard lock(mu_);
  RATSLAM_RETURN_IF_ERROR(
      db_.Exec(absl::StrCat("UPDATE sessions SET ended_at = ", kNow, ", closed_cleanly = 0 WHERE ended_at IS NULL")));
  return db_.changes();
}

// ---------------------------------------------------------------------------------------
// Statistics

absl::StatusOr<MapStats> SqliteMapStore::GetStats(absl::string_view map) {
  std::lock_guard lock(mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_, Transaction::Kind::kRead));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(map));
  MapStats stats;
  // Rows of this map and of all maps, per table.
  struct Share {
    const char* table;
    uint64_t* count;
    uint64_t* bytes;
  };
  uint64_t agent_states = 0;
  const std::array<Share, 5> shares = {{{"templates", &stats.templates, &stats.template_bytes},
                                        {"experiences", &stats.experiences, &stats.graph_bytes},
                                        {"links", &stats.links, &stats.graph_bytes},
                                        {"sessions", &stats.sessions, &stats.session_bytes},
                                        {"agent_states", &agent_states, &stats.session_bytes}}};
  RATSLAM_ASSIGN_OR_RETURN(
      Statement pages,
      db_.Prepare("SELECT sum(d.pgsize) FROM dbstat AS d JOIN sqlite_schema AS s ON s.name = d.name "
                  "WHERE s.tbl_name = ?1 AND d.aggregate = 1"));
  for (const Share& share : shares) {
    RATSLAM_ASSIGN_OR_RETURN(const int64_t mine, db_.QueryInt(absl::StrCat("SELECT count(*) FROM ", share.table,
                                                                           " WHERE map_id = ", map_id)));
    RATSLAM_ASSIGN_OR_RETURN(const int64_t all, db_.QueryInt(absl::StrCat("SELECT count(*) FROM ", share.table)));
    *share.count = static_cast<uint64_t>(mine);
    if (all == 0) continue;
    pages.Bind(1, absl::string_view(share.table));
    RATSLAM_ASSIGN_OR_RETURN(const bool row, pages.Step());
    const double bytes = row ? static_cast<double>(pages.Int(0)) : 0.0;
    pages.Reset();
    *share.bytes += static_cast<uint64_t>(bytes * static_cast<double>(mine) / static_cast<double>(all));
  }
  stats.map_bytes = stats.template_bytes + stats.graph_bytes + stats.session_bytes;
  RATSLAM_ASSIGN_OR_RETURN(const int64_t open, db_.QueryInt(absl::StrCat(
                                                   "SELECT count(*) FROM sessions WHERE ended_at IS NULL AND map_id = ",
                                                   map_id)));
  stats.open_sessions = static_cast<uint64_t>(open);
  RATSLAM_ASSIGN_OR_RETURN(const int64_t page_count, db_.QueryInt("PRAGMA page_count"));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t page_size, db_.QueryInt("PRAGMA page_size"));
  stats.database_bytes = static_cast<uint64_t>(page_count * page_size);
  if (path_ != ":memory:") {
    std::error_code ec;
    const auto wal = fs::file_size(path_ + "-wal", ec);
    if (!ec) stats.database_bytes += wal;
  }
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                             db_.Prepare("SELECT updated_at, options, adaptive_thresholds FROM maps WHERE id = ?1"));
    stmt.Bind(1, map_id);
    RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) return absl::NotFoundError(absl::StrCat("no map named '", map, "'"));
    stats.last_update = stmt.Text(0);
    RatSlamOptions options;
    const auto blob = stmt.Blob(1);
    if (!options.ParseFromArray(blob.data(), static_cast<int>(blob.size()))) {
      return absl::DataLossError(absl::StrCat("the options of map '", map, "' do not parse"));
    }
    stats.thresholds = ConfiguredThresholds(options.local_view());
    stats.adaptive_thresholds = UsesAdaptiveThresholds(options.local_view());
    if (stats.adaptive_thresholds && !stmt.IsNull(2)) {
      v1::AdaptiveThresholdState state;
      const auto bytes = stmt.Blob(2);
      // As loading the map would: the thresholds recomputed from the samples, not read.
      absl::StatusOr<AdaptiveThresholds> adaptive =
          state.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))
              ? AdaptiveThresholds::FromProto(options.local_view(), state)
              : absl::StatusOr<AdaptiveThresholds>(absl::InvalidArgumentError("it does not parse"));
      if (!adaptive.ok()) {
        return absl::DataLossError(
            absl::StrCat("the adaptive threshold state of map '", map, "' is damaged: ", adaptive.status().message()));
      }
      stats.thresholds = adaptive->thresholds();
      stats.threshold_samples = adaptive->samples();
    }
  }
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return stats;
}

// ---------------------------------------------------------------------------------------
// Export and import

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
  if (status.ok()) {
    fs::rename(partial, path, ec);
    if (ec) status = absl::InternalError(absl::StrCat("renaming ", partial, " to ", path, ": ", ec.message()));
  }
  if (!status.ok()) {
    fs::remove(partial, ec);
    return WithContext(status, absl::StrCat("exporting map '", map, "' to ", path));
  }
  return absl::OkStatus();
}

// The status for a step on an upload that `interrupt` may have stopped.
absl::Status Stopped(const ScopedInterrupt& interrupt, const absl::Status& status, const ImportOptions& options,
                     absl::string_view step) {
  if (interrupt.by_stop()) return absl::CancelledError("the import was cancelled; nothing was imported");
  if (interrupt.stopped()) {
    return absl::DeadlineExceededError(absl::StrCat(step, " took longer than ", absl::FormatDuration(options.timeout),
                                                    "; nothing was imported"));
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
        return absl::InvalidArgumentError(absl::StrCat("the file holds ", maps.size(),
                                                       " maps; say which one to import"));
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
  RATSLAM_RETURN_IF_ERROR(ValidateMapName(target));

  std::lock_guard lock(mu_);
  Attachment attachment(db_, "import_db");
  if (absl::Status s = attachment.Attach(path); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("attaching the file: ", s.message()));
  }
  // The file may have changed since it was checked; its schema is checked again as attached.
  RATSLAM_RETURN_IF_ERROR(WithContext(CheckSchemaIsExactlyOurs(db_, "import_db"), "the file"));
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_));
  // Declared after the transaction, so that its rollback is never interrupted.
  ScopedInterrupt interrupt(db_, absl::Now() + options.timeout, options.cancelled);
  absl::StatusOr<MapInfo> imported = [&]() -> absl::StatusOr<MapInfo> {
    if (absl::StatusOr<int64_t> existing = MapId(target); existing.ok()) {
      if (!options.replace) {
        return absl::AlreadyExistsError(absl::StrCat(
            "a map named '", target, "' already exists here; import it under another name or replace it"));
      }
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
    CheckMapLocked(to_id, target, report);
    if (!report.ok()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "map '", source_name, "' of the file does not pass the checks: ", report.problems.front(),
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

// ---------------------------------------------------------------------------------------
// Checks and maintenance

void SqliteMapStore::CheckMapLocked(int64_t map_id, const std::string& name, CheckReport& report) {
  auto problem = [&](const std::string& what) { report.problems.push_back(absl::StrCat("map '", name, "': ", what)); };
  auto query = [&](const std::string& sql) -> int64_t {
    absl::StatusOr<int64_t> v = db_.QueryInt(sql);
    if (!v.ok()) {
      problem(std::string(v.status().message()));
      return -1;
    }
    return *v;
  };
  const std::string where = absl::StrCat(" WHERE map_id = ", map_id);
  // Dense ids: as many rows as the largest id plus one (ids are unique per map).
  for (const auto& [table, first] : std::initializer_list<std::pair<const char*, int>>{
           {"templates", 0}, {"experiences", 0}, {"links", 0}, {"sessions", 1}}) {
    const int64_t gaps = query(absl::StrCat("SELECT count(*) != coalesce(max(id) + 1 - ", first, ", 0) OR ",
                                            "coalesce(min(id), ", first, ") != ", first, " FROM ", table, where));
    if (gaps != 0) problem(absl::StrCat(table, " ids are not dense from ", first));
  }
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM experiences e LEFT JOIN templates t ON t.map_id = "
                                     "e.map_id AND t.id = e.template_id WHERE e.map_id = ",
                                     map_id, " AND t.id IS NULL"));
      n > 0) {
    problem(absl::StrCat(n, " experiences refer to templates that do not exist"));
  }
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM links l WHERE l.map_id = ", map_id,
                                     " AND (l.from_id = l.to_id OR NOT EXISTS (SELECT 1 FROM experiences e WHERE "
                                     "e.map_id = l.map_id AND e.id = l.from_id) OR NOT EXISTS (SELECT 1 FROM "
                                     "experiences e WHERE e.map_id = l.map_id AND e.id = l.to_id))"));
      n > 0) {
    problem(absl::StrCat(n, " links have an end that does not exist"));
  }
  absl::StatusOr<Statement> stmt = db_.Prepare("SELECT options FROM maps WHERE id = ?1");
  if (!stmt.ok()) return problem(std::string(stmt.status().message()));
  stmt->Bind(1, map_id);
  absl::StatusOr<bool> row = stmt->Step();
  RatSlamOptions options;
  if (!row.ok() || !*row) return problem("its row vanished");
  const auto blob = stmt->Blob(0);
  if (!options.ParseFromArray(blob.data(), static_cast<int>(blob.size()))) return problem("options do not parse");
  stmt->Reset();
  if (absl::Status s = ValidateOptions(options); !s.ok()) return problem(absl::StrCat("options: ", s.message()));
  const int64_t w = options.local_view().template_x_size();
  const int64_t h = options.local_view().template_y_size();
  if (int64_t n = query(absl::StrCat("SELECT count(*) FROM templates", where, " AND (width != ", w, " OR height != ",
                                     h, " OR length(cells) != ", w * h, ")"));
      n > 0) {
    problem(absl::StrCat(n, " templates are not ", w, "x", h));
  }
  const int64_t templates = query(absl::StrCat("SELECT count(*) FROM templates", where));
  const int64_t experiences = query(absl::StrCat("SELECT count(*) FROM experiences", where));
  absl::StatusOr<Statement> states = db_.Prepare("SELECT session_id, state FROM agent_states WHERE map_id = ?1");
  if (!states.ok()) return problem(std::string(states.status().message()));
  states->Bind(1, map_id);
  for (;;) {
    absl::StatusOr<bool> more = states->Step();
    if (!more.ok()) return problem(std::string(more.status().message()));
    if (!*more) break;
    v1::AgentState state;
    const auto bytes = states->Blob(1);
    if (!state.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) {
      problem(absl::StrCat("the agent state of session ", states->Int(0), " does not parse"));
      continue;
    }
    if (absl::StatusOr<Agent> agent = AgentFromState(state, options, static_cast<uint32_t>(templates),
                                                     static_cast<uint32_t>(experiences));
        !agent.ok()) {
      problem(absl::StrCat("the agent state of session ", states->Int(0), ": ", agent.status().message()));
    }
  }
  // Finally, the map must rebuild in the engine (finite numbers, no duplicate links, ...).
  if (report.problems.empty()) {
    if (absl::StatusOr<std::unique_ptr<Map>> map = LoadMapLocked(map_id, name); !map.ok()) {
      problem(std::string(map.status().message()));
    }
  }
}

absl::StatusOr<CheckReport> SqliteMapStore::Check() {
  std::lock_guard lock(mu_);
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
      report.problems.push_back(absl::StrCat("foreign key: a row of ", fk.Text(0), " refers to a missing row of ",
                                             fk.Text(2)));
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
    CheckMapLocked(id, name, one);
    report.problems.insert(report.problems.end(), one.problems.begin(), one.problems.end());
  }
  report.maps = static_cast<int>(maps.size());
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return report;
}

absl::Status SqliteMapStore::Vacuum() {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  std::lock_guard lock(mu_);
  RATSLAM_RETURN_IF_ERROR(db_.Exec("VACUUM"));
  return db_.Exec("PRAGMA wal_checkpoint(TRUNCATE)");
}

// ---------------------------------------------------------------------------------------
// The writer

SqliteMapWriter::SqliteMapWriter(SqliteMapStore* store, int64_t map_id, const Map& map)
    : store_(store),
      map_id_(map_id),
      templates_(map.templates().size()),
      experiences_(map.graph().size()),
      links_(static_cast<uint32_t>(map.graph().links().size())) {
  poses_.reserve(map.graph().size());
  for (const Experience& e : map.graph().experiences()) poses_.push_back({e.x, e.y, e.th});
  for (const Pose2D& p : map.solved_poses()) solved_.push_back({p.x, p.y, p.theta});
  // A map given to OpenWriter holds what the store holds; a fresh state needs no writing
  // until it changes (a NULL column loads as one).
  if (map.adaptive_thresholds() != nullptr) map.adaptive_thresholds()->ToProto().AppendToString(&adaptive_written_);
}

SqliteMapWriter::~SqliteMapWriter() { store_->ReleaseWriter(map_id_); }

void SqliteMapWriter::Record(uint32_t session_id, uint64_t frame, const FrameResult& result) {
  if (result.new_template) template_from_[*result.new_template] = {session_id, frame};
  if (result.new_experience) experience_from_[*result.new_experience] = {session_id, frame};
}

absl::Status SqliteMapWriter::Commit(const Map& map) { return store_->Write(*this, map, {}, false); }

absl::Status SqliteMapWriter::Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) {
  return store_->Write(*this, map, sessions, true);
}

}  // namespace

std::string FormatBytes(uint64_t bytes) {
  if (bytes < 10 * 1024) return absl::StrFormat("%d B", bytes);
  if (bytes < 10 * 1024 * 1024) return absl::StrFormat("%.1f KiB", static_cast<double>(bytes) / 1024);
  return absl::StrFormat("%.1f MiB", static_cast<double>(bytes) / (1024 * 1024));
}

const char* SessionModeName(SessionMode mode) {
  return mode == SessionMode::kLocalization ? "localization" : "mapping";
}

absl::Status ValidateMapName(absl::string_view name) {
  if (name.empty() || name.size() > 128) {
    return absl::InvalidArgumentError(absl::StrCat("map name must be 1 to 128 characters, not ", name.size()));
  }
  if (name.front() == '.' || name.front() == '-') {
    return absl::InvalidArgumentError(absl::StrCat("map name '", name, "' must not start with '.' or '-'"));
  }
  for (char c : name) {
    if (!absl::ascii_isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '-') {
      return absl::InvalidArgumentError(
          absl::StrCat("map name '", absl::CHexEscape(name), "' may hold only letters, digits, '.', '_' and '-'"));
    }
  }
  return absl::OkStatus();
}

absl::Status ValidateStoreOptions(const StoreOptions& options) {
  if (options.synchronous() == StoreOptions::SYNCHRONOUS_UNSPECIFIED) {
    return absl::InvalidArgumentError("store.synchronous must be SYNCHRONOUS_NORMAL or SYNCHRONOUS_FULL");
  }
  if (options.checkpoint_every_frames() == 0) {
    return absl::InvalidArgumentError("store.checkpoint_every_frames must be at least 1");
  }
  if (options.cache_size_kib() < 64 || options.cache_size_kib() > (16u << 20)) {
    return absl::InvalidArgumentError("store.cache_size_kib must be in [64, 16777216]");
  }
  if (options.busy_timeout_ms() > 600000) {
    return absl::InvalidArgumentError("store.busy_timeout_ms must be at most 600000 (10 minutes)");
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<MapStore>> OpenSqliteMapStore(const std::string& path, const OpenOptions& options) {
  return SqliteMapStore::Open(path, options);
}

}  // namespace ratslam::storage
