#include "storage/memory_map_store.h"

#include <algorithm>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/field_error.h"
#include "common/mutex.h"
#include "common/status_macros.h"
#include "core/adaptive_thresholds.h"
#include "core/local_view.h"

namespace ratslam::storage {
namespace {

std::string Now() { return absl::FormatTime("%Y-%m-%dT%H:%M:%E3SZ", absl::Now(), absl::UTCTimeZone()); }

absl::Status NoMap(absl::string_view name) { return absl::NotFoundError(absl::StrCat("no map named '", name, "'")); }

struct StoredSession {
  SessionInfo info;
  std::optional<v1::AgentState> state;  // the last saved
};

struct StoredMap {
  MapInfo info;
  v1::MapSnapshot committed;            // the map as a load would give it
  std::vector<StoredSession> sessions;  // by id - 1
  bool has_writer = false;
  bool changed_since_checkpoint = false;  // updated_at moves at checkpoints only
};

class MemoryMapStore;

class MemoryMapWriter final : public MapWriter {
 public:
  MemoryMapWriter(MemoryMapStore& store, std::string name) : store_(store), name_(std::move(name)) {}
  ~MemoryMapWriter() override;
  void Record(uint32_t, uint64_t, const FrameResult&) override {}
  absl::Status Commit(const Map& map) override;
  absl::Status Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) override;
  absl::Status SaveStates(const Map& map, std::span<const SessionCheckpoint> sessions) override;

 private:
  MemoryMapStore& store_;
  const std::string name_;
};

class MemoryMapStore final : public MapStore {
 public:
  absl::StatusOr<MapInfo> CreateMap(absl::string_view name, const RatSlamOptions& options) override {
    RATSLAM_RETURN_IF_ERROR(ValidateMapName(name));
    RATSLAM_RETURN_IF_ERROR(ValidateOptions(options));
    MutexLock lock(&mu_);
    if (maps_.contains(name)) return absl::AlreadyExistsError(absl::StrCat("a map named '", name, "' already exists"));
    StoredMap& map = maps_[std::string(name)];
    map.info.name = std::string(name);
    map.info.created_at = map.info.updated_at = Now();
    map.info.options = options;
    map.committed = Map(options).ToSnapshot();
    return map.info;
  }

  absl::StatusOr<std::vector<MapInfo>> ListMaps() override {
    MutexLock lock(&mu_);
    std::vector<MapInfo> maps;
    for (const auto& [name, map] : maps_) maps.push_back(map.info);
    return maps;
  }

  absl::StatusOr<MapInfo> GetMap(absl::string_view name) override {
    MutexLock lock(&mu_);
    RATSLAM_ASSIGN_OR_RETURN(StoredMap * map, FindLocked(name));
    return map->info;
  }

  absl::Status DeleteMap(absl::string_view name) override {
    MutexLock lock(&mu_);
    RATSLAM_ASSIGN_OR_RETURN(StoredMap * map, FindLocked(name));
    if (map->has_writer) {
      return absl::FailedPreconditionError(
          absl::StrCat("map '", name, "' is open for mapping; close its sessions first"));
    }
    maps_.erase(maps_.find(name));
    return absl::OkStatus();
  }

  absl::StatusOr<std::unique_ptr<Map>> LoadMap(absl::string_view name) override {
    v1::MapSnapshot snapshot;
    {
      MutexLock lock(&mu_);
      RATSLAM_ASSIGN_OR_RETURN(StoredMap * map, FindLocked(name));
      snapshot = map->committed;
    }
    return Map::FromSnapshot(snapshot);
  }

  absl::StatusOr<std::unique_ptr<MapWriter>> OpenWriter(absl::string_view name, const Map& map) override {
    MutexLock lock(&mu_);
    RATSLAM_ASSIGN_OR_RETURN(StoredMap * stored, FindLocked(name));
    if (stored->has_writer) return absl::FailedPreconditionError(absl::StrCat("map '", name, "' already has a writer"));
    const v1::MapSnapshot& c = stored->committed;
    if (c.templates_size() != static_cast<int>(map.templates().size()) ||
        c.experiences_size() != static_cast<int>(map.graph().size()) ||
        c.places_size() != static_cast<int>(map.places().size()) ||
        c.links_size() != static_cast<int>(map.graph().links().size())) {
      return absl::FailedPreconditionError(absl::StrFormat(
          "map '%s' in memory (%d templates, %d experiences, %d links, %d places) is not what the store holds (%d, "
          "%d, %d, %d)",
          std::string(name), map.templates().size(), map.graph().size(), map.graph().links().size(),
          map.places().size(), c.templates_size(), c.experiences_size(), c.links_size(), c.places_size()));
    }
    stored->has_writer = true;
    return std::unique_ptr<MapWriter>(new MemoryMapWriter(*this, std::string(name)));
  }

  absl::StatusOr<OpenedSession> OpenSession(absl::string_view name, absl::string_view client_name, SessionMode mode,
                                            bool resume, bool write_access) override {
    if (client_name.size() > 256) return FieldError("client_name", "client_name is longer than 256 bytes");
    MutexLock lock(&mu_);
    RATSLAM_ASSIGN_OR_RETURN(StoredMap * map, FindLocked(name));
    OpenedSession opened;
    if (resume) {
      for (auto it = map->sessions.rbegin(); it != map->sessions.rend(); ++it) {
        const SessionInfo& s = it->info;
        if (it->state && s.client_name == client_name && s.mode == mode && s.write_access == write_access) {
          opened.session.resumed_from = s.id;
          opened.resume_state = *it->state;
          break;
        }
      }
    }
    SessionInfo& info = opened.session;
    info.id = static_cast<uint32_t>(map->sessions.size() + 1);
    info.client_name = std::string(client_name);
    info.mode = mode;
    info.started_at = Now();
    info.write_access = write_access;
    map->sessions.push_back({info, std::nullopt});
    return opened;
  }

  absl::Status CloseSession(absl::string_view name, uint32_t session_id, const v1::AgentState* final_state,
                            bool cleanly) override {
    MutexLock lock(&mu_);
    RATSLAM_ASSIGN_OR_RETURN(StoredSession * session, FindSessionLocked(name, session_id));
    if (session->info.ended_at) {
      return absl::FailedPreconditionError(
          absl::StrCat("session ", session_id, " of map '", name, "' is already closed"));
    }
    session->info.ended_at = Now();
    session->info.closed_cleanly = cleanly;
    if (final_state != nullptr) SaveStateLocked(*session, *final_state);
    return absl::OkStatus();
  }

  absl::StatusOr<std::vector<SessionInfo>> ListSessions(absl::string_view name) override {
    MutexLock lock(&mu_);
    RATSLAM_ASSIGN_OR_RETURN(StoredMap * map, FindLocked(name));
    std::vector<SessionInfo> sessions;
    for (const StoredSession& s : map->sessions) sessions.push_back(s.info);
    return sessions;
  }

  absl::StatusOr<int> EndAbandonedSessions() override {
    MutexLock lock(&mu_);
    int ended = 0;
    for (auto& [name, map] : maps_) {
      for (StoredSession& s : map.sessions) {
        if (s.info.ended_at) continue;
        s.info.ended_at = Now();
        s.info.closed_cleanly = false;
        ++ended;
      }
    }
    return ended;
  }

  absl::StatusOr<MapStats> GetStats(absl::string_view name) override {
    MutexLock lock(&mu_);
    RATSLAM_ASSIGN_OR_RETURN(StoredMap * map, FindLocked(name));
    const v1::MapSnapshot& c = map->committed;
    MapStats stats;
    stats.templates = c.templates_size();
    stats.experiences = c.experiences_size();
    stats.links = c.links_size();
    stats.places = c.places_size();
    stats.sessions = map->sessions.size();
    for (const StoredSession& s : map->sessions) {
      if (!s.info.ended_at) ++stats.open_sessions;
      if (s.state) stats.session_bytes += s.state->ByteSizeLong();
    }
    for (const v1::TemplateRecord& t : c.templates()) stats.template_bytes += t.ByteSizeLong();
    for (const v1::ExperienceRecord& e : c.experiences()) stats.graph_bytes += e.ByteSizeLong();
    for (const v1::LinkRecord& l : c.links()) stats.graph_bytes += l.ByteSizeLong();
    for (const v1::PlaceRecord& p : c.places()) stats.place_bytes += p.ByteSizeLong();
    stats.map_bytes = stats.template_bytes + stats.graph_bytes + stats.place_bytes + stats.session_bytes;
    // Everything the store holds, as a database file's size would count it.
    for (const auto& [other_name, other] : maps_) {
      stats.database_bytes += other.committed.ByteSizeLong();
      for (const StoredSession& s : other.sessions) {
        if (s.state) stats.database_bytes += s.state->ByteSizeLong();
      }
    }
    stats.last_update = map->info.updated_at;
    const LocalViewOptions& local_view = map->info.options.local_view();
    stats.thresholds = ConfiguredThresholds(local_view);
    stats.adaptive_thresholds = UsesAdaptiveThresholds(local_view);
    if (stats.adaptive_thresholds && c.has_adaptive_thresholds()) {
      RATSLAM_ASSIGN_OR_RETURN(const AdaptiveThresholds adaptive,
                               AdaptiveThresholds::FromProto(local_view, c.adaptive_thresholds()));
      stats.thresholds = adaptive.thresholds();
      stats.threshold_samples = adaptive.samples();
    }
    return stats;
  }

  absl::Status ExportMap(absl::string_view, const std::string&) override {
    return absl::UnimplementedError("the in-memory map store does not export maps (its file format is SQLite's)");
  }
  absl::StatusOr<MapInfo> ImportMap(const std::string&, const ImportOptions&) override {
    return absl::UnimplementedError("the in-memory map store does not import maps (its file format is SQLite's)");
  }

  // What a load checks: each map rebuilds from what is kept.
  absl::StatusOr<CheckReport> Check() override {
    MutexLock lock(&mu_);
    CheckReport report;
    for (const auto& [name, map] : maps_) {
      ++report.maps;
      if (absl::StatusOr<std::unique_ptr<Map>> loaded = Map::FromSnapshot(map.committed); !loaded.ok()) {
        report.problems.push_back(absl::StrCat("map '", name, "': ", loaded.status().message()));
      }
    }
    return report;
  }

  absl::Status Vacuum() override { return absl::OkStatus(); }

 private:
  friend class MemoryMapWriter;

  // As a commit writes it: the templates, experiences and links made since, with the
  // poses of the experiences kept before (and their solved poses and the adaptive
  // thresholds) as they were; a checkpoint takes all of `map` as it is now.
  absl::Status Write(const std::string& name, const Map& map, std::span<const SessionCheckpoint> sessions,
                     bool checkpoint) {
    v1::MapSnapshot now = map.ToSnapshot();
    MutexLock lock(&mu_);
    RATSLAM_ASSIGN_OR_RETURN(StoredMap * stored, FindLocked(name));
    v1::MapSnapshot& kept = stored->committed;
    if (!checkpoint) {
      for (int i = 0; i < kept.experiences_size(); ++i) *now.mutable_experiences(i) = kept.experiences(i);
      if (kept.has_adaptive_thresholds()) {
        *now.mutable_adaptive_thresholds() = kept.adaptive_thresholds();
      } else {
        now.clear_adaptive_thresholds();
      }
    }
    for (const SessionCheckpoint& checkpointed : sessions) {
      // FailedPrecondition, as the SQL stores' foreign key says it: the commit's premise
      // (its sessions are the map's) does not hold, and nothing of it is written.
      if (checkpointed.session_id == 0 || checkpointed.session_id > stored->sessions.size()) {
        return absl::FailedPreconditionError(absl::StrCat("no session ", checkpointed.session_id, " on this map"));
      }
    }
    for (const SessionCheckpoint& checkpointed : sessions) {
      SaveStateLocked(stored->sessions[checkpointed.session_id - 1], *checkpointed.state);
    }
    stored->changed_since_checkpoint |= now.SerializeAsString() != kept.SerializeAsString();
    if (checkpoint && stored->changed_since_checkpoint) {
      stored->info.updated_at = Now();
      stored->changed_since_checkpoint = false;
    }
    kept = std::move(now);
    return absl::OkStatus();
  }

  void ReleaseWriter(const std::string& name) {
    MutexLock lock(&mu_);
    if (auto it = maps_.find(name); it != maps_.end()) it->second.has_writer = false;
  }

  static void SaveStateLocked(StoredSession& session, const v1::AgentState& state) {
    session.state = state;
    session.info.has_agent_state = true;
    session.info.frames = state.frames();
  }

  absl::StatusOr<StoredMap*> FindLocked(absl::string_view name) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    auto it = maps_.find(name);
    if (it == maps_.end()) return NoMap(name);
    return &it->second;
  }

  absl::StatusOr<StoredSession*> FindSessionLocked(absl::string_view name, uint32_t id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    RATSLAM_ASSIGN_OR_RETURN(StoredMap * map, FindLocked(name));
    if (id == 0 || id > map->sessions.size()) {
      return absl::NotFoundError(absl::StrCat("no session ", id, " on map '", name, "'"));
    }
    return &map->sessions[id - 1];
  }

  Mutex mu_;
  // Ordered by name, as the SQLite store lists them.
  std::map<std::string, StoredMap, std::less<>> maps_ ABSL_GUARDED_BY(mu_);
};

MemoryMapWriter::~MemoryMapWriter() { store_.ReleaseWriter(name_); }

absl::Status MemoryMapWriter::Commit(const Map& map) { return store_.Write(name_, map, {}, false); }

absl::Status MemoryMapWriter::Checkpoint(const Map& map, std::span<const SessionCheckpoint> sessions) {
  return store_.Write(name_, map, sessions, true);
}

absl::Status MemoryMapWriter::SaveStates(const Map& map, std::span<const SessionCheckpoint> sessions) {
  return store_.Write(name_, map, sessions, false);
}

}  // namespace

std::unique_ptr<MapStore> NewMemoryMapStore() { return std::make_unique<MemoryMapStore>(); }

}  // namespace ratslam::storage
