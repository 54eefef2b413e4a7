#include "server/registry.h"

#include <optional>
#include <vector>

#include "absl/strings/cord.h"
#include "absl/strings/str_cat.h"
#include "common/check.h"
#include "common/status_macros.h"
#include "server/config.h"
#include "server/status.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {

MapRegistry::MapRegistry(storage::MapStore& store, const WorkerOptions& options, std::chrono::seconds idle_unload,
                         const v1::ServerConfig::Limits& limits, WatchHub* watch_hub)
    : store_(store), options_(options), idle_unload_(idle_unload), limits_(limits), watch_hub_(watch_hub) {}

MapRegistry::~MapRegistry() {
  absl::flat_hash_map<std::string, Entry> maps;
  {
    MutexLock lock(&mu_);
    maps.swap(maps_);
  }
  maps.clear();  // outside the lock: each worker joins its thread
}

absl::StatusOr<std::shared_ptr<MapWorker>> MapRegistry::Acquire(const std::string& name, bool place) {
  std::shared_ptr<MapWorker> lost;  // dropped outside the lock (it joins its thread)
  {
    MutexLock lock(&mu_);
    if (auto it = maps_.find(name); it != maps_.end() && !it->second.worker->lost()) {
      ++it->second.users;
      return it->second.worker;
    } else if (it != maps_.end()) {
      // Another process writes the map now: load it afresh, which finds out where.
      if (it->second.users > 0) {
        return absl::UnavailableError(
            absl::StrCat("map '", name, "' passed to another server; its sessions here are ending: try again"));
      }
      RATSLAM_RETURN_IF_ERROR(TakeIdleLocked(name, lost));
    }
    if (replacing_.contains(name)) {
      return absl::UnavailableError(absl::StrCat("map '", name, "' is being replaced by an import; try again"));
    }
    // Only the control thread loads; an import that would replace the map waits for this.
    loading_.insert(name);
  }
  struct Loaded {
    MapRegistry* registry;
    const std::string& name;
    ~Loaded() {
      MutexLock lock(&registry->mu_);
      registry->loading_.erase(name);
    }
  } loaded{this, name};
  lost.reset();
  // Asked before loading: a map that goes to another server is not read here for nothing.
  absl::StatusOr<std::optional<std::string>> elsewhere = store_.PlaceWriter(name, place);
  if (!elsewhere.ok()) return elsewhere.status();
  if (*elsewhere) {
    absl::Status there = absl::FailedPreconditionError(
        absl::StrCat("map '", name, "' is written, or to be written, by the server at ", **elsewhere));
    there.SetPayload(storage::kOwnerAddressPayload, absl::Cord(**elsewhere));
    return there;
  }
  {
    // Calls for maps written elsewhere are still forwarded (above); none is loaded here.
    MutexLock lock(&mu_);
    if (draining_) {
      return absl::UnavailableError(
          absl::StrCat("the server is shutting down and loads no map ('", name, "'); try another server"));
    }
  }
  absl::StatusOr<std::unique_ptr<Map>> map = store_.LoadMap(name);
  // What the store holds failed a check on its way in: the server's data is damaged, not
  // the request (the name was checked before).
  if (map.status().code() == absl::StatusCode::kInvalidArgument) {
    return absl::DataLossError(
        absl::StrCat("map '", name, "' as stored cannot be loaded (run ratslam-map check): ", map.status().message()));
  }
  if (!map.ok()) return map.status();
  if (absl::Status s = CheckOptionsWithinLimits((*map)->options(), limits_); !s.ok()) {
    return absl::Status(s.code(), absl::StrCat("map '", name, "' cannot be loaded here: ", s.message()));
  }
  const uint32_t threads = MapThreads((*map)->options());
  {
    // Counted before the threads start, so that loads never overshoot together.
    MutexLock lock(&mu_);
    if (threads_ + threads > limits_.max_map_threads()) {
      return absl::ResourceExhaustedError(absl::StrCat(
          "loading map '", name, "' needs ", threads, " threads and the loaded maps run ", threads_, " of the ",
          limits_.max_map_threads(), " allowed (limits.max_map_threads); try again when maps unload"));
    }
    threads_ += threads;
  }
  auto uncount = [&] {
    MutexLock lock(&mu_);
    threads_ -= threads;
  };
  const size_t landmarks = (*map)->templates().size(), experiences = (*map)->graph().size(),
               links = (*map)->graph().links().size(), places = (*map)->places().size();
  absl::StatusOr<std::unique_ptr<storage::LiveMap>> live = storage::LiveMap::Open(
      store_, name, std::move(*map),
      {.checkpoint_every_frames = options_.checkpoint_every_frames, .save_states_every = options_.save_states_every});
  absl::StatusOr<std::shared_ptr<MapWorker>> worker =
      live.ok() ? MapWorker::Start(std::move(*live), options_, watch_hub_ ? watch_hub_->For(name) : nullptr)
                : live.status();
  if (!worker.ok()) {
    uncount();
    spdlog::warn("map '{}' not loaded: {}", ForLog(name), ForLog(worker.status()));
    return worker.status();
  }
  spdlog::info("map '{}' loaded: {} landmarks, {} experiences, {} links, {} places", ForLog(name), landmarks,
               experiences, links, places);
  MutexLock lock(&mu_);
  maps_[name] = Entry{*worker, threads, 1, {}};
  return *worker;
}

void MapRegistry::Release(const std::string& name) {
  MutexLock lock(&mu_);
  auto it = maps_.find(name);
  if (it == maps_.end()) return;
  RATSLAM_CHECK(it->second.users > 0);  // a Release without its Acquire
  if (--it->second.users == 0) it->second.idle_since = std::chrono::steady_clock::now();
}

std::shared_ptr<MapWorker> MapRegistry::Find(const std::string& name) {
  MutexLock lock(&mu_);
  auto it = maps_.find(name);
  return it == maps_.end() ? nullptr : it->second.worker;
}

absl::Status MapRegistry::TakeIdleLocked(const std::string& name, std::shared_ptr<MapWorker>& worker) {
  auto it = maps_.find(name);
  if (it == maps_.end()) return absl::OkStatus();
  if (it->second.users > 0) {
    return absl::FailedPreconditionError(
        absl::StrCat("map '", name, "' is in use by ", it->second.users, " sessions or requests"));
  }
  worker = std::move(it->second.worker);
  threads_ -= it->second.threads;
  maps_.erase(it);
  return absl::OkStatus();
}

absl::Status MapRegistry::Unload(const std::string& name) {
  std::shared_ptr<MapWorker> worker;
  {
    MutexLock lock(&mu_);
    RATSLAM_RETURN_IF_ERROR(TakeIdleLocked(name, worker));
  }
  worker.reset();  // joins (and checkpoints), outside the lock
  return absl::OkStatus();
}

absl::Status MapRegistry::BeginReplace(const std::string& name) {
  std::shared_ptr<MapWorker> worker;
  {
    MutexLock lock(&mu_);
    if (loading_.contains(name) || replacing_.contains(name)) {
      return absl::FailedPreconditionError(absl::StrCat("map '", name, "' is being loaded or replaced"));
    }
    RATSLAM_RETURN_IF_ERROR(TakeIdleLocked(name, worker));
    replacing_.insert(name);
  }
  worker.reset();
  return absl::OkStatus();
}

void MapRegistry::EndReplace(const std::string& name) {
  MutexLock lock(&mu_);
  replacing_.erase(name);
}

void MapRegistry::UnloadIdle() {
  std::vector<std::shared_ptr<MapWorker>> idle;
  {
    MutexLock lock(&mu_);
    const auto now = std::chrono::steady_clock::now();
    for (auto it = maps_.begin(); it != maps_.end();) {
      if (it->second.users == 0 &&
          (draining_ || it->second.worker->lost() || now - it->second.idle_since >= idle_unload_)) {
        if (it->second.worker->lost()) {
          spdlog::info("map '{}' unloaded: another server writes it now", ForLog(it->first));
        } else if (draining_) {
          spdlog::info("map '{}' unloaded: the server is shutting down", ForLog(it->first));
        } else {
          spdlog::info("map '{}' unloaded after {} s without sessions", ForLog(it->first), idle_unload_.count());
        }
        idle.push_back(std::move(it->second.worker));
        threads_ -= it->second.threads;
        maps_.erase(it++);
      } else {
        ++it;
      }
    }
  }
  idle.clear();
}

void MapRegistry::BeginDrain() {
  MutexLock lock(&mu_);
  draining_ = true;
}

}  // namespace ratslam::server
