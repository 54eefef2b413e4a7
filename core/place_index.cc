// Compiled once per SIMD target by Highway's foreach_target.
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "core/place_index.cc"
#include "hwy/foreach_target.h"  // IWYU pragma: keep

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "core/place_index.h"
#include "hwy/highway.h"

HWY_BEFORE_NAMESPACE();
namespace ratslam {
namespace HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

// The SAD of `query` against `count` descriptors of `size` bytes stored `size` apart,
// as means: whole vectors first, the last bytes one by one (a descriptor's size is
// rarely not a multiple of the vector).
void DistancesImpl(const uint8_t* query, const uint8_t* descriptors, size_t size, size_t count, float* out) {
  const hn::ScalableTag<uint8_t> d;
  const hn::Repartition<uint64_t, decltype(d)> d64;
  const size_t lanes = hn::Lanes(d);
  const size_t full = size / lanes * lanes;
  const float scale = 1.0f / static_cast<float>(size);
  for (size_t p = 0; p < count; ++p) {
    const uint8_t* t = descriptors + p * size;
    auto acc = hn::Zero(d64);
    for (size_t i = 0; i < full; i += lanes) {
      const auto a = hn::LoadU(d, query + i);
      const auto b = hn::LoadU(d, t + i);
      acc = hn::Add(acc, hn::SumsOf8(hn::Or(hn::SaturatedSub(a, b), hn::SaturatedSub(b, a))));
    }
    uint64_t sad = hn::GetLane(hn::SumOfLanes(d64, acc));
    for (size_t i = full; i < size; ++i) sad += static_cast<uint64_t>(std::abs(int{query[i]} - int{t[i]}));
    out[p] = static_cast<float>(sad) * scale;
  }
}

}  // namespace HWY_NAMESPACE
}  // namespace ratslam
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace ratslam {

HWY_EXPORT(DistancesImpl);

PlaceDescriber::PlaceDescriber(int x_size, int y_size, int patch_size)
    : x_size_(x_size), y_size_(y_size), patch_size_(patch_size) {}

void PlaceDescriber::Describe(std::span<const uint8_t> view, std::span<uint8_t> descriptor) const {
  const int px = patch_size_ > 0 ? patch_size_ : x_size_;
  const int py = patch_size_ > 0 ? patch_size_ : y_size_;
  for (int y0 = 0; y0 < y_size_; y0 += py) {
    const int y1 = std::min(y0 + py, y_size_);
    for (int x0 = 0; x0 < x_size_; x0 += px) {
      const int x1 = std::min(x0 + px, x_size_);
      double sum = 0, sum2 = 0;
      for (int y = y0; y < y1; ++y) {
        for (int x = x0; x < x1; ++x) {
          const double v = view[static_cast<size_t>(y) * x_size_ + x];
          sum += v;
          sum2 += v * v;
        }
      }
      const double n = static_cast<double>((y1 - y0) * (x1 - x0));
      const double mean = sum / n;
      // A flat patch (a wall, the sky, a lens cap) has no structure to keep: it maps to 128.
      // The floor on the deviation keeps sensor noise in near-flat patches from being
      // stretched into structure.
      const double deviation = std::sqrt(std::max(0.0, sum2 / n - mean * mean));
      const double gain = 32.0 / std::max(deviation, 2.0);
      for (int y = y0; y < y1; ++y) {
        for (int x = x0; x < x1; ++x) {
          const size_t i = static_cast<size_t>(y) * x_size_ + x;
          const double q = std::round(128.0 + (view[i] - mean) * gain);
          descriptor[i] = static_cast<uint8_t>(std::clamp(q, 0.0, 255.0));
        }
      }
    }
  }
}

PlaceIndex::PlaceIndex(size_t descriptor_size) : descriptor_size_(descriptor_size) {}

uint32_t PlaceIndex::Add(std::span<const uint8_t> descriptor, const Place& place) {
  const uint32_t id = size();
  descriptors_.insert(descriptors_.end(), descriptor.begin(), descriptor.end());
  places_.push_back(place);
  if (place.run == runs_.size()) runs_.emplace_back();
  ranks_.push_back(static_cast<uint32_t>(runs_[place.run].size()));
  runs_[place.run].push_back(id);
  return id;
}

void PlaceIndex::Reserve(uint32_t places) {
  descriptors_.reserve(static_cast<size_t>(places) * descriptor_size_);
  places_.reserve(places);
  ranks_.reserve(places);
}

void PlaceIndex::Distances(std::span<const uint8_t> descriptor, std::span<float> out) const {
  HWY_DYNAMIC_DISPATCH(DistancesImpl)(descriptor.data(), descriptors_.data(), descriptor_size_, places_.size(),
                                      out.data());
}

size_t PlaceIndex::bytes() const {
  size_t total = descriptors_.capacity() + places_.capacity() * sizeof(Place) + ranks_.capacity() * sizeof(uint32_t);
  for (const std::vector<uint32_t>& r : runs_) total += sizeof(r) + r.capacity() * sizeof(uint32_t);
  return total;
}

}  // namespace ratslam
#endif  // HWY_ONCE
