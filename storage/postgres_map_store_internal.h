// What the PostgreSQL store's files share (storage/postgres_map_store.h is its interface):
// the store and its writer, declared here and defined along their seams, as the SQLite
// store's are: postgres_map_store.cc (opening, maps, loading, sessions, statistics,
// placement), postgres_map_writer.cc (the writer lease and commits), postgres_map_check.cc
// (checks), postgres_map_transfer.cc (export and import in the SQLite file format) and
// postgres_schema.cc (the schema and its migrations).
#ifndef RATSLAM_STORAGE_POSTGRES_MAP_STORE_INTERNAL_H_
#define RATSLAM_STORAGE_POSTGRES_MAP_STORE_INTERNAL_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "absl/container/flat_hash_set.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/mutex.h"
#include "common/status_macros.h"
#include "ratslam/v1/store.pb.h"
#include "storage/map_delta.h"
#include "storage/map_store.h"
#include "storage/postgres.h"
#include "storage/postgres_map_store.h"

namespace ratslam::storage::postgres_internal {

using pg::Connection;
using pg::Params;
using pg::Result;

inline constexpr absl::string_view kNow = pg::kPostgresNow;

// What a MapInfo holds, from `maps m`: the writer's address while its lease and
// registration are live.
inline constexpr char kMapInfoColumns[] =
    "m.name, m.created_at, m.updated_at, m.options, (SELECT r.address FROM replicas r WHERE r.name = m.writer AND "
    "m.writer_expires_at > now() AND r.expires_at > now())";

// The schema this build writes (postgres_schema.cc holds its migrations).
inline constexpr int kPostgresSchemaVersion = 4;

// Creates or migrates the schema to kPostgresSchemaVersion, in one transaction under an
// advisory lock; FailedPrecondition for a newer one.
absl::Status Migrate(Connection& conn);

// This process's name in the database when none is given: host, pid and a random part.
std::string RandomName();

// ---------------------------------------------------------------------------------------
// Connections

// Up to `size` connections, opened when first needed; one that broke (the server
// restarted) is dropped when returned, and the next call opens a fresh one.
class Pool {
 public:
  Pool(std::string uri, pg::ConnectOptions options, int size, absl::Duration wait)
      : uri_(std::move(uri)), options_(std::move(options)), size_(size), wait_(wait) {}

  class Handle {
   public:
    Handle(Pool* pool, std::unique_ptr<Connection> conn) : pool_(pool), conn_(std::move(conn)) {}
    Handle(Handle&& other) noexcept = default;
    Handle& operator=(Handle&&) = delete;
    ~Handle() {
      if (conn_ != nullptr) pool_->Release(std::move(conn_));
    }
    Connection& operator*() { return *conn_; }
    Connection* operator->() { return conn_.get(); }

   private:
    Pool* pool_;
    std::unique_ptr<Connection> conn_;
  };

  absl::StatusOr<Handle> Acquire() {
    {
      MutexLock lock(&mu_);
      const absl::Time deadline = absl::Now() + wait_;
      while (idle_.empty() && open_ >= size_) {
        if (!cv_.WaitWithTimeout(&mu_, deadline - absl::Now()) && absl::Now() >= deadline) {
          return absl::UnavailableError(
              absl::StrCat("all ", size_, " connections to PostgreSQL are busy (store.postgresql.pool_size)"));
        }
      }
      if (!idle_.empty()) {
        std::unique_ptr<Connection> conn = std::move(idle_.back());
        idle_.pop_back();
        return Handle(this, std::move(conn));
      }
      ++open_;
    }
    absl::StatusOr<std::unique_ptr<Connection>> conn = Connection::Open(uri_, options_);
    if (!conn.ok()) {
      MutexLock lock(&mu_);
      --open_;
      cv_.Signal();
      return conn.status();
    }
    return Handle(this, *std::move(conn));
  }

 private:
  void Release(std::unique_ptr<Connection> conn) {
    MutexLock lock(&mu_);
    if (conn->healthy() && !conn->in_transaction()) {
      idle_.push_back(std::move(conn));
    } else {
      --open_;
    }
    cv_.Signal();
  }

  const std::string uri_;
  const pg::ConnectOptions options_;
  const int size_;
  const absl::Duration wait_;
  Mutex mu_;
  CondVar cv_;
  std::vector<std::unique_ptr<Connection>> idle_ ABSL_GUARDED_BY(mu_);
  int open_ ABSL_GUARDED_BY(mu_) = 0;
};

class PostgresMapStore;

// ---------------------------------------------------------------------------------------
// The writer

class PostgresMapWriter final : public MapWriter {
 public:
  PostgresMapWriter(PostgresMapStore* store, std::string name, int64_t map_id, int64_t epoch, const Map& map)
      : store_(store), name_(std::move(name)), map_id_(map_id), epoch_(epoch), delta_(map) {}
  ~PostgresMapWriter() override;

  void Record(uint32_t session_id, uint64_t frame, const FrameResult& result) override {
    delta_.Record(session_id, frame, result);
  }
  absl::Status Commit(const Map& map) override { return Write(map, {}, false); }
  absl::Status Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) override {
    return Write(map, sessions, true);
  }
  absl::Status SaveStates(const Map& map, std::span<const SessionCheckpoint> sessions) override {
    return Write(map, sessions, false);
  }

 private:
  absl::Status Write(const Map& map, std::span<const SessionCheckpoint> sessions, bool poses);

  PostgresMapStore* const store_;
  const std::string name_;
  const int64_t map_id_;
  const int64_t epoch_;  // the lease's fencing token
  MapDelta delta_;
  std::string state_buffer_;  // an agent state, serialized
};

// ---------------------------------------------------------------------------------------
// The store

class PostgresMapStore final : public MapStore {
 public:
  PostgresMapStore(v1::PostgresqlOptions options, std::string name, bool read_only, pg::ConnectOptions connect)
      : options_(std::move(options)),
        name_(std::move(name)),
        read_only_(read_only),
        lease_(absl::Milliseconds(options_.writer_lease_ms())),
        pool_(options_.uri(), std::move(connect), static_cast<int>(options_.pool_size()),
              absl::Milliseconds(options_.connect_timeout_ms())) {}

  ~PostgresMapStore() override;
  absl::Status Start();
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

  // Ends the sessions of this process (a restart under the same name) and of processes
  // whose registration expired: those of live processes are theirs.
  absl::StatusOr<int> EndAbandonedSessions() override;
  absl::StatusOr<MapStats> GetStats(absl::string_view map) override;
  absl::Status ExportMap(absl::string_view map, const std::string& path) override;
  absl::StatusOr<MapInfo> ImportMap(const std::string& path, const ImportOptions& options) override;
  absl::StatusOr<CheckReport> Check() override;
  void Advertise(const std::string& address) override;
  absl::StatusOr<std::optional<std::string>> PlaceWriter(absl::string_view name, bool place) override;
  absl::Status Withdraw() override;

  // PostgreSQL reclaims space itself (autovacuum); an explicit VACUUM of the map tables.
  absl::Status Vacuum() override;

 private:
  friend class PostgresMapWriter;

  absl::Status RequireWritable() const;
  absl::Status NotFound(absl::string_view name) const;
  absl::StatusOr<int64_t> MapId(Connection& conn, absl::string_view name);
  absl::StatusOr<MapInfo> ReadMapInfo(const Result& r, int row) const;
  static absl::Status DeleteRows(Connection& conn, int64_t map_id);
  absl::Status Register(Connection& conn);

  // Every third of the lease: this process is alive, and so are its writers' leases. A
  // process that stops (SIGSTOP, a long pause) stops renewing, so its leases pass.
  void RenewLoop();
  absl::Status Renew();
  void ReleaseWriter(int64_t map_id, int64_t epoch);

  const v1::PostgresqlOptions options_;
  const std::string name_;
  const bool read_only_;
  const absl::Duration lease_;
  Pool pool_;
  Mutex mu_;
  CondVar stop_cv_;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::string address_ ABSL_GUARDED_BY(mu_);  // advertised, HOST:PORT
  bool withdrawn_ ABSL_GUARDED_BY(mu_) = false;
  absl::flat_hash_set<int64_t> writing_ ABSL_GUARDED_BY(mu_);  // the ids of the maps with a writer here
  std::thread renewer_;
};

}  // namespace ratslam::storage::postgres_internal

#endif  // RATSLAM_STORAGE_POSTGRES_MAP_STORE_INTERNAL_H_
