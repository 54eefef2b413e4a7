// The streams open on one server, for its housekeeping: ended when idle past
// limits.session_idle_timeout_s (the control tick), drained at shutdown, and waited for
// before the server's context goes. Holds no lock while it calls a stream (a stream's
// reactor may remove itself from inside the call).
#ifndef RATSLAM_SERVER_STREAM_SET_H_
#define RATSLAM_SERVER_STREAM_SET_H_

#include <chrono>
#include <cstdint>
#include <memory>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_set.h"
#include "common/mutex.h"

namespace ratslam::server {

// An open stream, as the server's housekeeping sees it.
class OpenStream {
 public:
  virtual ~OpenStream() = default;
  // Ends the stream after its queued frames (server shutdown).
  virtual void Drain() = 0;
  // Ends the stream when nothing came from its client since `deadline`.
  virtual void EndIfIdleSince(std::chrono::steady_clock::time_point deadline, uint32_t timeout_s) = 0;
};

class StreamSet {
 public:
  // `idle_timeout_s` zero: no stream is ended for being idle.
  explicit StreamSet(uint32_t idle_timeout_s) : idle_timeout_s_(idle_timeout_s) {}
  StreamSet(const StreamSet&) = delete;
  StreamSet& operator=(const StreamSet&) = delete;

  void Add(const std::shared_ptr<OpenStream>& stream);
  void Remove(const std::shared_ptr<OpenStream>& stream);
  // Ends the streams idle for the timeout.
  void EndIdle();
  // Has every stream finish its queued frames and end.
  void DrainAll();
  // Waits until no stream is open, or the deadline; true when none is.
  bool WaitUntilEmpty(std::chrono::steady_clock::time_point deadline);

 private:
  const uint32_t idle_timeout_s_;
  Mutex mu_;
  CondVar cv_;
  absl::flat_hash_set<std::shared_ptr<OpenStream>> streams_ ABSL_GUARDED_BY(mu_);
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_STREAM_SET_H_
