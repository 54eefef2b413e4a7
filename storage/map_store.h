// The map store: maps (landmark templates, the experience graph, the options they were
// built with) and the sessions that mapped or localised on them, kept across processes.
//
// Durability contract (docs/storage.md): MapWriter::Commit returns only after everything
// the recorded frames created is committed, so a caller that reports a frame's result
// after Commit never reports a landmark, experience or link that a crash can take back.
// Relaxed experience poses and agent states are written at checkpoints and when a session
// closes.
#ifndef RATSLAM_STORAGE_MAP_STORE_H_
#define RATSLAM_STORAGE_MAP_STORE_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "core/engine.h"
#include "core/map.h"
#include "core/options.h"
#include "ratslam/v1/state.pb.h"

namespace ratslam::storage {

enum class SessionMode { kMapping = 1, kLocalization = 2 };
const char* SessionModeName(SessionMode mode);

struct MapInfo {
  std::string name;
  std::string created_at;  // ISO 8601, UTC
  std::string updated_at;  // the last checkpoint (or close) after the map changed
  RatSlamOptions options;  // the snapshot the map was created with
  // For a store several servers share: the address where the server writing the map now
  // serves it; empty while none does, and always for a store of one process.
  std::string writer_address;
};

struct SessionInfo {
  uint32_t id = 0;  // per map, from 1
  std::string client_name;
  SessionMode mode = SessionMode::kMapping;
  std::string started_at;
  std::optional<std::string> ended_at;  // unset while open (or if its process died)
  bool closed_cleanly = false;
  uint64_t frames = 0;                   // as of its last checkpoint
  std::optional<uint32_t> resumed_from;  // the session whose agent state it continued
  bool has_agent_state = false;
  bool write_access = true;  // opened by a client that may write (not the read-only token)
};

struct OpenedSession {
  SessionInfo session;
  // When resuming: the agent state to continue from (AgentFromState).
  std::optional<v1::AgentState> resume_state;
};

// Sizes of one map. Row counts are exact; byte figures are the map's share of each
// table's pages on disk, indexes included.
struct MapStats {
  uint64_t templates = 0, experiences = 0, links = 0, places = 0, sessions = 0, open_sessions = 0;
  uint64_t template_bytes = 0;  // templates table and its index
  uint64_t graph_bytes = 0;     // experiences and links, with their indexes
  uint64_t place_bytes = 0;     // the place index
  uint64_t session_bytes = 0;   // sessions and saved agent states
  uint64_t map_bytes = 0;       // the four above together
  uint64_t database_bytes = 0;  // the whole database, every map and its logs
  std::string last_update;
  // The landmark thresholds as stored: the options' fixed ones, or an adaptive map's as of
  // its last checkpoint, with the number of distances they were calibrated from.
  Thresholds thresholds;
  bool adaptive_thresholds = false;
  uint64_t threshold_samples = 0;
};

struct CheckReport {
  int maps = 0;
  std::vector<std::string> problems;  // empty when everything holds
  bool ok() const { return problems.empty(); }
};

struct ImportOptions {
  // The map to take from the source file; may be empty when the file holds one map.
  std::string source_map;
  // The name it gets here; empty keeps its name.
  std::string as_name;
  // Replace a map of that name here instead of failing with AlreadyExists.
  bool replace = false;
  // How long each step on the file's bytes may take: its checks, and the copy with its
  // checks (DeadlineExceeded after, nothing imported). The store is locked only for the
  // copy.
  absl::Duration timeout = absl::InfiniteDuration();
  // Polled while it runs; true stops it (Cancelled, nothing imported).
  std::function<bool()> cancelled = nullptr;
  // When set, the map's options must pass it too (a server's caps on what a map costs).
  std::function<absl::Status(const RatSlamOptions&)> check_options = nullptr;
};

// One agent's state to save at a checkpoint.
struct SessionCheckpoint {
  uint32_t session_id = 0;
  const v1::AgentState* state = nullptr;
};

// Writes one map's changes. One writer per map at a time, used by that map's single
// worker; the store must outlive it.
class MapWriter {
 public:
  virtual ~MapWriter() = default;

  // Notes which session and frame (0-based, the session's own count) produced `result`,
  // so that what it created is stored with its provenance. Localisation results create
  // nothing and need no record.
  virtual void Record(uint32_t session_id, uint64_t frame, const FrameResult& result) = 0;

  // Writes every template, experience and link `map` gained since the last commit, in one
  // transaction. On failure nothing of it is written, the error says why
  // (ResourceExhausted when the disk is full), and the next Commit retries all of it.
  virtual absl::Status Commit(const Map& map) = 0;

  // Commit, plus the experience poses that moved since they were last written and the
  // given sessions' agent states, in one transaction.
  virtual absl::Status Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) = 0;
  // Commit, plus the given sessions' agent states (no poses), in one transaction: what a
  // resume needs, at the cost of a few rows.
  virtual absl::Status SaveStates(const Map& map, std::span<const SessionCheckpoint> sessions) = 0;
};

class MapStore {
 public:
  virtual ~MapStore() = default;

  // Map names are 1 to 128 characters of [A-Za-z0-9._-], not starting with '.' or '-'.
  // InvalidArgument for others, AlreadyExists for a name in use; `options` must be valid.
  virtual absl::StatusOr<MapInfo> CreateMap(absl::string_view name, const RatSlamOptions& options) = 0;
  virtual absl::StatusOr<std::vector<MapInfo>> ListMaps() = 0;
  // NotFound for an unknown name (everywhere below as well).
  virtual absl::StatusOr<MapInfo> GetMap(absl::string_view name) = 0;
  // Deletes the map and everything of it; FailedPrecondition while a writer has it open.
  virtual absl::Status DeleteMap(absl::string_view name) = 0;

  // The map as last committed, in memory. Experience poses are those of the last
  // checkpoint, or of creation for experiences made since.
  virtual absl::StatusOr<std::unique_ptr<Map>> LoadMap(absl::string_view name) = 0;

  // A writer for `map`, which must hold exactly what the store holds (as LoadMap returned
  // it, or a new empty map): FailedPrecondition otherwise, or when a writer is open.
  virtual absl::StatusOr<std::unique_ptr<MapWriter>> OpenWriter(absl::string_view name, const Map& map) = 0;

  // Starts a session for a client that may write or not (`write_access`; a localisation
  // session may be either). With `resume`, its agent continues the last saved state of
  // the latest earlier session of the same client name on this map, in the same mode and
  // with the same access (none when there is none): client names are not secret, and a
  // read-only client must not choose what a writing one continues from.
  virtual absl::StatusOr<OpenedSession> OpenSession(absl::string_view map, absl::string_view client_name,
                                                    SessionMode mode, bool resume, bool write_access) = 0;
  // Ends a session, saving `final_state` (if given) for a later resume. `cleanly` is false
  // for a session whose client vanished or whose stream failed.
  virtual absl::Status CloseSession(absl::string_view map, uint32_t session_id, const v1::AgentState* final_state,
                                    bool cleanly) = 0;
  virtual absl::StatusOr<std::vector<SessionInfo>> ListSessions(absl::string_view map) = 0;
  // Marks every session still open as ended, not cleanly (for a server starting after a
  // crash: their processes are gone). Returns how many.
  virtual absl::StatusOr<int> EndAbandonedSessions() = 0;

  virtual absl::StatusOr<MapStats> GetStats(absl::string_view map) = 0;

  // Writes the map, its sessions and their agent states as a standalone database at
  // `path` (in the SQLite store's file format, whatever the store), which must not exist
  // (AlreadyExists). The file appears whole or not at all.
  virtual absl::Status ExportMap(absl::string_view map, const std::string& path) = 0;
  // Copies a map from the database at `path` into this one, in one transaction. The file
  // is untrusted: it must be a map database of exactly the current schema (no view or
  // trigger) whose pages and references check out before the store is locked, and the
  // copied map must pass every check of Check() before it becomes visible; InvalidArgument
  // saying why otherwise. Sessions it holds that never ended are ended (not cleanly).
  virtual absl::StatusOr<MapInfo> ImportMap(const std::string& path, const ImportOptions& options) = 0;

  // The database's own checks where it has them (its pages, its references), and the
  // invariants of every map (sql_map_rows.h says them for the SQL stores): ids dense,
  // every link's ends and every experience's template present, templates of the map's
  // size, options and agent states that parse and fit, and a map that rebuilds.
  virtual absl::StatusOr<CheckReport> Check() = 0;

  // Gives back the space deleted maps left, where the database does not do it by itself.
  virtual absl::Status Vacuum() = 0;

  // For stores that several servers share: the address (HOST:PORT) where this process
  // serves its maps, for the others to forward a map's calls to its writer (see
  // OwnerAddress). The others ignore it.
  virtual void Advertise(const std::string& address) { (void)address; }

  // For stores that several servers share: where `name`, not loaded here, is to be
  // written. None for here (the others ignore it: always here); else the address of the
  // process that holds its lease or, with `place`, of a less busy live process that should
  // take the free map, because each takes one only while it writes no more than its share
  // (the maps written, this one counted, over the processes not withdrawn).
  virtual absl::StatusOr<std::optional<std::string>> PlaceWriter(absl::string_view name, bool place) {
    (void)name;
    (void)place;
    return std::nullopt;
  }

  // For stores that several servers share: this process is stopping, and the others are
  // to place no more maps on it. The others ignore it.
  virtual absl::Status Withdraw() { return absl::OkStatus(); }
};

// When OpenWriter fails because another process writes the map, a shared store says where
// that process serves it: the status carries its advertised address as a payload.
inline constexpr char kOwnerAddressPayload[] = "type.googleapis.com/ratslam.v1.OwnerAddress";
std::optional<std::string> OwnerAddress(const absl::Status& status);

// The thresholds GetStats reports for a map stored with `options` (serialized) and, for an
// adaptive map, its threshold state (serialized; none before its first checkpoint): the
// options' fixed ones, or an adaptive map's recomputed from its samples, as loading the map
// would. Sets stats.thresholds, adaptive_thresholds and threshold_samples; DataLoss naming
// `map` when either does not parse.
absl::Status SetStoredThresholds(absl::string_view map, absl::string_view options,
                                 std::optional<absl::string_view> adaptive_state, MapStats& stats);

// An id read back from a store's integer column: DataLoss naming `column` unless it is a
// uint32 (a damaged or hostile file could hold 2^32, which a cast would read as 0).
absl::StatusOr<uint32_t> StoredId(int64_t value, absl::string_view column);

// How an export ends: with `status` OK, the file built at `partial` becomes `path` (one
// rename, so that it appears whole or not at all); otherwise `partial` goes, and the
// status says which map and file it was about.
absl::Status FinishExport(absl::Status status, const std::string& partial, const std::string& path,
                          absl::string_view map);

// `status` with `context` before its message; OK stays OK.
absl::Status WithContext(const absl::Status& status, absl::string_view context);

// A session's mode as the stores keep it, an integer column (anything else: mapping).
SessionMode SessionModeFromInt(int64_t value);

// "812 B", "40.2 KiB", "85.7 MiB": sizes for people.
std::string FormatBytes(uint64_t bytes);

// For a map mapped before places existed: lays the places its graph can rebuild
// (Map::RebuildPlaces) and stores them at a checkpoint. No server may have the map loaded
// (a SQLite store cannot tell, and that server would go on without them, then write
// places under the same ids). Returns how many; FailedPrecondition, naming the map, where
// Map::RebuildPlaces says why not.
absl::StatusOr<uint32_t> RebuildPlaceIndex(MapStore& store, absl::string_view name);

// InvalidArgument unless `name` is a valid map name (see CreateMap).
absl::Status ValidateMapName(absl::string_view name);

// The AlreadyExists of an import (without replace) onto a map name that is taken, the same
// from every store.
absl::Status ImportNameTaken(absl::string_view name);

}  // namespace ratslam::storage

#endif  // RATSLAM_STORAGE_MAP_STORE_H_
