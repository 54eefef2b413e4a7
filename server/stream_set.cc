#include "server/stream_set.h"

#include <vector>

#include "absl/time/time.h"

namespace ratslam::server {

void StreamSet::Add(const std::shared_ptr<OpenStream>& stream) {
  MutexLock lock(&mu_);
  streams_.insert(stream);
}

void StreamSet::Remove(const std::shared_ptr<OpenStream>& stream) {
  MutexLock lock(&mu_);
  streams_.erase(stream);
  cv_.SignalAll();
}

void StreamSet::EndIdle() {
  if (idle_timeout_s_ == 0) return;
  std::vector<std::shared_ptr<OpenStream>> streams;
  {
    // Copied out: ending a stream must not hold this lock (its reactor may remove it).
    MutexLock lock(&mu_);
    streams.assign(streams_.begin(), streams_.end());
  }
  const auto deadline = std::chrono::steady_clock::now() - std::chrono::seconds(idle_timeout_s_);
  for (const auto& stream : streams) stream->EndIfIdleSince(deadline, idle_timeout_s_);
}

void StreamSet::DrainAll() {
  std::vector<std::shared_ptr<OpenStream>> streams;
  {
    MutexLock lock(&mu_);
    streams.assign(streams_.begin(), streams_.end());
  }
  for (const auto& stream : streams) stream->Drain();
}

bool StreamSet::WaitUntilEmpty(std::chrono::steady_clock::time_point deadline) {
  MutexLock lock(&mu_);
  while (!streams_.empty()) {
    const auto now = std::chrono::steady_clock::now();
    if (now >= deadline) return false;
    cv_.WaitWithTimeout(&mu_, absl::FromChrono(deadline - now));
  }
  return true;
}

}  // namespace ratslam::server
