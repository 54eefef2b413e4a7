#include "common/frame_memory.h"

#include <malloc.h>

// Sanitizers bring their own allocator, which glibc's mallopt would not reach.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define RATSLAM_OWN_ALLOCATOR 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define RATSLAM_OWN_ALLOCATOR 1
#endif
#endif

namespace ratslam {

bool KeepFrameMemory() {
#ifdef RATSLAM_OWN_ALLOCATOR
  return false;
#else
  // glibc's dynamic thresholds stop at 32 MiB (mmap) and twice that (trim); setting
  // either turns the adaptation off.
  constexpr int kMmapThreshold = 32 << 20;
  constexpr int kTrimThreshold = 64 << 20;
  const bool mmap_set = mallopt(M_MMAP_THRESHOLD, kMmapThreshold) == 1;
  const bool trim_set = mallopt(M_TRIM_THRESHOLD, kTrimThreshold) == 1;
  return mmap_set && trim_set;
#endif
}

}  // namespace ratslam
