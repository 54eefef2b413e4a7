#include "tests/core/local_view_reference.h"

#include <cmath>
#include <cstdlib>

#include "gtest/gtest.h"

namespace ratslam::testing {

ReferenceMatch ReferenceSearch(const LocalViewOptions& o, const TemplateStore& store, std::span<const uint8_t> view) {
  const int x_size = o.template_x_size(), y_size = o.template_y_size();
  ReferenceMatch best;
  for (uint32_t id = 0; id < store.size(); ++id) {
    const auto t = store.cells(id);
    const int last = o.vt_panoramic() ? x_size - 1 : 2 * o.vt_shift_match();
    for (int off = 0; off <= last; off += o.vt_step_match()) {
      uint32_t sad = 0;
      for (int y = 0; y < y_size; ++y) {
        if (o.vt_panoramic()) {
          for (int x = 0; x < x_size; ++x) {
            sad += std::abs(view[y * x_size + x] - t[y * x_size + (x + off) % x_size]);
          }
        } else {
          const int s = o.vt_shift_match();
          for (int x = 0; x < x_size - 2 * s; ++x) {
            sad += std::abs(view[y * x_size + s + x] - t[y * x_size + off + x]);
          }
        }
      }
      if (!best.found || sad < best.sad) best = {true, id, sad, off};
    }
  }
  return best;
}

void ExpectAgreesWithReference(const LocalViewOptions& o, const TemplateStore& store, std::span<const uint8_t> view) {
  LocalViewMatcher matcher(o);
  const BestMatch fast = matcher.FindBest(store, view);
  const ReferenceMatch ref = ReferenceSearch(o, store, view);
  const bool two = UsesTwoThresholds(o);
  const double d = ref.found ? matcher.Distance(ref.sad) : INFINITY;
  const bool relevant =
      two ? (d <= o.vt_recognize_threshold() || d < o.vt_create_threshold()) : d <= o.vt_match_threshold();
  ASSERT_EQ(fast.found, relevant) << "reference d = " << d;
  if (relevant) {
    EXPECT_EQ(fast.id, ref.id);
    EXPECT_EQ(fast.sad, ref.sad);
    EXPECT_EQ(matcher.offsets()[fast.offset_index], ref.offset);
  }
}

LocalViewOptions TemplateOptions(int x, int y, int shift, int step, bool panoramic) {
  LocalViewOptions o;
  o.set_template_x_size(x);
  o.set_template_y_size(y);
  o.set_vt_shift_match(shift);
  o.set_vt_step_match(step);
  o.set_vt_panoramic(panoramic);
  return o;
}

std::vector<LandmarkEvent> RunViews(const LocalViewOptions& o, const std::vector<std::vector<uint8_t>>& views,
                                    TemplateStore* store_out) {
  LocalViewMatcher matcher(o);
  TemplateStore store(matcher.cell_count());
  std::vector<LandmarkEvent> events;
  for (const auto& view : views) {
    LandmarkEvent e = matcher.Decide(matcher.FindBest(store, view), store.size(), true);
    if (e.kind == LandmarkKind::kCreated) store.Add(view, matcher.Bounds(view));
    events.push_back(e);
  }
  if (store_out != nullptr) *store_out = store;
  return events;
}

}  // namespace ratslam::testing
