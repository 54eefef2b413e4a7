// The gRPC services (callback API): SlamService streams frames into map workers, MapService
// manages maps. gRPC's threads only check requests and move messages; the engine runs on
// the map workers and everything that touches the database on the control executor.
#ifndef RATSLAM_SERVER_SERVICE_H_
#define RATSLAM_SERVER_SERVICE_H_

#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include <grpcpp/grpcpp.h>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/status/status.h"
#include "common/mutex.h"
#include "ratslam/v1/server.pb.h"
#include "ratslam/v1/slam.grpc.pb.h"
#include "server/config.h"
#include "server/executor.h"
#include "server/registry.h"
#include "server/scratch_dir.h"
#include "storage/map_store.h"

namespace ratslam::server {

class StreamLink;

// What a call may do.
enum class Access { kRead, kWrite };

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

// What the services share.
struct ServiceContext {
  ServiceContext(const v1::ServerConfig& config, std::unique_ptr<storage::MapStore> store, AccessTokens tokens,
                 ScratchDir scratch);
  ~ServiceContext();

  // UNAUTHENTICATED unless the call carries a token (when tokens are configured);
  // PERMISSION_DENIED when it carries the read-only token and `needed` is kWrite. What the
  // token allows goes to `granted` (kWrite when no token is configured).
  grpc::Status Authorize(const grpc::CallbackServerContext& call, Access needed, Access* granted = nullptr) const;

  // `status` as a client gets it: the server's own paths (database, scratch folder) left
  // out, and the message bounded (it may echo what a client sent).
  grpc::Status Reply(const absl::Status& status) const;

  // Counts a session opened from `host` against limits.max_sessions and
  // limits.max_sessions_per_host; RESOURCE_EXHAUSTED (counting nothing) when one is reached.
  absl::Status AcquireSession(const std::string& host);
  void ReleaseSession(const std::string& host);

  // Draining: new sessions are refused, open ones finish the frames they have queued.
  void BeginDrain();
  // Waits until no stream is open, or the deadline; true when none is.
  bool WaitForStreams(std::chrono::steady_clock::time_point deadline);
  void AddStream(const std::shared_ptr<StreamLink>& link);
  void RemoveStream(const std::shared_ptr<StreamLink>& link);
  // Ends the streams idle for limits.session_idle_timeout_s (the control tick).
  void EndIdleStreams();

  const v1::ServerConfig config;
  const std::unique_ptr<storage::MapStore> store;
  const AccessTokens tokens;
  MapRegistry registry;
  std::atomic<bool> draining{false};
  const ScratchDir scratch;
  // Calls in flight that hold a payload until answered (limits.max_concurrent_*).
  std::atomic<uint32_t> imports{0}, exports{0}, localizes{0};

  // An ImportMap or ExportMap in flight, and when it last moved (a chunk read or written):
  // one that stalls for limits.session_idle_timeout_s is cancelled, so that it cannot hold
  // its slot for good. RemoveTransfer before the call's reactor goes.
  void AddTransfer(grpc::CallbackServerContext* call);
  void TouchTransfer(grpc::CallbackServerContext* call);
  void RemoveTransfer(grpc::CallbackServerContext* call);
  void EndIdleTransfers();  // the control tick

 private:
  Mutex sessions_mu_;
  int sessions_ ABSL_GUARDED_BY(sessions_mu_) = 0;  // opening or open
  absl::flat_hash_map<std::string, int> host_sessions_ ABSL_GUARDED_BY(sessions_mu_);  // the same per client host
  Mutex streams_mu_;
  CondVar streams_cv_;
  absl::flat_hash_set<std::shared_ptr<StreamLink>> streams_ ABSL_GUARDED_BY(streams_mu_);
  // Recursive: cancelling a call may run its reactions, RemoveTransfer among them, inline.
  std::recursive_mutex transfers_mu_;
  absl::flat_hash_map<grpc::CallbackServerContext*, std::chrono::steady_clock::time_point> transfers_;

 public:
  // Declared last: their threads stop (finishing their tasks) before the rest goes.
  // Imports and exports, which read and write whole files, run on `transfers`, so that
  // the control thread does not run them (the copy into the database still holds the
  // store's lock, which control calls need, for at most limits.import_timeout_s).
  Executor transfers;
  Executor control;
};

class SlamServiceImpl final : public v1::SlamService::CallbackService {
 public:
  explicit SlamServiceImpl(ServiceContext& context) : context_(context) {}
  grpc::ServerBidiReactor<v1::StreamRequest, v1::StreamResponse>* Stream(grpc::CallbackServerContext* call) override;

 private:
  ServiceContext& context_;
};

class MapServiceImpl final : public v1::MapService::CallbackService {
 public:
  explicit MapServiceImpl(ServiceContext& context) : context_(context) {}

  grpc::ServerUnaryReactor* CreateMap(grpc::CallbackServerContext* call, const v1::CreateMapRequest* request,
                                      v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* ListMaps(grpc::CallbackServerContext* call, const v1::ListMapsRequest* request,
                                     v1::ListMapsResponse* response) override;
  grpc::ServerUnaryReactor* GetMap(grpc::CallbackServerContext* call, const v1::GetMapRequest* request,
                                   v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* DeleteMap(grpc::CallbackServerContext* call, const v1::DeleteMapRequest* request,
                                      v1::DeleteMapResponse* response) override;
  grpc::ServerUnaryReactor* GetMapStats(grpc::CallbackServerContext* call, const v1::GetMapStatsRequest* request,
                                        v1::MapStats* response) override;
  grpc::ServerWriteReactor<v1::MapChunk>* ExportMap(grpc::CallbackServerContext* call,
                                                    const v1::ExportMapRequest* request) override;
  grpc::ServerReadReactor<v1::ImportMapRequest>* ImportMap(grpc::CallbackServerContext* call,
                                                           v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* Localize(grpc::CallbackServerContext* call, const v1::LocalizeRequest* request,
                                     v1::LocalizeResponse* response) override;

 private:
  ServiceContext& context_;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_SERVICE_H_
