// What one server lets its clients hold at once (config limits.*): sessions, in all and per
// client host; watchers; maps, the ones being made counted with those stored; and calls in
// flight of each kind that holds a payload until answered. Nothing here touches a socket:
// tests/server/call_limits_test.cc holds each limit on its own.
#ifndef RATSLAM_SERVER_CALL_LIMITS_H_
#define RATSLAM_SERVER_CALL_LIMITS_H_

#include <atomic>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>

#include <grpcpp/grpcpp.h>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "common/mutex.h"
#include "ratslam/v1/server.pb.h"
#include "server/peer_auth.h"
#include "storage/map_store.h"

namespace ratslam::server {

// One of at most `max` holders of a counted resource (calls in flight of one kind), or
// none (ok() false) when all are taken; gives its place back when it goes.
class Slot {
 public:
  Slot() = default;
  Slot(std::atomic<uint32_t>& count, uint32_t max) {
    if (count.fetch_add(1) < max) {
      count_ = &count;
    } else {
      count.fetch_sub(1);
    }
  }
  Slot(Slot&& other) noexcept : count_(std::exchange(other.count_, nullptr)) {}
  Slot& operator=(Slot&& other) noexcept {
    if (this != &other) {
      Release();
      count_ = std::exchange(other.count_, nullptr);
    }
    return *this;
  }
  ~Slot() { Release(); }
  bool ok() const { return count_ != nullptr; }
  // Gives the place back now: before a call is finished, so that a client whose next
  // call follows the answer never finds it still taken.
  void Release() {
    if (count_ != nullptr) count_->fetch_sub(1);
    count_ = nullptr;
  }

 private:
  std::atomic<uint32_t>* count_ = nullptr;
};

// The answer to a call of a kind whose `max` slots are all taken (limits.`key`).
grpc::Status AllSlotsTaken(uint32_t max, absl::string_view calls, absl::string_view key);

// The host a call comes from, for the per-host limits: its peer's address without the
// port; for a call the viewer makes in process, the browser's address as the viewer names
// it (kHttpPeerMetadata, trusted only from a call that IsInProcessCall); for a forwarded
// call (`peer`, what Authorize found), the client's host as the forwarding server vouches,
// so that the limits hold across the cluster.
std::string ClientHost(const grpc::CallbackServerContext& call, const std::optional<PeerCall>& peer);

class CallLimits;

// A WatchMap stream's place among those limits.max_watchers and max_watchers_per_host
// allow (CallLimits::AcquireWatcher); given back when it goes, or at Release.
class WatcherPlace {
 public:
  WatcherPlace() = default;
  WatcherPlace(WatcherPlace&& other) noexcept { *this = std::move(other); }
  WatcherPlace& operator=(WatcherPlace&& other) noexcept;
  ~WatcherPlace() { Release(); }
  // Gives the place back now: before a call is finished, so that a client whose next
  // call follows the answer never finds it still taken.
  void Release();

 private:
  friend class CallLimits;
  CallLimits* limits_ = nullptr;
  std::string host_;
  bool viewer_ = false;
};

class CallLimits {
 public:
  explicit CallLimits(const v1::ServerConfig::Limits& limits) : limits_(limits) {}
  CallLimits(const CallLimits&) = delete;
  CallLimits& operator=(const CallLimits&) = delete;

  // Counts a session opened from `host` against max_sessions and max_sessions_per_host;
  // RESOURCE_EXHAUSTED (counting nothing) when one is reached.
  absl::Status AcquireSession(const std::string& host);
  void ReleaseSession(const std::string& host);

  // A place for a WatchMap stream from `host`: RESOURCE_EXHAUSTED, naming the limit, when
  // max_watchers are open, or max_watchers_per_host from that host, or (for the viewer's
  // event streams, `viewer`) half of max_watchers from the viewer, which leaves the rest
  // to gRPC's watchers.
  absl::StatusOr<WatcherPlace> AcquireWatcher(const std::string& host, bool viewer);

  // A place for one more map among max_maps, held from the check until the map is in
  // `store` (or its making failed): the maps being made count with those stored, so that
  // a CreateMap and an ImportMap at once cannot both take the last place.
  // ResourceExhausted when there is none.
  class MapReservation {
   public:
    MapReservation(MapReservation&& other) noexcept : limits_(std::exchange(other.limits_, nullptr)) {}
    MapReservation& operator=(MapReservation&&) = delete;
    ~MapReservation();

   private:
    friend class CallLimits;
    explicit MapReservation(CallLimits* limits) : limits_(limits) {}
    CallLimits* limits_;
  };
  absl::StatusOr<MapReservation> ReserveAnotherMap(storage::MapStore& store);

  // Sessions opening or open, and watchers, now (for the metrics).
  int sessions() ABSL_LOCKS_EXCLUDED(sessions_mu_) {
    MutexLock lock(&sessions_mu_);
    return sessions_;
  }
  uint32_t watchers() ABSL_LOCKS_EXCLUDED(watchers_mu_) {
    MutexLock lock(&watchers_mu_);
    return watchers_;
  }

  // Calls in flight that hold a payload until answered (max_concurrent_*), for Slot.
  std::atomic<uint32_t> imports{0}, exports{0}, localizes{0}, map_reads{0};

 private:
  friend class WatcherPlace;
  void ReleaseWatcher(const std::string& host, bool viewer);

  const v1::ServerConfig::Limits limits_;
  Mutex sessions_mu_;
  int sessions_ ABSL_GUARDED_BY(sessions_mu_) = 0;                                     // opening or open
  absl::flat_hash_map<std::string, int> host_sessions_ ABSL_GUARDED_BY(sessions_mu_);  // the same per client host
  Mutex maps_mu_;
  uint32_t maps_being_made_ ABSL_GUARDED_BY(maps_mu_) = 0;
  Mutex watchers_mu_;
  uint32_t watchers_ ABSL_GUARDED_BY(watchers_mu_) = 0;
  uint32_t viewer_watchers_ ABSL_GUARDED_BY(watchers_mu_) = 0;
  absl::flat_hash_map<std::string, uint32_t> host_watchers_ ABSL_GUARDED_BY(watchers_mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_CALL_LIMITS_H_
