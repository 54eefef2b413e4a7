// The hot loop of the local view cells: one view against every stored template, at every
// horizontal offset, with the exact pruning of LocalViewMatcher::FindBest. Vectorised with
// Highway, dispatched at run time to the best instruction set of the machine (SSE4, AVX2,
// AVX-512); the integer sums are exact, so every target decides identically.
#ifndef RATSLAM_CORE_SAD_SCAN_H_
#define RATSLAM_CORE_SAD_SCAN_H_

#include <cstddef>
#include <cstdint>

#include "core/local_view.h"

namespace ratslam {

// Bytes that may be read past the end of a view or of the last template (whole vectors
// are loaded and the lanes beyond the compared columns ignored); buffers passed to
// ScanTemplates must have this many readable bytes after them.
inline constexpr size_t kScanPadding = 64;

struct ScanGeometry {
  int x_size = 0;                // template width (row stride of views and templates)
  int y_size = 0;                // rows
  int view_start = 0;            // first compared view column (vt_shift_match)
  int columns = 0;               // compared columns
  const int* offsets = nullptr;  // template column offsets tried, in order
  size_t offset_count = 0;
  // Panoramic: every view column against template column (c + offset) mod x_size
  // (view_start and columns unused).
  bool panoramic = false;
};

// The search over templates [0, count) stored flat at `cells`: the template of
// smallest SAD <= `cutoff` (ties: lower id, then lower offset index), skipping templates
// whose region-sum bound already exceeds the cutoff. The same result as the scalar loop.
BestMatch ScanTemplates(const ScanGeometry& geometry, const uint8_t* cells, const RegionSumBounds* bounds,
                        uint32_t count, const uint8_t* view, int64_t view_sum, int64_t cutoff);

// The instruction set ScanTemplates runs on here ("AVX2", "AVX3", ...), for reports.
const char* ScanTarget();

}  // namespace ratslam

#endif  // RATSLAM_CORE_SAD_SCAN_H_
