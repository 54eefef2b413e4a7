// One thread running posted tasks in order: where the server does what may block (the
// store, loading maps) so that gRPC's threads never do.
#ifndef RATSLAM_SERVER_EXECUTOR_H_
#define RATSLAM_SERVER_EXECUTOR_H_

#include <chrono>
#include <deque>
#include <functional>
#include <thread>

#include "absl/base/thread_annotations.h"
#include "common/mutex.h"

namespace ratslam::server {

class Executor {
 public:
  // `tick`, when set, also runs every `period` while the executor is idle or between tasks.
  explicit Executor(std::function<void()> tick = {}, std::chrono::milliseconds period = std::chrono::seconds(1));
  ~Executor();  // runs what is queued, then joins
  Executor(const Executor&) = delete;
  Executor& operator=(const Executor&) = delete;

  void Post(std::function<void()> task);

 private:
  void Loop();

  std::function<void()> tick_;
  std::chrono::milliseconds period_;
  Mutex mu_;
  CondVar cv_;
  std::deque<std::function<void()>> tasks_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::thread thread_;
};

}  // namespace ratslam::server

#endif  // RATSLAM_SERVER_EXECUTOR_H_
