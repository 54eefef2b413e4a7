#include "server/executor.h"

#include <utility>

#include "absl/time/time.h"

namespace ratslam::server {

Executor::Executor(std::function<void()> tick, std::chrono::milliseconds period)
    : tick_(std::move(tick)), period_(period), thread_([this] { Loop(); }) {}

Executor::~Executor() {
  {
    MutexLock lock(&mu_);
    stopping_ = true;
    cv_.Signal();
  }
  thread_.join();
}

void Executor::Post(std::function<void()> task) {
  MutexLock lock(&mu_);
  tasks_.push_back(std::move(task));
  cv_.Signal();
}

void Executor::Loop() {
  auto next_tick = std::chrono::steady_clock::now() + period_;
  for (;;) {
    std::function<void()> task;
    {
      MutexLock lock(&mu_);
      while (!stopping_ && tasks_.empty()) {
        // With no tick there is nothing to wake for: a timed wait would find its tick
        // always due, and spin.
        if (!tick_) {
          cv_.Wait(&mu_);
          continue;
        }
        const auto now = std::chrono::steady_clock::now();
        if (now >= next_tick) break;
        cv_.WaitWithTimeout(&mu_, absl::FromChrono(next_tick - now));
      }
      if (!tasks_.empty()) {
        task = std::move(tasks_.front());
        tasks_.pop_front();
      } else if (stopping_) {
        return;
      }
    }
    if (task) task();
    if (tick_ && std::chrono::steady_clock::now() >= next_tick) {
      tick_();
      next_tick = std::chrono::steady_clock::now() + period_;
    }
  }
}

}  // namespace ratslam::server
