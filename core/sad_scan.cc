// Compiled once per SIMD target by Highway's foreach_target.
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "core/sad_scan.cc"
#include "hwy/foreach_target.h"  // IWYU pragma: keep

#include <algorithm>
#include <limits>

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

// |a - b| summed in groups of 8 lanes. x86 has it in one instruction (psadbw), which
// Highway 1.0 does not expose; elsewhere two saturated subtractions give |a - b|.
template <class V>
HWY_INLINE auto SumsOf8AbsDiff(V a, V b) {
#if HWY_ARCH_X86 && HWY_TARGET != HWY_SCALAR && HWY_TARGET != HWY_EMU128
  using D64 = hn::Repartition<uint64_t, hn::DFromV<V>>;
  if constexpr (sizeof(a.raw) == 64) {
#if HWY_TARGET <= HWY_AVX3
    return hn::VFromD<D64>{_mm512_sad_epu8(a.raw, b.raw)};
#endif
  } else if constexpr (sizeof(a.raw) == 32) {
#if HWY_TARGET <= HWY_AVX2
    return hn::VFromD<D64>{_mm256_sad_epu8(a.raw, b.raw)};
#endif
  } else {
    return hn::VFromD<D64>{_mm_sad_epu8(a.raw, b.raw)};
  }
#else
  return hn::SumsOf8(hn::Or(hn::SaturatedSub(a, b), hn::SaturatedSub(b, a)));
#endif
}

// The SAD of one row segment of `full` whole vectors and a last one masked by `tail`,
// added to `acc`.
template <class D, class M, class V64>
HWY_INLINE V64 AddSegment(D d, const uint8_t* v, const uint8_t* t, size_t full, M tail, V64 acc) {
  const size_t n = hn::Lanes(d);
  for (size_t j = 0; j < full; ++j)
    acc = hn::Add(acc, SumsOf8AbsDiff(hn::LoadU(d, v + j * n), hn::LoadU(d, t + j * n)));
  const auto va = hn::IfThenElseZero(tail, hn::LoadU(d, v + full * n));
  const auto vb = hn::IfThenElseZero(tail, hn::LoadU(d, t + full * n));
  return hn::Add(acc, SumsOf8AbsDiff(va, vb));
}

// The SAD of the view against one template at offset index k over rows [0, rows), stopping
// once the partial sum exceeds `cutoff` (and returning that partial sum). `row_sad(tmpl,
// k, y, acc)` adds row y's differences to `acc`.
template <class D64, class RowSad>
HWY_INLINE int64_t SadRows(D64 d64, const uint8_t* tmpl, size_t k, int rows, int64_t cutoff, const RowSad& row_sad) {
  int64_t sad = 0;
  for (int y = 0; y < rows; ++y) {
    sad += static_cast<int64_t>(hn::GetLane(hn::SumOfLanes(d64, row_sad(tmpl, k, y, hn::Zero(d64)))));
    if (sad > cutoff) return sad;
  }
  return sad;
}

// How many rows the first look at a template sums before it looks at the cutoff. Most
// templates are rejected at every offset within a few rows; looking after each row, as
// the exact search does, costs a horizontal sum and a branch per row and offset, and the
// branch goes one way or the other from one offset to the next. So the scan first sums
// `rows()` rows at every offset without looking, and only if one of those partial sums is
// still within the cutoff does it search the template row by row. The depth follows the
// templates: one row deeper after a template survived the first look, one row shallower
// after a run of templates rejected by it. Neither look changes a decision: a partial sum
// above the cutoff rejects the offset in both.
class FirstLook {
 public:
  explicit FirstLook(int max_rows) : max_rows_(max_rows) {}
  int rows() const { return rows_; }
  void Rejected() {
    if (++rejected_ < kRun) return;
    rejected_ = 0;
    if (rows_ > 1) --rows_;
  }
  void Survived() {
    rejected_ = 0;
    if (rows_ < max_rows_) ++rows_;
  }

 private:
  static constexpr int kRun = 32;  // rejections before trying a shallower look
  int max_rows_;
  int rows_ = 1;
  int rejected_ = 0;
};

// FindBest's loop: the region-sum bound, the first look, then every offset of each
// template that passes them, the cutoff tightening to the best so far.
template <class D64, class RowSad>
HWY_INLINE BestMatch Scan(D64 d64, const ScanGeometry& g, const uint8_t* cells, const RegionSumBounds* bounds,
                          uint32_t count, int64_t view_sum, int64_t cutoff, const RowSad& row_sad) {
  const size_t cell_count = static_cast<size_t>(g.x_size) * static_cast<size_t>(g.y_size);
  BestMatch best;
  FirstLook look(g.y_size);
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
    const int first_rows = look.rows();
    // Two offsets per horizontal sum, one in each half of the 64-bit lanes: a template
    // has at most 65536 cells (core/options.cc) of at most 255 each, so a sum stays below
    // 2^24 and the halves do not mix.
    uint64_t least = std::numeric_limits<uint64_t>::max();
    size_t j = 0;
    for (; j + 1 < g.offset_count; j += 2) {
      auto sum_a = hn::Zero(d64);
      auto sum_b = hn::Zero(d64);
      for (int y = 0; y < first_rows; ++y) {
        sum_a = row_sad(tmpl, j, y, sum_a);
        sum_b = row_sad(tmpl, j + 1, y, sum_b);
      }
      const uint64_t both = hn::GetLane(hn::SumOfLanes(d64, hn::Add(sum_a, hn::ShiftLeft<32>(sum_b))));
      least = std::min({least, both & 0xffffffffu, both >> 32});
    }
    if (j < g.offset_count) {
      auto sum_a = hn::Zero(d64);
      for (int y = 0; y < first_rows; ++y) sum_a = row_sad(tmpl, j, y, sum_a);
      least = std::min(least, static_cast<uint64_t>(hn::GetLane(hn::SumOfLanes(d64, sum_a))));
    }
    if (static_cast<int64_t>(least) > cutoff) {
      look.Rejected();
      continue;
    }
    look.Survived();
    for (size_t k = 0; k < g.offset_count; ++k) {
      const int64_t sad = SadRows(d64, tmpl, k, g.y_size, cutoff, row_sad);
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
  const hn::Repartition<uint64_t, decltype(d)> d64;
  const size_t n = hn::Lanes(d);
  const size_t stride = static_cast<size_t>(g.x_size);
  if (!g.panoramic) {
    // The view's compared columns against the template from the offset: one run per row,
    // the same for every offset.
    const size_t columns = static_cast<size_t>(g.columns);
    const size_t full = columns / n;
    const auto tail = hn::FirstN(d, columns - full * n);
    const uint8_t* v0 = view + g.view_start;
    return Scan(d64, g, cells, bounds, count, view_sum, cutoff, [&](const uint8_t* tmpl, size_t k, int y, auto acc) {
      const size_t row = static_cast<size_t>(y) * stride;
      return AddSegment(d, v0 + row, tmpl + g.offsets[k] + row, full, tail, acc);
    });
  }
  // Panoramic: view column c against template column (c + offset) mod width, in two runs.
  return Scan(d64, g, cells, bounds, count, view_sum, cutoff, [&](const uint8_t* tmpl, size_t k, int y, auto acc) {
    const size_t o = static_cast<size_t>(g.offsets[k]);
    const size_t full1 = (stride - o) / n;
    const auto tail1 = hn::FirstN(d, stride - o - full1 * n);
    const size_t full2 = o / n;
    const auto tail2 = hn::FirstN(d, o - full2 * n);
    const size_t row = static_cast<size_t>(y) * stride;
    acc = AddSegment(d, view + row, tmpl + row + o, full1, tail1, acc);
    return AddSegment(d, view + row + (stride - o), tmpl + row, full2, tail2, acc);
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
