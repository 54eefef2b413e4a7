#include "core/scan_pool.h"

#include <algorithm>

namespace ratslam {
namespace {

// Whether `a` beats `b` as the search would have ranked them: smaller SAD, then lower id
// (parts are merged in id order, so equal SADs keep the earlier part's template).
bool Better(const BestMatch& a, const BestMatch& b) {
  if (!a.found) return false;
  if (!b.found) return true;
  return a.sad < b.sad;
}

}  // namespace

ScanPool::ScanPool(int threads) {
  const int helpers = std::max(threads, 1) - 1;
  results_.resize(static_cast<size_t>(helpers) + 1);
  try {
    for (int i = 0; i < helpers; ++i) {
      helpers_.emplace_back([this, part = static_cast<size_t>(i) + 1] { Help(part); });
    }
  } catch (...) {
    // No destructor runs for a constructor that throws: stop the helpers that started.
    Stop();
    throw;
  }
}

ScanPool::~ScanPool() { Stop(); }

void ScanPool::Stop() {
  {
    MutexLock lock(&mu_);
    stop_ = true;
    start_.SignalAll();
  }
  for (std::thread& t : helpers_) t.join();
  helpers_.clear();
}

BestMatch ScanPool::Part(size_t part) const {
  const uint32_t begin = job_.begin[part];
  const uint32_t end = job_.begin[part + 1];
  BestMatch best = ScanTemplates(job_.geometry, job_.cells + static_cast<size_t>(begin) * job_.cell_count,
                                 job_.bounds + begin, end - begin, job_.view, job_.view_sum, job_.cutoff);
  if (best.found) best.id += begin;
  return best;
}

void ScanPool::Help(size_t part) {
  uint64_t seen = 0;
  for (;;) {
    {
      MutexLock lock(&mu_);
      while (!stop_ && !(generation_ != seen && part < parts_)) start_.Wait(&mu_);
      if (stop_) return;
      seen = generation_;
    }
    results_[part] = Part(part);
    {
      MutexLock lock(&mu_);
      if (--pending_ == 0) done_.Signal();
    }
  }
}

BestMatch ScanPool::Scan(const ScanGeometry& geometry, const uint8_t* cells, const RegionSumBounds* bounds,
                         uint32_t count, const uint8_t* view, int64_t view_sum, int64_t cutoff) {
  const size_t parts = std::min<size_t>(helpers_.size() + 1, std::max<uint32_t>(count / kMinTemplatesPerThread, 1));
  if (parts == 1) return ScanTemplates(geometry, cells, bounds, count, view, view_sum, cutoff);
  job_.geometry = geometry;
  job_.cells = cells;
  job_.bounds = bounds;
  job_.view = view;
  job_.view_sum = view_sum;
  job_.cutoff = cutoff;
  job_.cell_count = static_cast<size_t>(geometry.x_size) * static_cast<size_t>(geometry.y_size);
  job_.begin.resize(parts + 1);
  for (size_t p = 0; p <= parts; ++p) job_.begin[p] = static_cast<uint32_t>(uint64_t{count} * p / parts);
  {
    MutexLock lock(&mu_);
    ++generation_;
    parts_ = parts;
    pending_ = parts - 1;
    start_.SignalAll();
  }
  results_[0] = Part(0);
  {
    MutexLock lock(&mu_);
    while (pending_ != 0) done_.Wait(&mu_);
  }
  BestMatch best = results_[0];
  for (size_t p = 1; p < parts; ++p) {
    if (Better(results_[p], best)) best = results_[p];
  }
  return best;
}

}  // namespace ratslam
