// The PostgreSQL map store: opening, maps, loading, sessions, statistics and placement.
// The writer, the checks, and export and import are in postgres_map_writer.cc,
// postgres_map_check.cc and postgres_map_transfer.cc; the schema in postgres_schema.cc.
#include "storage/postgres_map_store.h"

#include <unistd.h>

#include <array>
#include <random>
#include <utility>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/field_error.h"
#include "common/status_macros.h"
#include "core/adaptive_thresholds.h"
#include "storage/postgres_map_store_internal.h"

#include "storage/sql_map_rows.h"

namespace ratslam::storage {
namespace postgres_internal {

std::string RandomName() {
  std::random_device device;
  std::array<char, 256> host{};
  gethostname(host.data(), host.size() - 1);
  return absl::StrFormat("%s-%d-%08x", host.data(), getpid(), device());
}

PostgresMapStore::~PostgresMapStore() {
  {
    MutexLock lock(&mu_);
    stopping_ = true;
    stop_cv_.SignalAll();
  }
  if (!renewer_.joinable()) return;  // read-only: never registered
  renewer_.join();
  // Gone cleanly: nothing of this process needs to wait for its lease to pass.
  if (absl::StatusOr<Pool::Handle> conn = pool_.Acquire(); conn.ok()) {
    Params p;
    p.Text(name_);
    (void)(*conn)->Query("DELETE FROM replicas WHERE name = $1", p);
  }
}

absl::Status PostgresMapStore::Start() {
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  if (read_only_) {
    RATSLAM_ASSIGN_OR_RETURN(
        const int64_t version,
        conn->QueryInt("SELECT coalesce((SELECT max(version) FROM ratslam_schema WHERE to_regclass('ratslam_schema') "
                       "IS NOT NULL), 0)"));
    if (version != kPostgresSchemaVersion) {
      return absl::FailedPreconditionError(absl::StrCat("the database has schema version ", version, ", not ",
                                                        kPostgresSchemaVersion,
                                                        ", which a read-only open cannot change"));
    }
    return absl::OkStatus();
  }
  RATSLAM_RETURN_IF_ERROR(Migrate(*conn));
  RATSLAM_RETURN_IF_ERROR(Register(*conn));
  renewer_ = std::thread([this] { RenewLoop(); });
  return absl::OkStatus();
}

absl::StatusOr<MapInfo> PostgresMapStore::CreateMap(absl::string_view name, const RatSlamOptions& options) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  RATSLAM_RETURN_IF_ERROR(ValidateMapName(name));
  RATSLAM_RETURN_IF_ERROR(ValidateOptions(options));
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  const std::string blob = options.SerializeAsString();
  Params p;
  p.Text(name).Bytes(blob);
  RATSLAM_ASSIGN_OR_RETURN(Result r, conn->Query(absl::StrCat("INSERT INTO maps (name, created_at, updated_at, "
                                                              "options) VALUES ($1, ",
                                                              kNow, ", ", kNow,
                                                              ", $2) ON CONFLICT (name) DO NOTHING RETURNING name, "
                                                              "created_at, updated_at, options, NULL::text"),
                                                 p));
  if (r.rows() == 0) return absl::AlreadyExistsError(absl::StrCat("a map named '", name, "' already exists"));
  return ReadMapInfo(r, 0);
}

absl::StatusOr<std::vector<MapInfo>> PostgresMapStore::ListMaps() {
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(
      Result r, conn->Query(absl::StrCat("SELECT ", kMapInfoColumns, " FROM maps m ORDER BY name COLLATE \"C\"")));
  std::vector<MapInfo> maps;
  for (int i = 0; i < r.rows(); ++i) {
    RATSLAM_ASSIGN_OR_RETURN(MapInfo info, ReadMapInfo(r, i));
    maps.push_back(std::move(info));
  }
  return maps;
}

absl::StatusOr<MapInfo> PostgresMapStore::GetMap(absl::string_view name) {
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  Params p;
  p.Text(name);
  RATSLAM_ASSIGN_OR_RETURN(Result r,
                           conn->Query(absl::StrCat("SELECT ", kMapInfoColumns, " FROM maps m WHERE name = $1"), p));
  if (r.rows() == 0) return NotFound(name);
  return ReadMapInfo(r, 0);
}

absl::Status PostgresMapStore::DeleteMap(absl::string_view name) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn, pg::Transaction::Begin(*conn));
  Params p;
  p.Text(name);
  // FOR UPDATE: waits for a commit in flight, and keeps a writer from taking the map.
  RATSLAM_ASSIGN_OR_RETURN(Result r, conn->Query("SELECT id, writer IS NOT NULL AND writer_expires_at > now() FROM "
                                                 "maps WHERE name = $1 FOR UPDATE",
                                                 p));
  if (r.rows() == 0) return NotFound(name);
  if (r.Int(0, 1) != 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("map '", name, "' is open for mapping; close its sessions first"));
  }
  RATSLAM_RETURN_IF_ERROR(DeleteRows(*conn, r.Int(0, 0)));
  return txn.Commit();
}

absl::StatusOr<std::unique_ptr<Map>> PostgresMapStore::LoadMap(absl::string_view name) {
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn,
                           pg::Transaction::Begin(*conn, "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY"));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(*conn, name));
  absl::StatusOr<std::unique_ptr<Map>> map = sql::LoadMapRows(*conn, map_id, name);
  if (!map.ok()) return WithContext(map.status(), absl::StrCat("loading map '", name, "'"));
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return map;
}

absl::StatusOr<OpenedSession> PostgresMapStore::OpenSession(absl::string_view map, absl::string_view client_name,
                                                            SessionMode mode, bool resume, bool write_access) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  if (client_name.size() > 256) return FieldError("client_name", "client_name is longer than 256 bytes");
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn, pg::Transaction::Begin(*conn));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(*conn, map));
  Params p;
  // Session ids are per map: processes opening sessions on one map take turns.
  p.Int(map_id);
  RATSLAM_RETURN_IF_ERROR(conn->Query("SELECT pg_advisory_xact_lock(1, $1::integer)", p).status());
  OpenedSession opened;
  if (resume) {
    p.Clear();
    p.Int(map_id).Text(client_name).Int(static_cast<int64_t>(mode)).Int(write_access ? 1 : 0);
    RATSLAM_ASSIGN_OR_RETURN(Result r, conn->Query("SELECT s.id, a.state FROM sessions s JOIN agent_states a ON "
                                                   "a.map_id = s.map_id AND a.session_id = s.id WHERE s.map_id = $1 "
                                                   "AND s.client_name = $2 AND s.mode = $3 AND s.write_access = $4 "
                                                   "ORDER BY s.id DESC LIMIT 1",
                                                   p));
    if (r.rows() == 1) {
      RATSLAM_ASSIGN_OR_RETURN(opened.session.resumed_from, StoredId(r.Int(0, 0), "sessions.id"));
      const absl::string_view blob = r.Bytes(0, 1);
      v1::AgentState state;
      if (!state.ParseFromArray(blob.data(), static_cast<int>(blob.size()))) {
        return absl::DataLossError(
            absl::StrCat("the saved agent state of session ", r.Int(0, 0), " of map '", map, "' does not parse"));
      }
      opened.resume_state = std::move(state);
    }
  }
  p.Clear();
  p.Int(map_id).Text(client_name).Int(static_cast<int64_t>(mode)).Optional(opened.session.resumed_from);
  p.Int(write_access ? 1 : 0).Text(name_);
  RATSLAM_ASSIGN_OR_RETURN(
      Result r, conn->Query(absl::StrCat("INSERT INTO sessions (map_id, id, client_name, mode, started_at, "
                                         "resumed_from, write_access, holder) VALUES ($1, (SELECT coalesce(max(id), "
                                         "0) + 1 FROM sessions WHERE map_id = $1), $2, $3, ",
                                         kNow, ", $4, $5, $6) RETURNING id, started_at"),
                            p));
  RATSLAM_ASSIGN_OR_RETURN(opened.session.id, StoredId(r.Int(0, 0), "sessions.id"));
  opened.session.started_at = r.Text(0, 1);
  opened.session.client_name = std::string(client_name);
  opened.session.mode = mode;
  opened.session.write_access = write_access;
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return opened;
}

absl::Status PostgresMapStore::CloseSession(absl::string_view map, uint32_t session_id,
                                            const v1::AgentState* final_state, bool cleanly) {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn, pg::Transaction::Begin(*conn));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(*conn, map));
  Params p;
  p.Int(map_id).Int(session_id).Int(cleanly ? 1 : 0);
  RATSLAM_ASSIGN_OR_RETURN(Result closed,
                           conn->Query(absl::StrCat("UPDATE sessions SET ended_at = ", kNow,
                                                    ", closed_cleanly = $3, holder = NULL WHERE map_id = $1 AND id = "
                                                    "$2 AND ended_at IS NULL"),
                                       p));
  if (closed.affected() != 1) {
    p.Clear();
    p.Int(map_id).Int(session_id);
    RATSLAM_ASSIGN_OR_RETURN(const int64_t exists,
                             conn->QueryInt("SELECT count(*) FROM sessions WHERE map_id = $1 AND id = $2", p));
    if (exists == 0) return absl::NotFoundError(absl::StrCat("no session ", session_id, " on map '", map, "'"));
    return absl::FailedPreconditionError(absl::StrCat("session ", session_id, " of map '", map, "' is already closed"));
  }
  if (final_state != nullptr) {
    std::string buffer;
    RATSLAM_RETURN_IF_ERROR(sql::SaveAgentState(*conn, map_id, session_id, *final_state, buffer));
  }
  return txn.Commit();
}

absl::StatusOr<std::vector<SessionInfo>> PostgresMapStore::ListSessions(absl::string_view map) {
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(*conn, map));
  Params p;
  p.Int(map_id);
  RATSLAM_ASSIGN_OR_RETURN(
      Result r, conn->Query("SELECT s.id, s.client_name, s.mode, s.started_at, s.ended_at, s.closed_cleanly, "
                            "s.frames, s.resumed_from, a.session_id IS NOT NULL, s.write_access FROM sessions s LEFT "
                            "JOIN agent_states a ON a.map_id = s.map_id AND a.session_id = s.id WHERE s.map_id = $1 "
                            "ORDER BY s.id",
                            p));
  std::vector<SessionInfo> sessions;
  for (int i = 0; i < r.rows(); ++i) {
    SessionInfo& s = sessions.emplace_back();
    RATSLAM_ASSIGN_OR_RETURN(s.id, StoredId(r.Int(i, 0), "sessions.id"));
    s.client_name = r.Text(i, 1);
    s.mode = SessionModeFromInt(r.Int(i, 2));
    s.started_at = r.Text(i, 3);
    if (!r.IsNull(i, 4)) s.ended_at = r.Text(i, 4);
    s.closed_cleanly = r.Int(i, 5) != 0;
    s.frames = static_cast<uint64_t>(r.Int(i, 6));
    if (!r.IsNull(i, 7)) {
      RATSLAM_ASSIGN_OR_RETURN(s.resumed_from, StoredId(r.Int(i, 7), "sessions.resumed_from"));
    }
    s.has_agent_state = r.Int(i, 8) != 0;
    s.write_access = r.Int(i, 9) != 0;
  }
  return sessions;
}

absl::StatusOr<int> PostgresMapStore::EndAbandonedSessions() {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  Params p;
  p.Text(name_);
  RATSLAM_ASSIGN_OR_RETURN(
      Result r, conn->Query(absl::StrCat("UPDATE sessions SET ended_at = ", kNow,
                                         ", closed_cleanly = 0, holder = NULL WHERE ended_at IS NULL AND (holder IS "
                                         "NULL OR holder = $1 OR holder NOT IN (SELECT name FROM replicas WHERE "
                                         "expires_at > now()))"),
                            p));
  return static_cast<int>(r.affected());
}

absl::StatusOr<MapStats> PostgresMapStore::GetStats(absl::string_view map) {
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_ASSIGN_OR_RETURN(pg::Transaction txn,
                           pg::Transaction::Begin(*conn, "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY"));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t map_id, MapId(*conn, map));
  // A table's pages, indexes and TOAST included.
  auto table_bytes = [&](absl::string_view table) {
    return conn->SelectInt("SELECT pg_total_relation_size(CAST(CAST(?1 AS text) AS regclass))", {sql::Text{table}});
  };
  RATSLAM_ASSIGN_OR_RETURN(MapStats stats, sql::ReadMapStats(*conn, map_id, map, table_bytes));
  RATSLAM_ASSIGN_OR_RETURN(const int64_t database, conn->QueryInt("SELECT pg_database_size(current_database())"));
  stats.database_bytes = static_cast<uint64_t>(database);
  RATSLAM_RETURN_IF_ERROR(txn.Commit());
  return stats;
}

void PostgresMapStore::Advertise(const std::string& address) {
  {
    MutexLock lock(&mu_);
    address_ = address;
  }
  (void)Renew();  // the renewer retries
}

absl::StatusOr<std::optional<std::string>> PostgresMapStore::PlaceWriter(absl::string_view name, bool place) {
  if (read_only_) return std::nullopt;  // OpenWriter says why not
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  Params p;
  p.Text(name).Text(name_);
  // The live holder of the map's lease, when another process holds it, and where it serves.
  RATSLAM_ASSIGN_OR_RETURN(
      Result holder,
      conn->Query("SELECT r.address FROM maps m JOIN replicas r ON r.name = m.writer AND r.expires_at > now() "
                  "WHERE m.name = $1 AND m.writer <> $2 AND m.writer_expires_at > now() AND r.address IS NOT NULL",
                  p));
  if (holder.rows() == 1) return holder.Text(0, 0);
  if (!place) return std::nullopt;
  // How many maps each live process that takes maps writes now (this one, without an
  // address yet, too), the least busy first.
  p.Clear();
  p.Text(name_);
  RATSLAM_ASSIGN_OR_RETURN(
      Result replicas,
      conn->Query("SELECT r.name, r.address, (SELECT count(*) FROM maps m WHERE m.writer = r.name AND "
                  "m.writer_expires_at > now()) AS writes FROM replicas r WHERE r.expires_at > now() AND NOT "
                  "r.draining AND (r.address IS NOT NULL OR r.name = $1) ORDER BY writes, r.name",
                  p));
  int64_t total = 1, own = -1;  // the map to place counts
  for (int i = 0; i < replicas.rows(); ++i) {
    total += replicas.Int(i, 2);
    if (replicas.Text(i, 0) == name_) own = replicas.Int(i, 2);
  }
  if (replicas.rows() == 0) return std::nullopt;
  if (own < 0) return replicas.Text(0, 1);  // withdrawn, or its registration lapsed
  const int64_t share = (total + replicas.rows() - 1) / replicas.rows();
  if (own + 1 <= share || replicas.Text(0, 0) == name_) return std::nullopt;
  return replicas.Text(0, 1);
}

absl::Status PostgresMapStore::Withdraw() {
  if (read_only_) return absl::OkStatus();
  {
    MutexLock lock(&mu_);
    withdrawn_ = true;  // every registration from now on says so
  }
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  return Register(*conn);
}

absl::Status PostgresMapStore::Vacuum() {
  RATSLAM_RETURN_IF_ERROR(RequireWritable());
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  return conn->Exec("VACUUM (ANALYZE) maps, sessions, agent_states, templates, experiences, links, places");
}

absl::Status PostgresMapStore::RequireWritable() const {
  if (!read_only_) return absl::OkStatus();
  return absl::FailedPreconditionError(absl::StrCat(RedactUri(options_.uri()), " was opened read-only"));
}

absl::Status PostgresMapStore::NotFound(absl::string_view name) const {
  return absl::NotFoundError(absl::StrCat("no map named '", name, "' in ", RedactUri(options_.uri())));
}

absl::StatusOr<int64_t> PostgresMapStore::MapId(Connection& conn, absl::string_view name) {
  Params p;
  p.Text(name);
  RATSLAM_ASSIGN_OR_RETURN(Result r, conn.Query("SELECT id FROM maps WHERE name = $1", p));
  if (r.rows() == 0) return NotFound(name);
  return r.Int(0, 0);
}

absl::StatusOr<MapInfo> PostgresMapStore::ReadMapInfo(const Result& r, int row) const {
  MapInfo info;
  info.name = r.Text(row, 0);
  info.created_at = r.Text(row, 1);
  info.updated_at = r.Text(row, 2);
  const absl::string_view blob = r.Bytes(row, 3);
  if (!info.options.ParseFromArray(blob.data(), static_cast<int>(blob.size()))) {
    return absl::DataLossError(absl::StrCat("map '", info.name, "': its options do not parse"));
  }
  if (!r.IsNull(row, 4)) info.writer_address = r.Text(row, 4);
  return info;
}

absl::Status PostgresMapStore::DeleteRows(Connection& conn, int64_t map_id) {
  Params p;
  p.Int(map_id);
  // Children before parents, so that every foreign key holds after each statement.
  for (const char* table : {"places", "links", "experiences", "templates", "agent_states", "sessions", "maps"}) {
    RATSLAM_RETURN_IF_ERROR(conn.Query(absl::StrCat("DELETE FROM ", table, " WHERE ",
                                                    absl::string_view(table) == "maps" ? "id" : "map_id", " = $1"),
                                       p)
                                .status());
  }
  return absl::OkStatus();
}

absl::Status PostgresMapStore::Register(Connection& conn) {
  std::string address;
  bool withdrawn = false;
  {
    MutexLock lock(&mu_);
    address = address_;
    withdrawn = withdrawn_;
  }
  Params p;
  p.Text(name_).Int(absl::ToInt64Milliseconds(lease_));
  if (address.empty()) {
    p.Null();
  } else {
    p.Text(address);
  }
  p.Bool(withdrawn);
  return conn
      .Query(
          "INSERT INTO replicas (name, expires_at, address, draining) VALUES ($1, now() + $2 * interval '1 "
          "millisecond', $3::text, $4) ON CONFLICT (name) DO UPDATE SET expires_at = excluded.expires_at, address = "
          "excluded.address, draining = excluded.draining",
          p)
      .status();
}

void PostgresMapStore::RenewLoop() {
  for (;;) {
    {
      MutexLock lock(&mu_);
      if (!stopping_) stop_cv_.WaitWithTimeout(&mu_, lease_ / 3);
      if (stopping_) return;
    }
    (void)Renew();
  }
}

absl::Status PostgresMapStore::Renew() {
  RATSLAM_ASSIGN_OR_RETURN(Pool::Handle conn, pool_.Acquire());
  RATSLAM_RETURN_IF_ERROR(Register(*conn));
  // The leases of the maps this process writes; any other it holds (a release that could
  // not reach the database) it lets go of now.
  std::string writing = "{";
  {
    MutexLock lock(&mu_);
    for (const int64_t id : writing_) absl::StrAppend(&writing, writing.size() > 1 ? "," : "", id);
  }
  writing += "}";
  Params p;
  p.Text(name_).Int(absl::ToInt64Milliseconds(lease_)).Text(writing);
  RATSLAM_RETURN_IF_ERROR(conn->Query("UPDATE maps SET writer_expires_at = CASE WHEN id = ANY($3::text::bigint[]) "
                                      "THEN now() + $2 * interval '1 millisecond' END, writer = CASE WHEN id = "
                                      "ANY($3::text::bigint[]) THEN writer END WHERE writer = $1",
                                      p)
                              .status());
  // The sessions of processes that died are ended for them, not cleanly, by whichever
  // process notices first.
  static const std::string end_orphans =
      absl::StrCat("UPDATE sessions SET ended_at = ", kNow,
                   ", closed_cleanly = 0, holder = NULL WHERE ended_at IS NULL AND holder IS NOT NULL AND holder NOT "
                   "IN (SELECT name FROM replicas WHERE expires_at > now())");
  return conn->Query(end_orphans).status();
}

}  // namespace postgres_internal

bool HavePostgresMapStore() { return true; }

absl::StatusOr<std::unique_ptr<MapStore>> OpenPostgresMapStore(const v1::PostgresqlOptions& options,
                                                               const std::string& name, bool read_only) {
  RATSLAM_RETURN_IF_ERROR(ValidatePostgresqlOptions(options));
  pg::ConnectOptions connect;
  connect.connect_timeout = absl::Milliseconds(options.connect_timeout_ms());
  connect.statement_timeout = absl::Milliseconds(options.statement_timeout_ms());
  // A connection to a server that vanished is given up within the lease: by then the
  // maps it wrote may belong to another process anyway.
  connect.dead_peer_timeout = absl::Milliseconds(options.writer_lease_ms());
  // A process paused in the middle of a commit holds the map's row share-locked: the
  // server ends its connection within the lease, so that another can take the map over.
  connect.idle_in_transaction_timeout = absl::Milliseconds(options.writer_lease_ms());
  auto store = std::make_unique<postgres_internal::PostgresMapStore>(
      options, name.empty() ? postgres_internal::RandomName() : name, read_only, std::move(connect));
  RATSLAM_RETURN_IF_ERROR(store->Start());
  return std::unique_ptr<MapStore>(std::move(store));
}

}  // namespace ratslam::storage
