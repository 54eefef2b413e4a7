// The local view's search without its shortcuts, and the small helpers of the tests that
// check the real search against it: tests/core/local_view_test.cc (on random views, in
// core_tests) and tests/core/real_images_test.cc (on Nordland frames, in core_image_tests).
#ifndef RATSLAM_TESTS_CORE_LOCAL_VIEW_REFERENCE_H_
#define RATSLAM_TESTS_CORE_LOCAL_VIEW_REFERENCE_H_

#include <cstdint>
#include <span>
#include <vector>

#include "core/local_view.h"
#include "core/options.h"

namespace ratslam::testing {

// The exhaustive scalar reference: every template, every offset, no pruning.
struct ReferenceMatch {
  bool found = false;
  uint32_t id = 0;
  uint32_t sad = 0;
  int offset = 0;
};

ReferenceMatch ReferenceSearch(const LocalViewOptions& o, const TemplateStore& store, std::span<const uint8_t> view);

// The pruned search must agree with the exhaustive reference on every decision.
void ExpectAgreesWithReference(const LocalViewOptions& o, const TemplateStore& store, std::span<const uint8_t> view);

// Options for x by y templates compared at shifts up to `shift`, every `step` cells.
LocalViewOptions TemplateOptions(int x, int y, int shift, int step, bool panoramic = false);

// Runs views through the local view cells alone, storing created templates.
std::vector<LandmarkEvent> RunViews(const LocalViewOptions& o, const std::vector<std::vector<uint8_t>>& views,
                                    TemplateStore* store_out = nullptr);

}  // namespace ratslam::testing

#endif  // RATSLAM_TESTS_CORE_LOCAL_VIEW_REFERENCE_H_
