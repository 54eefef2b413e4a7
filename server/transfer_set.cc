#include "server/transfer_set.h"

#include <vector>

#include "absl/time/time.h"
#include "spdlog/spdlog.h"

namespace ratslam::server {

void TransferSet::Add(grpc::CallbackServerContext* call) {
  MutexLock lock(&mu_);
  transfers_[call] = Transfer{.last = std::chrono::steady_clock::now(), .cancelling = std::nullopt};
}

void TransferSet::Touch(grpc::CallbackServerContext* call) {
  MutexLock lock(&mu_);
  if (auto it = transfers_.find(call); it != transfers_.end()) it->second.last = std::chrono::steady_clock::now();
}

void TransferSet::Remove(grpc::CallbackServerContext* call) {
  MutexLock lock(&mu_);
  for (;;) {
    auto it = transfers_.find(call);
    if (it == transfers_.end()) return;
    // The reactor goes after this returns: not while another thread's TryCancel uses it.
    if (!it->second.cancelling || *it->second.cancelling == std::this_thread::get_id()) {
      transfers_.erase(it);
      cv_.SignalAll();  // for WaitUntilEmpty
      return;
    }
    cv_.Wait(&mu_);
  }
}

bool TransferSet::WaitUntilEmpty(std::chrono::steady_clock::time_point deadline) {
  MutexLock lock(&mu_);
  while (!transfers_.empty()) {
    const auto now = std::chrono::steady_clock::now();
    if (now >= deadline) return false;
    cv_.WaitWithTimeout(&mu_, absl::FromChrono(deadline - now));
  }
  return true;
}

void TransferSet::EndIdle() {
  if (idle_timeout_s_ == 0) return;
  const auto deadline = std::chrono::steady_clock::now() - std::chrono::seconds(idle_timeout_s_);
  std::vector<grpc::CallbackServerContext*> idle;
  {
    MutexLock lock(&mu_);
    for (auto& [call, transfer] : transfers_) {
      if (transfer.last < deadline && !transfer.cancelling) {
        transfer.cancelling = std::this_thread::get_id();
        idle.push_back(call);
      }
    }
  }
  for (grpc::CallbackServerContext* call : idle) {
    {
      // An earlier cancel's reactions, run inline here, may have removed this one (and its
      // address may be a new call's now, which nobody marked).
      MutexLock lock(&mu_);
      auto it = transfers_.find(call);
      if (it == transfers_.end() || it->second.cancelling != std::this_thread::get_id()) continue;
    }
    spdlog::info("cancelled a map transfer idle for {} s", idle_timeout_s_);
    call->TryCancel();  // no lock held: its reactions may run here, Remove among them
  }
  MutexLock lock(&mu_);
  for (grpc::CallbackServerContext* call : idle) {
    // Still there unless removed inline; a new call at the same address was never marked.
    if (auto it = transfers_.find(call); it != transfers_.end()) it->second.cancelling.reset();
  }
  cv_.SignalAll();
}

}  // namespace ratslam::server
