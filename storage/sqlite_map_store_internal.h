// The SQLite map store's own classes, shared by its files and by nothing else:
//   sqlite_map_store.cc     opening, maps, loading, sessions, statistics;
//   sqlite_map_writer.cc    the writer (commits and checkpoints);
//   sqlite_map_transfer.cc  export and import;
//   sqlite_map_check.cc     checks and maintenance.
// Users of the store include storage/sqlite_map_store.h.
#ifndef RATSLAM_STORAGE_SQLITE_MAP_STORE_INTERNAL_H_
#define RATSLAM_STORAGE_SQLITE_MAP_STORE_INTERNAL_H_

#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "common/mutex.h"
#include "storage/map_delta.h"
#include "storage/map_store.h"
#include "storage/sqlite.h"
#include "storage/sqlite_map_store.h"

namespace ratslam::storage::sqlite_internal {

// SQL for the current time, as every timestamp column holds it.
inline constexpr absl::string_view kNow = kSqliteNow;

class SqliteMapStore;

// Writes one map's changes (what MapDelta says is new) on the store's connection, under
// the store's lock.
class SqliteMapWriter final : public MapWriter {
 public:
  SqliteMapWriter(SqliteMapStore* store, int64_t map_id, const Map& map);
  ~SqliteMapWriter() override;

  void Record(uint32_t session_id, uint64_t frame, const FrameResult& result) override;
  absl::Status Commit(const Map& map) override;
  absl::Status Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) override;
  absl::Status SaveStates(const Map& map, std::span<const SessionCheckpoint> sessions) override;

 private:
  // One transaction: new elements; with `poses`, moved and solved poses and the adaptive
  // thresholds' state; `sessions`' agent states.
  absl::Status Write(const Map& map, std::span<const SessionCheckpoint> sessions, bool poses);

  SqliteMapStore* const store_;
  const int64_t map_id_;
  MapDelta delta_;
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

 private:
  friend class SqliteMapWriter;

  SqliteMapStore(std::string path, OpenOptions options, Database db)
      : path_(std::move(path)), options_(std::move(options)), db_(std::move(db)) {}

  absl::Status RequireWritable() const;
  // The id of map `name`: NotFound naming it otherwise.
  absl::StatusOr<int64_t> MapId(absl::string_view name) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<MapInfo> ReadMapInfo(Statement& stmt) const;
  absl::Status DeleteRowsLocked(int64_t map_id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status SaveAgentStateLocked(int64_t map_id, uint32_t session_id, const v1::AgentState& state)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // For SqliteMapWriter's destructor.
  void ReleaseWriter(int64_t map_id) ABSL_LOCKS_EXCLUDED(mu_);

  const std::string path_;
  const OpenOptions options_;
  Mutex mu_;
  Database db_ ABSL_GUARDED_BY(mu_);
  absl::flat_hash_set<int64_t> writers_ ABSL_GUARDED_BY(mu_);  // maps with a live writer
  std::string state_buffer_ ABSL_GUARDED_BY(mu_);              // an agent state, serialized
};

}  // namespace ratslam::storage::sqlite_internal

#endif  // RATSLAM_STORAGE_SQLITE_MAP_STORE_INTERNAL_H_
