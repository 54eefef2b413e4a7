// Compiled once per SIMD target by Highway's foreach_target.
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "core/sad_scan.cc"
#include "hwy/foreach_target.h"  // IWYU pragma: keep

#include <algorithm>

#include "core/sad_scan.h"
#include "hwy/cache_control.h"
#include "hwy/highway.h"

HWY_BEFORE_NAMESPACE();
namespace ratslam {
namespace HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

// How far ahead the scan prefetches, and how much of each template (most are rejected
// within their first rows).
constexpr size_t kPrefetchTemplates = 8;
constexpr size_t kPrefetchBytes = 256;

// |a - b| summed in groups of 8 lanes, added to `acc`.
template <class D, class V64>
HWY_INLINE V64 AddAbsDiff(D d, const uint8_t* a, const uint8_t* b, V64 acc) {
  const auto va = hn::LoadU(d, a);
  const auto vb = hn::LoadU(d, b);
  return hn::Add(acc, hn::SumsOf8(hn::Or(hn::SaturatedSub(va, vb), hn::SaturatedSub(vb, va))));
}

// The SAD of one row segment of `full` whole vectors and a last one masked by `tail`,
// added to `acc`.
template <class D, class M, class V64>
HWY_INLINE V64 AddSegment(D d, const uint8_t* v, const uint8_t* t, size_t full, M tail, V64 acc) {
  const size_t n = hn::Lanes(d);
  for (size_t j = 0; j < full; ++j) acc = AddAbsDiff(d, v + j * n, t + j * n, acc);
  const auto va = hn::LoadU(d, v + full * n);
  const auto vb = hn::LoadU(d, t + full * n);
  return hn::Add(acc,
                 hn::SumsOf8(hn::IfThenElseZero(tail, hn::Or(hn::SaturatedSub(va, vb), hn::SaturatedSub(vb, va)))));
}

// Row sums of absolute differences of the view against one template at one offset,
// stopping once the partial sum exceeds `cutoff` (and returning that partial sum).
// `row_sad(v, t, acc)` adds one row's differences to `acc`.
template <class D, class RowSad>
HWY_INLINE int64_t SadRows(D /*d*/, size_t stride, int rows, const uint8_t* view, const uint8_t* tmpl, int64_t cutoff,
                           const RowSad& row_sad) {
  const hn::Repartition<uint64_t, D> d64;
  int64_t sad = 0;
  for (int y = 0; y < rows; ++y) {
    const auto acc =
        row_sad(view + static_cast<size_t>(y) * stride, tmpl + static_cast<size_t>(y) * stride, hn::Zero(d64));
    sad += static_cast<int64_t>(hn::GetLane(hn::SumOfLanes(d64, acc)));
    if (sad > cutoff) return sad;
  }
  return sad;
}

// FindBest's loop: the region-sum bound, then every offset of every template that passes
// it, the cutoff tightening to the best so far. `sad_at(tmpl, k, cutoff)` gives the SAD at
// offset index k.
template <class SadAt>
HWY_INLINE BestMatch Scan(const ScanGeometry& g, const uint8_t* cells, const RegionSumBounds* bounds, uint32_t count,
                          int64_t view_sum, int64_t cutoff, const SadAt& sad_at) {
  const size_t cell_count = static_cast<size_t>(g.x_size) * static_cast<size_t>(g.y_size);
  BestMatch best;
  for (uint32_t id = 0; id < count; ++id) {
    const RegionSumBounds& b = bounds[id];
    const int64_t lower = std::max<int64_t>({view_sum - b.hi, int64_t{b.lo} - view_sum, 0});
    if (lower > cutoff) continue;
    const uint8_t* tmpl = cells + static_cast<size_t>(id) * cell_count;
    // Large maps do not fit the caches, and the early exit reads templates in short
    // bursts that the hardware prefetcher does not foresee.
    const uint8_t* ahead = tmpl + kPrefetchTemplates * cell_count;
    if (id + kPrefetchTemplates < count) {
      for (size_t line = 0; line < kPrefetchBytes && line < cell_count; line += 64) hwy::Prefetch(ahead + line);
    }
    for (size_t k = 0; k < g.offset_count; ++k) {
      const int64_t sad = sad_at(tmpl, k, cutoff);
      if (sad <= cutoff) {
        best = {true, id, static_cast<uint32_t>(sad), static_cast<int>(k)};
        cutoff = sad - 1;
        if (cutoff < 0) return best;  // a perfect match cannot be beaten
      }
    }
  }
  return best;
}

BestMatch ScanTemplatesImpl(const ScanGeometry& g, const uint8_t* cells, const RegionSumBounds* bounds, uint32_t count,
                            const uint8_t* view, int64_t view_sum, int64_t cutoff) {
  const hn::ScalableTag<uint8_t> d;
  const size_t n = hn::Lanes(d);
  const size_t stride = static_cast<size_t>(g.x_size);
  if (!g.panoramic) {
    // The view's compared columns against the template from the offset: one run per row,
    // the same for every offset.
    const size_t columns = static_cast<size_t>(g.columns);
    const size_t full = columns / n;
    const auto tail = hn::FirstN(d, columns - full * n);
    const uint8_t* v0 = view + g.view_start;
    return Scan(g, cells, bounds, count, view_sum, cutoff, [&](const uint8_t* tmpl, size_t k, int64_t limit) {
      const uint8_t* t0 = tmpl + g.offsets[k];
      return SadRows(d, stride, g.y_size, v0, t0, limit, [&](const uint8_t* v, const uint8_t* t, auto acc) {
        return AddSegment(d, v, t, full, tail, acc);
      });
    });
  }
  // Panoramic: view column c against template column (c + offset) mod width, in two runs.
  return Scan(g, cells, bounds, count, view_sum, cutoff, [&](const uint8_t* tmpl, size_t k, int64_t limit) {
    const size_t o = static_cast<size_t>(g.offsets[k]);
    const size_t full1 = (stride - o) / n;
    const auto tail1 = hn::FirstN(d, stride - o - full1 * n);
    const size_t full2 = o / n;
    const auto tail2 = hn::FirstN(d, o - full2 * n);
    return SadRows(d, stride, g.y_size, view, tmpl, limit, [&](const uint8_t* v, const uint8_t* t, auto acc) {
      acc = AddSegment(d, v, t + o, full1, tail1, acc);
      return AddSegment(d, v + (stride - o), t, full2, tail2, acc);
    });
  });
}

const char* ScanTargetImpl() { return hwy::TargetName(HWY_TARGET); }

}  // namespace HWY_NAMESPACE
}  // namespace ratslam
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace ratslam {

HWY_EXPORT(ScanTemplatesImpl);
HWY_EXPORT(ScanTargetImpl);

BestMatch ScanTemplates(const ScanGeometry& geometry, const uint8_t* cells, const RegionSumBounds* bounds,
                        uint32_t count, const uint8_t* view, int64_t view_sum, int64_t cutoff) {
  return HWY_DYNAMIC_DISPATCH(ScanTemplatesImpl)(geometry, cells, bounds, count, view, view_sum, cutoff);
}

const char* ScanTarget() { return HWY_DYNAMIC_DISPATCH(ScanTargetImpl)(); }

}  // namespace ratslam
#endif  // HWY_ONCE
