// Several cores for one local-view search.
#ifndef RATSLAM_CORE_SCAN_POOL_H_
#define RATSLAM_CORE_SCAN_POOL_H_

#include <cstdint>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "common/mutex.h"

#include "core/sad_scan.h"

namespace ratslam {

// Splits ScanTemplates over `threads` threads (the caller's and threads - 1 helpers kept
// for the pool's lifetime): each searches a contiguous range of templates with the same
// cutoff and exact pruning, and the results are merged by (SAD, id, offset), so the
// answer is the one-thread answer bit for bit. Maps smaller than kMinTemplatesPerThread
// per thread are searched by the caller alone: waking a helper costs more than it saves.
//
// Thread safety: Scan is called by one thread at a time.
class ScanPool {
 public:
  static constexpr uint32_t kMinTemplatesPerThread = 2048;

  // Starts threads - 1 helpers; throws std::system_error (starting none) when the system
  // refuses one.
  explicit ScanPool(int threads);
  ~ScanPool();
  ScanPool(const ScanPool&) = delete;
  ScanPool& operator=(const ScanPool&) = delete;

  int threads() const { return static_cast<int>(helpers_.size()) + 1; }

  // As ScanTemplates(geometry, cells, bounds, count, view, view_sum, cutoff).
  BestMatch Scan(const ScanGeometry& geometry, const uint8_t* cells, const RegionSumBounds* bounds, uint32_t count,
                 const uint8_t* view, int64_t view_sum, int64_t cutoff);

 private:
  struct Job {
    ScanGeometry geometry;
    const uint8_t* cells = nullptr;
    const RegionSumBounds* bounds = nullptr;
    const uint8_t* view = nullptr;
    int64_t view_sum = 0;
    int64_t cutoff = 0;
    size_t cell_count = 0;
    std::vector<uint32_t> begin;  // per part, parts() + 1 entries
  };
  BestMatch Part(size_t part) const;
  void Help(size_t part);
  void Stop();  // ends and joins the helpers

  Mutex mu_;
  CondVar start_, done_;
  uint64_t generation_ ABSL_GUARDED_BY(mu_) = 0;  // bumped per job
  size_t parts_ ABSL_GUARDED_BY(mu_) = 0;         // parts in the current job (helpers with index < parts_ - 1 work)
  size_t pending_ ABSL_GUARDED_BY(mu_) = 0;       // helpers still working on it
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  Job job_;  // written before a generation starts, read-only while it runs
  std::vector<BestMatch> results_;
  std::vector<std::thread> helpers_;
};

}  // namespace ratslam

#endif  // RATSLAM_CORE_SCAN_POOL_H_
