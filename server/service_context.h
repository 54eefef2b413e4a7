// What the server's handlers share: its config, store, tokens and loaded maps, the limits
// on sessions and calls in flight, and the executors that run what may block.
#ifndef RATSLAM_SERVER_SERVICE_CONTEXT_H_
#define RATSLAM_SERVER_SERVICE_CONTEXT_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>

#include <grpcpp/grpcpp.h>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "common/mutex.h"
#include "ratslam/v1/server.pb.h"
#include "ratslam/v1/slam.pb.h"
#include "server/auth.h"
#include "server/config.h"
#include "server/executor.h"
#include "server/map_worker.h"
#include "server/peer_auth.h"
#include "server/registry.h"
#include "server/scratch_dir.h"
#include "server/watch_hub.h"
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

class ServiceContext;

// A WatchMap stream's place among those limits.max_watchers and max_watchers_per_host
// allow (ServiceContext::AcquireWatcher); given back when it goes, or at Release.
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
  friend class ServiceContext;
  ServiceContext* context_ = nullptr;
  std::string host_;
  bool viewer_ = false;
};

// An open stream, as the server's housekeeping sees it.
class OpenStream {
 public:
  virtual ~OpenStream() = default;
  // Ends the stream after its queued frames (server shutdown).
  virtual void Drain() = 0;
  // Ends the stream when nothing came from its client since `deadline`.
  virtual void EndIfIdleSince(std::chrono::steady_clock::time_point deadline, uint32_t timeout_s) = 0;
};

// A session opened on a loaded map, for a stream to attach.
struct OpenedMapSession {
  std::shared_ptr<WorkerSession> session;
  std::shared_ptr<MapWorker> worker;  // with one user for the session (MapRegistry::Release)
  // Or, for a map another server writes (a shared store): that server's address, where
  // the stream is to be forwarded; session and worker are then null.
  std::string forward_to;
};

class ServiceContext {
 public:
  ServiceContext(const v1::ServerConfig& config, std::unique_ptr<storage::MapStore> store, AccessTokens tokens,
                 ScratchDir scratch);
  ~ServiceContext();

  // Authorize (server/auth.h) with this server's tokens; or, for a call that another
  // server of the cluster forwarded (signed for this server with the cluster key,
  // server/peer_auth.h), with the access it vouches for, once per signature: the call's
  // initial metadata then carries this server's proof, which the forwarder checks before
  // it relays anything, and `peer` (when given) gets what the forwarder vouches for. A
  // signature that does not hold makes the call a client's like any other.
  grpc::Status Authorize(grpc::CallbackServerContext* call, Access needed, Access* granted = nullptr,
                         std::optional<PeerCall>* peer = nullptr) const;

  // `status` as a client gets it: the server's own paths (database, scratch folder) left
  // out, and the message bounded (it may echo what a client sent).
  grpc::Status Reply(const absl::Status& status) const;

  // A place for one more map among limits.max_maps, held from the check until the map is
  // in the store (or its making failed): the maps being made count with those stored, so
  // that a CreateMap and an ImportMap at once cannot both take the last place.
  // ResourceExhausted when there is none.
  class MapReservation {
   public:
    MapReservation(MapReservation&& other) noexcept : context_(std::exchange(other.context_, nullptr)) {}
    MapReservation& operator=(MapReservation&&) = delete;
    ~MapReservation();

   private:
    friend class ServiceContext;
    explicit MapReservation(ServiceContext* context) : context_(context) {}
    ServiceContext* context_;
  };
  absl::StatusOr<MapReservation> ReserveAnotherMap();

  // Opens a session as `open` asks, for a caller that `access` allows, with its replies to
  // `sink`: creates the map if asked and allowed, loads it, and opens the session in the
  // store. Blocks (on the store and on loading): call it on the control executor. A map
  // that another server writes is not opened here: the result says where to forward the
  // stream, unless it is `forwarded` already (Unavailable then: the owner changed).
  absl::StatusOr<OpenedMapSession> OpenSession(const v1::OpenSession& open, Access access,
                                               std::shared_ptr<SessionSink> sink, bool forwarded = false);

  // Runs `work` on the worker thread of `map`, with the map to itself between frames and
  // as committed, loading the map first (on the control executor) when it is not loaded;
  // then `done` with work's status, or with why the map could not be had, on either
  // thread. The map stays loaded until `done` has returned.
  // A map that another server writes (a shared store) is not loaded here: `elsewhere`
  // gets that server's address to forward the call to, unless the call `forwarded` was
  // forwarded already (then `done` gets Unavailable, as without `elsewhere`).
  void OnMap(std::string map, std::function<absl::Status(MapWorker&)> work,
             std::function<void(const absl::Status&)> done,
             std::function<void(const std::string& owner)> elsewhere = nullptr, bool forwarded = false);

  // Where this server serves the maps it writes, for the others sharing its store
  // (MapStore::Advertise); once it listens.
  void Advertise(const std::string& address);
  // Its listener started (again): calls signed before are refused, for they may have gone
  // to whoever held the address meanwhile.
  void ListenerStarted();
  // The address of the server writing `map` when that is another one (a shared store),
  // else empty: for calls that follow a map's writer without loading the map (WatchMap).
  std::string WriterElsewhere(const std::string& map);
  // Ends the watches here of maps that another server has come to write, so that their
  // clients watch again and are forwarded there (the control tick; a shared store only).
  void EndWatchesOfMapsWrittenElsewhere();

  // For calls forwarded to the server writing a map: a channel to it (kept for the next),
  // with keepalive pings that find a writer gone silent.
  std::shared_ptr<grpc::Channel> ChannelTo(const std::string& owner);
  // OK when this server may forward a call on `map` to `owner`: UNAVAILABLE, naming the
  // owner, when it has no cluster key to prove itself with.
  absl::Status CanForward(const std::string& map, const std::string& owner) const;
  // A client context for forwarding a call to `owner`: signed (server/peer_auth.h) for a
  // client that `access` allows, from `host` (ClientHost), with no client token; with the
  // call's `deadline`, no later than limits.forwarded_call_timeout_s from now unless
  // `streaming`. Needs CanForward.
  struct ForwardedCall {
    std::shared_ptr<grpc::ClientContext> context;
    std::string nonce;  // for AnsweredBy
  };
  ForwardedCall ForwardedContext(const std::string& owner, Access access, const std::string& host,
                                 std::chrono::system_clock::time_point deadline, bool streaming = false) const;
  // Whether `client`, a call forwarded to `owner` as `nonce`, was answered by that server
  // (its proof in the initial or trailing metadata), once the answer is in. Holds the key
  // only, so that a call ending after the server's context went can still ask.
  using Proven = std::function<bool(const grpc::ClientContext& client)>;
  Proven AnsweredBy(const std::string& owner, const std::string& nonce) const;
  // `status` as the forwarded call's client gets it: UNAVAILABLE unless it was answered
  // by `owner` (`proven`), or it ended here (a deadline, a cancel) before any answer.
  static grpc::Status ProvenAnswer(const grpc::ClientContext& client, const Proven& proven, const std::string& owner,
                                   const grpc::Status& status);

  // Counts a session opened from `host` against limits.max_sessions and
  // limits.max_sessions_per_host; RESOURCE_EXHAUSTED (counting nothing) when one is reached.
  absl::Status AcquireSession(const std::string& host);
  void ReleaseSession(const std::string& host);

  // The host a call comes from, for the per-host limits: its peer's address without the
  // port; for a call the viewer makes in process, the browser's address as the viewer
  // names it (kHttpPeerMetadata, trusted only from a call that IsInProcessCall); for a
  // forwarded call (`peer`, what Authorize found), the client's host as the forwarding
  // server vouches, so that the limits hold across the cluster.
  static std::string ClientHost(const grpc::CallbackServerContext& call, const std::optional<PeerCall>& peer);

  // A place for a WatchMap stream from the call's host (ClientHost): RESOURCE_EXHAUSTED,
  // naming the limit, when limits.max_watchers are open, or max_watchers_per_host from
  // that host, or (for the viewer's event streams) half of max_watchers from the viewer,
  // which leaves the rest to gRPC's watchers.
  absl::StatusOr<WatcherPlace> AcquireWatcher(const grpc::CallbackServerContext& call, const std::string& host);

  // Draining: new sessions are refused, open ones finish the frames they have queued.
  void BeginDrain();
  // Waits until no stream is open, or the deadline; true when none is.
  bool WaitForStreams(std::chrono::steady_clock::time_point deadline);
  void AddStream(const std::shared_ptr<OpenStream>& stream);
  void RemoveStream(const std::shared_ptr<OpenStream>& stream);
  // Ends the streams idle for limits.session_idle_timeout_s (the control tick).
  void EndIdleStreams();

  // An ImportMap or ExportMap in flight, and when it last moved (a chunk read or written):
  // one that stalls for limits.session_idle_timeout_s is cancelled, so that it cannot hold
  // its slot for good. RemoveTransfer before the call's reactor goes.
  void AddTransfer(grpc::CallbackServerContext* call);
  void TouchTransfer(grpc::CallbackServerContext* call);
  void RemoveTransfer(grpc::CallbackServerContext* call);
  void EndIdleTransfers();  // the control tick
  // Waits until no transfer is left (their OnDone may run after the server's Wait), or the
  // deadline; true when none is.
  bool WaitForTransfers(std::chrono::steady_clock::time_point deadline);

  const v1::ServerConfig config;
  const std::unique_ptr<storage::MapStore> store;
  const AccessTokens tokens;
  // How this server reaches the others that share its store, to forward streams.
  std::shared_ptr<grpc::ChannelCredentials> forward_credentials = grpc::InsecureChannelCredentials();
  // The secret of cluster_key_file, which the servers sharing the store prove themselves
  // with; null when not configured (then nothing is forwarded). Before serving.
  void SetClusterKey(std::shared_ptr<const ClusterKey> key);
  WatchHub watch_hub;  // before the registry, which publishes to it
  MapRegistry registry;
  std::atomic<bool> draining{false};
  const ScratchDir scratch;
  // Calls in flight that hold a payload until answered (limits.max_concurrent_*).
  std::atomic<uint32_t> imports{0}, exports{0}, localizes{0}, map_reads{0};

 private:
  const bool shared_store_;  // PostgreSQL: other servers may write its maps
  std::shared_ptr<const ClusterKey> cluster_key_;
  std::string token_policy_;  // ClusterKey::TokenPolicy of this server's tokens
  mutable Mutex advertised_mu_;
  std::string advertised_ ABSL_GUARDED_BY(advertised_mu_);
  std::chrono::system_clock::time_point listening_since_ ABSL_GUARDED_BY(advertised_mu_);
  Mutex channels_mu_;
  absl::flat_hash_map<std::string, std::shared_ptr<grpc::Channel>> channels_ ABSL_GUARDED_BY(channels_mu_);
  Mutex sessions_mu_;
  int sessions_ ABSL_GUARDED_BY(sessions_mu_) = 0;                                     // opening or open
  absl::flat_hash_map<std::string, int> host_sessions_ ABSL_GUARDED_BY(sessions_mu_);  // the same per client host
  Mutex maps_mu_;
  uint32_t maps_being_made_ ABSL_GUARDED_BY(maps_mu_) = 0;
  friend class WatcherPlace;
  void ReleaseWatcher(const std::string& host, bool viewer);
  Mutex watchers_mu_;
  uint32_t watchers_ ABSL_GUARDED_BY(watchers_mu_) = 0;
  uint32_t viewer_watchers_ ABSL_GUARDED_BY(watchers_mu_) = 0;
  absl::flat_hash_map<std::string, uint32_t> host_watchers_ ABSL_GUARDED_BY(watchers_mu_);
  Mutex streams_mu_;
  CondVar streams_cv_;
  absl::flat_hash_set<std::shared_ptr<OpenStream>> streams_ ABSL_GUARDED_BY(streams_mu_);
  // A transfer's last movement, and whether EndIdleTransfers is cancelling it now. The
  // cancel runs with no lock held (TryCancel may run the call's reactions inline, OnDone
  // and its RemoveTransfer among them); a RemoveTransfer on another thread waits until the
  // cancel is done with the call, one on the cancelling thread (inline) does not.
  struct Transfer {
    std::chrono::steady_clock::time_point last;
    std::optional<std::thread::id> cancelling;
  };
  Mutex transfers_mu_;
  CondVar transfers_cv_;
  absl::flat_hash_map<grpc::CallbackServerContext*, Transfer> transfers_ ABSL_GUARDED_BY(transfers_mu_);

 public:
  // Declared last: their threads stop (finishing their tasks) before the rest goes.
  // Imports and exports, which read and write whole files, run on `transfers`, so that
  // the control thread does not run them (the copy into the database still holds the
  // store's lock, which control calls need, for at most limits.import_timeout_s).
  Executor transfers;
  Executor control;
  // What this server asks of its forwarded streams' calls (ForwardedSession): none of it
  // blocks, and none of it may run inline where a stream's reactor holds its lock.
  Executor forwarding;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_SERVICE_CONTEXT_H_
