// The maps loaded in memory: one MapWorker per map that has a session or a request on it,
// unloaded after it has been idle a while.
#ifndef RATSLAM_SERVER_REGISTRY_H_
#define RATSLAM_SERVER_REGISTRY_H_

#include <chrono>
#include <memory>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/status/statusor.h"
#include "common/mutex.h"
#include "ratslam/v1/server.pb.h"
#include "server/map_worker.h"
#include "server/watch_hub.h"
#include "storage/map_store.h"

namespace ratslam::server {

class MapRegistry {
 public:
  // `limits`: max_map_threads over every loaded map, and the options' caps
  // (CheckOptionsWithinLimits), which a stored map must keep to be loaded.
  // `watch_hub`, when given, gets every loaded map's changes (it must outlive the registry).
  MapRegistry(storage::MapStore& store, const WorkerOptions& options, std::chrono::seconds idle_unload,
              const v1::ServerConfig::Limits& limits, WatchHub* watch_hub = nullptr);
  ~MapRegistry();  // unloads every map (their workers checkpoint)

  // The map's worker, loading the map first if it is not in memory, with one more user.
  // Blocks while loading: call it on the control executor, never on a gRPC thread.
  // ResourceExhausted when loading it would go over the limits (threads, options) or the
  // system refuses its threads.
  // With a store that several servers share, a map written by another server, or with
  // `place` one that another should take (MapStore::PlaceWriter), is not loaded: the error
  // carries that server's address (storage::OwnerAddress), to forward the call to. While
  // draining, no map is loaded (Unavailable).
  absl::StatusOr<std::shared_ptr<MapWorker>> Acquire(const std::string& name, bool place = true);
  // Drops one user of `name` (any thread). The caller must have dropped its pointer to the
  // worker first, so that unloading destroys the worker on the control thread.
  void Release(const std::string& name);

  // The loaded worker of `name`, or null; does not add a user.
  std::shared_ptr<MapWorker> Find(const std::string& name);

  // Unloads `name` if loaded and unused; FailedPrecondition if in use.
  absl::Status Unload(const std::string& name);
  // For an import that replaces `name` (any thread): unloads it as Unload does, and keeps
  // it from being loaded (Acquire answers Unavailable) until EndReplace, so that no worker
  // runs on the rows being replaced; FailedPrecondition while it is in use or loading.
  absl::Status BeginReplace(const std::string& name);
  void EndReplace(const std::string& name);
  // Unloads the maps that have had no user for the idle period, or at once while
  // draining (control thread).
  void UnloadIdle();
  // The server is stopping: no map is loaded any more, and each is unloaded (so that its
  // lease passes to another server) as soon as its last user is gone.
  void BeginDrain();

  // Maps loaded now (for the metrics).
  size_t loaded() ABSL_LOCKS_EXCLUDED(mu_) {
    MutexLock lock(&mu_);
    return maps_.size();
  }

 private:
  struct Entry {
    std::shared_ptr<MapWorker> worker;
    uint32_t threads = 0;
    int users = 0;
    std::chrono::steady_clock::time_point idle_since;
  };

  // Moves the worker of `name` out of the registry into `worker` when it is loaded and
  // unused; FailedPrecondition when it is in use.
  absl::Status TakeIdleLocked(const std::string& name, std::shared_ptr<MapWorker>& worker)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  storage::MapStore& store_;
  const WorkerOptions options_;
  const std::chrono::seconds idle_unload_;
  const v1::ServerConfig::Limits limits_;
  WatchHub* const watch_hub_;
  Mutex mu_;
  absl::flat_hash_map<std::string, Entry> maps_ ABSL_GUARDED_BY(mu_);
  uint32_t threads_ ABSL_GUARDED_BY(mu_) = 0;  // MapThreads of every loaded map
  bool draining_ ABSL_GUARDED_BY(mu_) = false;
  absl::flat_hash_set<std::string> loading_ ABSL_GUARDED_BY(mu_), replacing_ ABSL_GUARDED_BY(mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_REGISTRY_H_
