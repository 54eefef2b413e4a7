// What the server's handlers share: its config, store, tokens and loaded maps, and its
// parts with one job each, which a handler reaches by name: `limits` (what clients may
// hold at once, server/call_limits.h), `streams` and `transfers` (the calls in flight
// that housekeeping ends, stream_set.h, transfer_set.h), `forwarder` (calls passed on to
// the server writing a map, forwarder.h); and the executors that run what may block.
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
#include "server/call_limits.h"
#include "server/config.h"
#include "server/executor.h"
#include "server/forwarder.h"
#include "server/map_worker.h"
#include "server/metrics.h"
#include "server/peer_auth.h"
#include "server/registry.h"
#include "server/scratch_dir.h"
#include "server/stream_set.h"
#include "server/transfer_set.h"
#include "server/watch_hub.h"
#include "storage/map_store.h"

namespace ratslam::server {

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
  // A refusal is counted in the metrics.
  grpc::Status Authorize(grpc::CallbackServerContext* call, Access needed, Access* granted = nullptr,
                         std::optional<PeerCall>* peer = nullptr) const;

  // A refusal decided outside Authorize and Reply (limits.max_concurrent_*), counted.
  grpc::Status Refused(grpc::Status status) const {
    metrics.CountRefusal(status);
    return status;
  }

  // `status` as a client gets it: the server's own paths (database, scratch folder) left
  // out, and the message bounded (it may echo what a client sent). A refusal (limits, bad
  // input) is counted in the metrics.
  grpc::Status Reply(const absl::Status& status) const;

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
  // (MapStore::Advertise, and the forwarder's proofs); once it listens.
  void Advertise(const std::string& address);
  // The address of the server writing `map` when that is another one (a shared store),
  // else empty: for calls that follow a map's writer without loading the map (WatchMap).
  std::string WriterElsewhere(const std::string& map);
  // Ends the watches here of maps that another server has come to write, so that their
  // clients watch again and are forwarded there (the control tick; a shared store only).
  void EndWatchesOfMapsWrittenElsewhere();

  // Draining: new sessions are refused, open ones finish the frames they have queued, and
  // the maps' leases pass to the other servers as their sessions end.
  void BeginDrain();

  const v1::ServerConfig config;
  const std::unique_ptr<storage::MapStore> store;
  const AccessTokens tokens;
  // Counted into from every thread, const methods included (it locks what it needs), and
  // before the registry, whose workers count their commits.
  mutable Metrics metrics;
  WatchHub watch_hub;  // before the registry, which publishes to it
  MapRegistry registry;
  std::atomic<bool> draining{false};
  const ScratchDir scratch;
  CallLimits limits;
  StreamSet streams;
  TransferSet transfers;
  Forwarder forwarder;

 private:
  const bool shared_store_;  // PostgreSQL: other servers may write its maps
  grpc::Status AuthorizeUncounted(grpc::CallbackServerContext* call, Access needed, Access* granted,
                                  std::optional<PeerCall>* peer) const;

 public:
  // Declared last: their threads stop (finishing their tasks) before the rest goes.
  // Imports and exports, which read and write whole files, run on `transfer_executor`, so
  // that the control thread does not run them (the copy into the database still holds the
  // store's lock, which control calls need, for at most limits.import_timeout_s).
  Executor transfer_executor;
  Executor control;
  // What this server asks of its forwarded streams' calls (ForwardedSession): none of it
  // blocks, and none of it may run inline where a stream's reactor holds its lock.
  Executor forward_executor;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_SERVICE_CONTEXT_H_
