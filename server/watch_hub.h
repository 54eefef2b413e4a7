// Who watches which map (WatchMap), and each map's version counter. A map's watchers
// outlive its loads: a viewer watching a map that unloads while idle keeps watching, and
// gets the changes of its next load.
#ifndef RATSLAM_SERVER_WATCH_HUB_H_
#define RATSLAM_SERVER_WATCH_HUB_H_

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "common/mutex.h"
#include "ratslam/v1/slam.pb.h"

namespace ratslam::server {

// One WatchMap call, as a map's worker sees it.
class MapWatcher {
 public:
  virtual ~MapWatcher() = default;
  // The changes since the previous event, `bytes` long serialized: one immutable event
  // that every watcher of the map shares, so that a watcher that keeps up writes it as it
  // is and costs the worker no copy. Never blocks: a watcher that has not taken the
  // previous ones yet coalesces them (any thread).
  virtual void Offer(std::shared_ptr<const v1::MapEvent> event, size_t bytes) = 0;
  // The watch is over (the map was deleted or replaced): ends the call with `status`.
  virtual void End(const absl::Status& status) = 0;
};

// One map's watchers.
class MapWatchers {
 public:
  // Cheap enough for every frame: whether anyone watches.
  bool watched() const { return count_.load(std::memory_order_acquire) > 0; }

  void Add(std::shared_ptr<MapWatcher> watcher);
  void Remove(const MapWatcher* watcher);
  // Offers `event` to every watcher, holding no lock of this class while it does (a
  // watcher may end, and remove itself, inside Offer).
  void Publish(std::shared_ptr<const v1::MapEvent> event);
  void EndAll(const absl::Status& status);

  // Counts the frames that changed the map (added to it, or moved its poses) since the
  // server started: MapGraph.map_version and MapEvent.map_version.
  uint64_t version() const { return version_.load(std::memory_order_acquire); }
  void CountChange() { version_.fetch_add(1, std::memory_order_acq_rel); }

  // Which map of this name it is: random, and drawn again when an import makes the map
  // anew (a deleted map's watchers are forgotten, so a new one of the name draws its own).
  // GetMapGraph's page tokens carry it, so that a paging never continues on another map.
  // A restarted server draws again too: its tokens, like its versions, are its own.
  uint64_t incarnation() const { return incarnation_.load(std::memory_order_acquire); }
  void Renew() { incarnation_.store(Draw(), std::memory_order_release); }

 private:
  std::vector<std::shared_ptr<MapWatcher>> Watchers();

  std::atomic<int> count_{0};
  std::atomic<uint64_t> version_{0};
  static uint64_t Draw();
  std::atomic<uint64_t> incarnation_{Draw()};
  Mutex mu_;
  std::vector<std::shared_ptr<MapWatcher>> watchers_ ABSL_GUARDED_BY(mu_);
};

class WatchHub {
 public:
  // The watchers of `map`, made on first use. Maps are bounded by limits.max_maps.
  std::shared_ptr<MapWatchers> For(const std::string& map);
  // `map`'s watchers when it has had any, else null.
  std::shared_ptr<MapWatchers> Find(const std::string& map);
  // The maps someone watches now, with their watchers.
  std::vector<std::pair<std::string, std::shared_ptr<MapWatchers>>> Watched();
  // Ends every watch of `map` (deleted) and forgets it: maps made and deleted over a
  // server's life leave nothing behind, and a new map of the name counts its own version.
  void EndAll(const std::string& map, const absl::Status& status);
  // Tells every watcher of `map` to fetch its graph again (an import made it anew), with
  // its statistics when given, and renews its incarnation.
  void Resync(const std::string& map, const v1::MapStats* stats = nullptr);

 private:
  Mutex mu_;
  absl::flat_hash_map<std::string, std::shared_ptr<MapWatchers>> maps_ ABSL_GUARDED_BY(mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_WATCH_HUB_H_
