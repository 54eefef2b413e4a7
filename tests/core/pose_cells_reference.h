// The pose-cell network's step as it was before it was restricted to the active layers: the
// full-volume computation, every cell in every pass. Kept as the reference the fast
// network must equal bit for bit (tests/core/pose_cells_test.cc); not part of the engine.
// Injection (OnLandmark) did not change and is the network's own.
#ifndef RATSLAM_TESTS_CORE_POSE_CELLS_REFERENCE_H_
#define RATSLAM_TESTS_CORE_POSE_CELLS_REFERENCE_H_

#include <cstdint>
#include <vector>

#include "core/options.h"
#include "core/pose_cells.h"

namespace ratslam::testing {

class ReferencePoseCellNetwork {
 public:
  // `options` must be valid (ValidateOptions).
  explicit ReferencePoseCellNetwork(const PoseCellOptions& options);

  ReferencePoseCellNetwork(const ReferencePoseCellNetwork&) = delete;
  ReferencePoseCellNetwork& operator=(const ReferencePoseCellNetwork&) = delete;

  int dim_xy() const { return dim_xy_; }
  int dim_th() const { return dim_th_; }
  size_t cell_count() const { return static_cast<size_t>(dim_xy_) * dim_xy_ * dim_th_; }

  // All activity in the centre cell (floor(dim / 2) on each axis), as OpenRatSLAM starts.
  PoseCellState InitialState() const;

  // One network iteration: excitation, inhibition, global inhibition, normalisation, then
  // path integration by `translation_m` metres along each cell's heading and
  // `rotation_rad` radians, then decoding of the peak.
  void Step(PoseCellState& state, double translation_m, double rotation_rad);

 private:
  void Convolve(const std::vector<double>& kernel, const std::vector<double>& in, std::vector<double>& out);
  void Translate(PoseCellState& state, double cells);
  void Rotate(PoseCellState& state, double cells);
  void Decode(PoseCellState& state) const;
  size_t Index(int x, int y, int th) const {
    return static_cast<size_t>(x) + static_cast<size_t>(y) * dim_xy_ + static_cast<size_t>(th) * dim_xy_ * dim_xy_;
  }

  PoseCellOptions options_;
  int dim_xy_;
  int dim_th_;
  std::vector<double> excite_kernel_;  // 1-D, normalised; the 3-D kernel is its cube
  std::vector<double> inhibit_kernel_;
  std::vector<double> cos_th_, sin_th_;  // heading of each theta layer
  std::vector<double> sin_xy_, cos_xy_;  // angle of each x (or y) cell on its ring
  std::vector<double> a_, b_, c_;        // scratch, cell_count() each
  std::vector<double> layer_;            // scratch, one theta layer
};

}  // namespace ratslam::testing

#endif  // RATSLAM_TESTS_CORE_POSE_CELLS_REFERENCE_H_
