// The pose cell network: a 3-D continuous attractor network over (x, y, theta) that
// performs path integration and is reset by energy injected at recognised landmarks.
#ifndef RATSLAM_CORE_POSE_CELLS_H_
#define RATSLAM_CORE_POSE_CELLS_H_

#include <cstdint>
#include <optional>
#include <vector>

#include "core/options.h"

namespace ratslam {

// How habituated one template is (OpenRatSLAM's per-template `decay`).
struct TemplateDecay {
  uint32_t template_id;
  double decay;
};

// One agent's pose cells. Coordinates are in cells: x, y in [0, pc_dim_xy), th in
// [0, pc_dim_th), th = k meaning heading k * 2 pi / pc_dim_th.
struct PoseCellState {
  int dim_xy = 0;
  int dim_th = 0;
  // Activity of cell (x, y, th) at x + y * dim_xy + th * dim_xy^2. Sums to 1.
  std::vector<double> activity;
  // Decoded peak (population vector around the most active cell).
  double best_x = 0;
  double best_y = 0;
  double best_th = 0;
  // Heading offset in cells of the last view that injected energy; experience distances
  // are measured with the heading corrected by it.
  double vt_delta_th = 0;
  // Templates whose decay is above the floor vt_active_decay, ids ascending. Every other
  // template is at the floor, so the list stays short however large the map grows.
  std::vector<TemplateDecay> decays;
  // The landmark of the latest frame that had one, and the one before.
  std::optional<uint32_t> current_template;
  std::optional<uint32_t> previous_template;
};

// Rows [begin, begin + count) of a theta layer, wrapping past the last row to the first.
struct PoseCellRows {
  int begin = 0;
  int count = 0;
};

// The network's fixed parts (kernels, lookup tables) and the operations on a state.
//
// Excitation and inhibition convolve the activity with normalised 3-D Gaussians; both are
// separable, so each is three 1-D circular convolutions (lines without activity are
// skipped). Path integration shifts every theta layer along its own heading with bilinear
// interpolation, then shifts theta; any displacement is supported, not only up to one cell
// as in OpenRatSLAM.
//
// Thread safety: not thread-safe (scratch buffers); one per thread. States are independent.
class PoseCellNetwork {
 public:
  // `options` must be valid (ValidateOptions).
  explicit PoseCellNetwork(const PoseCellOptions& options);

  PoseCellNetwork(const PoseCellNetwork&) = delete;
  PoseCellNetwork& operator=(const PoseCellNetwork&) = delete;

  int dim_xy() const { return dim_xy_; }
  int dim_th() const { return dim_th_; }
  size_t cell_count() const { return static_cast<size_t>(dim_xy_) * dim_xy_ * dim_th_; }

  // All activity in the centre cell (floor(dim / 2) on each axis), as OpenRatSLAM starts.
  PoseCellState InitialState() const;

  // All activity moved to the cell nearest (x, y, th), cells: a session that recognised
  // its place (core/place_sequence.h) starts again from that place's pose-cell
  // coordinates. Template decays and the current template are kept.
  void MoveTo(PoseCellState& state, double x, double y, double th) const;

  // One network iteration: excitation, inhibition, global inhibition, normalisation, then
  // path integration by `translation_m` metres along each cell's heading and
  // `rotation_rad` radians, then decoding of the peak.
  void Step(PoseCellState& state, double translation_m, double rotation_rad);

  // A landmark was seen. For an existing template that is not among the 10 newest of a
  // map of at least 10 (`template_count` templates), applies the decay rule and injects
  // E = pc_vt_inject_energy * (30 - exp(1.2 decay)) / 30 at the template's cell
  // (pc_x, pc_y, pc_th + relative_rad in cells), when E > 0. Then every decay relaxes by
  // pc_vt_restore towards the floor, and the template becomes the current one.
  void OnLandmark(PoseCellState& state, uint32_t template_id, bool created, double pc_x, double pc_y, double pc_th,
                  uint32_t template_count, double relative_rad) const;

  // Distance in cells from the decoded peak (heading corrected by vt_delta_th) to
  // (x, y, th), each axis wrapped.
  double DistanceTo(const PoseCellState& state, double x, double y, double th) const;

  // The heading of the last injected view relative to its template, radians.
  double RelativeRad(const PoseCellState& state) const;

 private:
  // Which theta layers may hold activity: layers_[t] != 0. Every other layer is zero, so
  // a step computes only these (the packet occupies a few of the layers), with results
  // bit for bit those of computing every cell (tests/core/pose_cells_reference.h).
  using Layers = std::vector<uint8_t>;
  void FindActiveLayers(const std::vector<double>& activity, Layers& layers) const;
  // `out` = every layer within `half` of an active layer of `in`, on the ring.
  void Dilate(const Layers& in, int half, Layers& out) const;
  // The 3-D convolution of the active layers `in_layers` of `in`; writes the layers
  // `out_layers` of `out` (the dilation of `in_layers` by the kernel) and no others.
  void Convolve(const std::vector<double>& kernel, const std::vector<double>& in, const Layers& in_layers,
                std::vector<double>& out, const Layers& out_layers);
  void Translate(PoseCellState& state, double cells, const Layers& layers);
  // Rotates the active layers `layers` and replaces them by the active layers after.
  void Rotate(PoseCellState& state, double cells, Layers& layers);
  void Decode(PoseCellState& state, const Layers& layers) const;
  size_t Index(int x, int y, int th) const {
    return static_cast<size_t>(x) + static_cast<size_t>(y) * dim_xy_ + static_cast<size_t>(th) * dim_xy_ * dim_xy_;
  }

  PoseCellOptions options_;
  int dim_xy_;
  int dim_th_;
  std::vector<double> excite_kernel_;  // 1-D, normalised; the 3-D kernel is its cube
  std::vector<double> inhibit_kernel_;
  std::vector<double> cos_th_, sin_th_;            // heading of each theta layer
  std::vector<double> sin_xy_, cos_xy_;            // angle of each x (or y) cell on its ring
  std::vector<double> a_, b_, c_;                  // scratch, cell_count() each
  std::vector<double> layer_;                      // scratch, one theta layer
  std::vector<double> zero_layer_;                 // one theta layer of zeros
  std::vector<double> pad_;                        // scratch, one x line with its wrap-around
  std::vector<int> from_x0_, from_x1_;             // scratch, Translate's source columns
  std::vector<uint8_t> zero_rows_;                 // scratch, Translate's all-zero source rows
  Layers active_, excited_, inhibited_, rotated_;  // scratch, dim_th each
  // Scratch, dim_th each: the rows of b_ that Convolve wrote, per layer.
  std::vector<PoseCellRows> rows_;
};

}  // namespace ratslam

#endif  // RATSLAM_CORE_POSE_CELLS_H_
