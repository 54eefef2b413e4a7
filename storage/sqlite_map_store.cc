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
  std::unique_ptr<SqliteMapStore> store(new SqliteMapStore(in_memory ? ":memory:" : path, options, std::move(db)));
  {
    MutexLock lock(&store->mu_);
    RATSLAM_RETURN_IF_ERROR(context(store->PrepareStatements()));
  }
  return std::unique_ptr<MapStore>(std::move(store));
}

absl::Status SqliteMapStore::PrepareStatements() {
  RATSLAM_ASSIGN_OR_RETURN(find_map_, db_.Prepare("SELECT id FROM maps WHERE name = ?1"));
  RATSLAM_ASSIGN_OR_RETURN(write_.touch_map,
                           db_.Prepare(absl::StrCat("UPDATE maps SET updated_at = ", kNow, " WHERE id = ?1")));
  if (options_.read_only) return absl::OkStatus();
  RATSLAM_ASSIGN_OR_RETURN(
      write_.insert_template,
      db_.Prepare("INSERT INTO templates (map_id, id, width, height, mean, cells, pc_x, pc_y, "
                  "pc_th, session_id, frame) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)"));
  RATSLAM_ASSIGN_OR_RETURN(write_.insert_experience,
                           db_.Prepare("INSERT INTO experiences (map_id, id, x, y, th, template_id, pc_x, pc_y, pc_th, "
                                       "session_id, frame) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)"));
  RATSLAM_ASSIGN_OR_RETURN(write_.insert_link,
                           db_.Prepare("INSERT INTO links (map_id, id, from_id, to_id, d, heading, facing, dt, kind) "
                                       "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)"));
  RATSLAM_ASSIGN_OR_RETURN(write_.insert_place,
                           db_.Prepare("INSERT INTO places (map_id, id, cells, experience_id, run, distance, "
                                       "session_id, frame) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)"));
  RATSLAM_ASSIGN_OR_RETURN(write_.update_pose,
                           db_.Prepare("UPDATE experiences SET x = ?3, y = ?4, th = ?5 WHERE map_id = ?1 AND id = ?2"));
  RATSLAM_ASSIGN_OR_RETURN(write_.update_solved, db_.Prepare("UPDATE experiences SET solved_x = ?3, solved_y = ?4, "
                                                             "solved_th = ?5 WHERE map_id = ?1 AND id = ?2"));
  RATSLAM_ASSIGN_OR_RETURN(write_.upsert_agent_state,
                           db_.Prepare(absl::StrCat("INSERT INTO agent_states (map_id, session_id, saved_at, state) "
                                                    "VALUES (?1, ?2, ",
                                                    kNow,
                                                    ", ?3) ON CONFLICT (map_id, session_id) DO UPDATE SET "
                                                    "saved_at = excluded.saved_at, state = excluded.state")));
  RATSLAM_ASSIGN_OR_RETURN(write_.update_session_frames,
                           db_.Prepare("UPDATE sessions SET frames = ?3 WHERE map_id = ?1 AND id = ?2"));
  RATSLAM_ASSIGN_OR_RETURN(write_.update_adaptive,
                           db_.Prepare("UPDATE maps SET adaptive_thresholds = ?2 WHERE id = ?1"));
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

absl::StatusOr<std::unique_ptr<Map>> SqliteMapStore::LoadMapLocked(int64_t map_id, absl::string_view name) {
  v1::MapSnapshot snapshot;
  {
    RATSLAM_ASSIGN_OR_RETURN(Statement stmt,
                             db_.Prepare("SELECT options, adaptive_thresholds FROM maps WHERE id = ?1"));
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
      RATSLAM_ASSIGN_OR_RETURN(const uint32_t id, StoredId(stmt.Int(0), "templates.id"));
      t->set_id(id);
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
      RATSLAM_ASSIGN_OR_RETURN(const uint32_t id, StoredId(stmt.Int(0), "experiences.id"));
      RATSLAM_ASSIGN_OR_RETURN(const uint32_t template_id, StoredId(stmt.Int(4), "experiences.template_id"));
      e->set_id(id);
      e->set_x(stmt.Double(1));
      e->set_y(stmt.Double(2));
      e->set_th(stmt.Double(3));
      e->set_template_id(template_id);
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
      if (const int64_t id = stmt.Int(7); id != expected) {
        stmt.Reset();  // the column is read before: a reset statement has none
        return absl::DataLossError(absl::StrCat("link ids are not dense: ", id, " where ", expected, " was expected"));
      }
      v1::LinkRecord* l = snapshot.add_links();
      RATSLAM_ASSIGN_OR_RETURN(const uint32_t from, StoredId(stmt.Int(0), "links.from_id"));
      RATSLAM_ASSIGN_OR_RETURN(const uint32_t to, StoredId(stmt.Int(1), "links.to_id"));
      l->set_from(from);
      l->set_to(to);
      l->set_d(stmt.Double(2));
      l->set_heading(stmt.Double(3));
      l->set_facing(stmt.Double(4));
      l->set_dt(stmt.Double(5));
      l->set_kind(stmt.Int(6) == v1::LINK_KIND_LOOP_CLOSURE ? v1::LINK_KIND_LOOP_CLOSURE : v1::LINK_KIND_ODOMETRY);
    }
  }
  {
    RATSLAM_ASSIGN_OR_RETURN(
        Statement stmt,
        db_.Prepare("SELECT id, cells, experience_id, run, distance FROM places WHERE map_id = ?1 ORDER BY id"));
    stmt.Bind(1, map_id);
    for (int64_t expected = 0;; ++expected) {
      RATSLAM_ASSIGN_OR_RETURN(const bool row, stmt.Step());
      if (!row) break;
      if (const int64_t id = stmt.Int(0); id != expected) {
        stmt.Reset();
        return absl::DataLossError(absl::StrCat("place ids are not dense: ", id, " where ", expected, " was expected"));
      }
      v1::PlaceRecord* p = snapshot.add_places();
      const auto cells = stmt.Blob(1);
      p->set_cells(cells.data(), cells.size());
      RATSLAM_ASSIGN_OR_RETURN(const uint32_t experience, StoredId(stmt.Int(2), "places.experience_id"));
      RATSLAM_ASSIGN_OR_RETURN(const uint32_t run, StoredId(stmt.Int(3), "places.run"));
      p->set_experience(experience);
      p->set_run(run);
      p->set_distance(stmt.Double(4));
    }
  }
  absl::StatusOr<std::unique_ptr<Map>> map = Map::FromSnapshot(snapshot);
  // What the store holds should always rebuild: anything else is damage.
  if (!map.ok()) return absl::DataLossError(map.status().message());
  return map;
}

absl::StatusOr<std::unique_ptr<Map>> SqliteMapStore::LoadMap(absl::string_view name) {
  MutexLock lock(&mu_);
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
  MutexLock lock(&mu_);
  RATSLAM_ASSIGN_OR_RETURN(Transaction txn, Transaction::Begin(db_, Transaction::Kind::kRead));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(name));
  if (writers_.contains(map_id)) {
    return absl::FailedPreconditionError(absl::StrCat("map '", name, "' already has a writer"));
  }
  std::array<int64_t, 4> counts{};
  const std::array<const char*, 4> tables = {"templates", "experiences", "links", "places"};
  for (size_t i = 0; i < tables.size(); ++i) {
    RATSLAM_ASSIGN_OR_RETURN(
        counts[i], db_.QueryInt(absl::StrCat("SELECT count(*) FROM ", tables[i], " WHERE map_id = ", map_id)));
  }
  if (counts[0] != int64_t{map.templates().size()} || counts[1] != int64_t{map.graph().size()} ||
      counts[2] != static_cast<int64_t>(map.graph().links().size()) || counts[3] != int64_t{map.places().size()}) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "map '%s' in memory (%d templates, %d experiences, %d links, %d places) is not what the store holds (%d, %d, "
        "%d, %d)",
        std::string(name), map.templates().size(), map.graph().size(), map.graph().links().size(), map.places().size(),
        counts[0], counts[1], counts[2], counts[3]));
  }
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  writers_.insert(map_id);
  return std::unique_ptr<MapWriter>(new SqliteMapWriter(this, map_id, map));
}

void SqliteMapStore::ReleaseWriter(int64_t map_id) {
  MutexLock lock(&mu_);
  writers_.erase(map_id);
}

absl::Status SqliteMapStore::SaveAgentStateLocked(int64_t map_id, uint32_t session_id, const v1::AgentState& state) {
  write_.state_buffer.clear();
  state.AppendToString(&write_.state_buffer);
  write_.upsert_agent_state.Bind(1, map_id)
      .Bind(2, static_cast<int64_t>(session_id))
      .BindBlob(3, absl::string_view(write_.state_buffer));
  RATSLAM_RETURN_IF_ERROR(write_.upsert_agent_state.Run());
  write_.update_session_frames.Bind(1, map_id)
      .Bind(2, static_cast<int64_t>(session_id))
      .Bind(3, static_cast<int64_t>(state.frames()));
  RATSLAM_RETURN_IF_ERROR(write_.update_session_frames.Run());
  if (db_.changes() != 1) {
    return absl::NotFoundError(absl::StrCat("no session ", session_id, " on this map"));
  }
  return absl::OkStatus();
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
  MapStats stats;
  // Rows of this map and of all maps, per table.
  struct Share {
    const char* table;
    uint64_t* count;
    uint64_t* bytes;
  };
  uint64_t agent_states = 0;
  const std::array<Share, 6> shares = {{{"templates", &stats.templates, &stats.template_bytes},
                                        {"experiences", &stats.experiences, &stats.graph_bytes},
                                        {"links", &stats.links, &stats.graph_bytes},
                                        {"places", &stats.places, &stats.place_bytes},
                                        {"sessions", &stats.sessions, &stats.session_bytes},
                                        {"agent_states", &agent_states, &stats.session_bytes}}};
  RATSLAM_ASSIGN_OR_RETURN(
      Statement pages, db_.Prepare("SELECT sum(d.pgsize) FROM dbstat AS d JOIN sqlite_schema AS s ON s.name = d.name "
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
  stats.map_bytes = stats.template_bytes + stats.graph_bytes + stats.place_bytes + stats.session_bytes;
  RATSLAM_ASSIGN_OR_RETURN(
      const int64_t open,
      db_.QueryInt(absl::StrCat("SELECT count(*) FROM sessions WHERE ended_at IS NULL AND map_id = ", map_id)));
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
    const auto blob = stmt.Blob(1);
    const auto state = stmt.Blob(2);
    RATSLAM_RETURN_IF_ERROR(SetStoredThresholds(
        map, absl::string_view(reinterpret_cast<const char*>(blob.data()), blob.size()),
        stmt.IsNull(2) ? std::nullopt
                       : std::optional(absl::string_view(reinterpret_cast<const char*>(state.data()), state.size())),
        stats));
  }
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return stats;
}
}  // namespace sqlite_internal

absl::StatusOr<std::unique_ptr<MapStore>> OpenSqliteMapStore(const std::string& path, const OpenOptions& options) {
  return sqlite_internal::SqliteMapStore::Open(path, options);
}

}  // namespace ratslam::storage
