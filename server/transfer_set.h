// The ImportMap and ExportMap calls in flight on one server, and when each last moved (a
// chunk read or written): one that stalls for limits.session_idle_timeout_s is cancelled,
// so that it cannot hold its slot for good. The cancel runs with no lock held (TryCancel
// may run the call's reactions inline, OnDone and its Remove among them), and a Remove on
// another thread waits until the cancel is done with the call: no gRPC call under a lock,
// no recursive lock.
#ifndef RATSLAM_SERVER_TRANSFER_SET_H_
#define RATSLAM_SERVER_TRANSFER_SET_H_

#include <chrono>
#include <cstdint>
#include <optional>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "common/mutex.h"

namespace ratslam::server {

class TransferSet {
 public:
  // `idle_timeout_s` zero: no transfer is cancelled for stalling.
  explicit TransferSet(uint32_t idle_timeout_s) : idle_timeout_s_(idle_timeout_s) {}
  TransferSet(const TransferSet&) = delete;
  TransferSet& operator=(const TransferSet&) = delete;

  void Add(grpc::CallbackServerContext* call);
  void Touch(grpc::CallbackServerContext* call);
  // Before the call's reactor goes.
  void Remove(grpc::CallbackServerContext* call);
  // Cancels the transfers that stalled (the control tick).
  void EndIdle();
  // Waits until no transfer is left (their OnDone may run after the server's Wait), or the
  // deadline; true when none is.
  bool WaitUntilEmpty(std::chrono::steady_clock::time_point deadline);

 private:
  // A transfer's last movement, and whether EndIdle is cancelling it now (on which thread).
  struct Transfer {
    std::chrono::steady_clock::time_point last;
    std::optional<std::thread::id> cancelling;
  };
  const uint32_t idle_timeout_s_;
  Mutex mu_;
  CondVar cv_;
  absl::flat_hash_map<grpc::CallbackServerContext*, Transfer> transfers_ ABSL_GUARDED_BY(mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_TRANSFER_SET_H_
