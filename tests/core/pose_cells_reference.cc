#include "tests/core/pose_cells_reference.h"

#include <algorithm>
#include <cmath>

#include "core/angles.h"

namespace ratslam::testing {
namespace {

// Half-width of the box around the most active cell that is decoded (OpenRatSLAM's
// PC_CELLS_TO_AVG).
constexpr int kDecodeHalfWidth = 3;

std::vector<double> GaussianKernel(int dim, double sigma) {
  std::vector<double> kernel(static_cast<size_t>(dim));
  const int centre = dim / 2;
  double total = 0;
  for (int i = 0; i < dim; ++i) {
    const double d = i - centre;
    kernel[static_cast<size_t>(i)] = std::exp(-d * d / (2.0 * sigma * sigma));
    total += kernel[static_cast<size_t>(i)];
  }
  for (double& k : kernel) k /= total;
  return kernel;
}

bool AllZero(const double* values, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (values[i] != 0) return false;
  }
  return true;
}

// out[i] = sum_d kernel[d] * in[(i + d - half) mod n] for one contiguous line.
void ConvolveLine(const std::vector<double>& kernel, const double* in, double* out, int n) {
  const int half = static_cast<int>(kernel.size()) / 2;
  for (int i = 0; i < n; ++i) {
    double sum = 0;
    for (size_t d = 0; d < kernel.size(); ++d) {
      int j = (i + static_cast<int>(d) - half) % n;
      if (j < 0) j += n;
      sum += kernel[d] * in[j];
    }
    out[i] = sum;
  }
}

// out_block[i] = sum_d kernel[d] * in_block[(i + d - half) mod n], where a block is a
// contiguous run of `width` values and blocks are `width` apart; zero blocks are skipped.
void ConvolveBlocks(const std::vector<double>& kernel, const double* in, double* out, int n, size_t width) {
  const int half = static_cast<int>(kernel.size()) / 2;
  std::fill(out, out + static_cast<size_t>(n) * width, 0.0);
  for (int j = 0; j < n; ++j) {
    const double* src = in + static_cast<size_t>(j) * width;
    if (AllZero(src, width)) continue;
    // Block j contributes to outputs i with (i + d - half) mod n == j.
    for (size_t d = 0; d < kernel.size(); ++d) {
      int i = (j - static_cast<int>(d) + half) % n;
      if (i < 0) i += n;
      double* dst = out + static_cast<size_t>(i) * width;
      const double k = kernel[d];
      for (size_t x = 0; x < width; ++x) dst[x] += k * src[x];
    }
  }
}

}  // namespace

ReferencePoseCellNetwork::ReferencePoseCellNetwork(const PoseCellOptions& options)
    : options_(options),
      dim_xy_(options.pc_dim_xy()),
      dim_th_(options.pc_dim_th()),
      excite_kernel_(GaussianKernel(options.pc_w_e_dim(), options.pc_w_e_var())),
      inhibit_kernel_(GaussianKernel(options.pc_w_i_dim(), options.pc_w_i_var())),
      a_(cell_count()),
      b_(cell_count()),
      c_(cell_count()),
      layer_(static_cast<size_t>(dim_xy_) * dim_xy_) {
  for (int t = 0; t < dim_th_; ++t) {
    const double heading = kTwoPi * t / dim_th_;
    cos_th_.push_back(std::cos(heading));
    sin_th_.push_back(std::sin(heading));
  }
  for (int i = 0; i < dim_xy_; ++i) {
    sin_xy_.push_back(std::sin(kTwoPi * i / dim_xy_));
    cos_xy_.push_back(std::cos(kTwoPi * i / dim_xy_));
  }
}

PoseCellState ReferencePoseCellNetwork::InitialState() const {
  PoseCellState state;
  state.dim_xy = dim_xy_;
  state.dim_th = dim_th_;
  state.activity.assign(cell_count(), 0.0);
  const int cx = dim_xy_ / 2;
  const int ct = dim_th_ / 2;
  state.activity[Index(cx, cx, ct)] = 1.0;
  state.best_x = cx;
  state.best_y = cx;
  state.best_th = ct;
  return state;
}

void ReferencePoseCellNetwork::Convolve(const std::vector<double>& kernel, const std::vector<double>& in,
                                        std::vector<double>& out) {
  const size_t row = static_cast<size_t>(dim_xy_);
  const size_t layer = row * row;
  // Along x: contiguous lines.
  for (size_t start = 0; start < in.size(); start += row) {
    if (AllZero(&in[start], row)) {
      std::fill(&a_[start], &a_[start] + row, 0.0);
    } else {
      ConvolveLine(kernel, &in[start], &a_[start], dim_xy_);
    }
  }
  // Along y: rows within each layer.
  for (size_t start = 0; start < in.size(); start += layer) {
    ConvolveBlocks(kernel, &a_[start], &b_[start], dim_xy_, row);
  }
  // Along theta: whole layers.
  ConvolveBlocks(kernel, b_.data(), out.data(), dim_th_, layer);
}

void ReferencePoseCellNetwork::Translate(PoseCellState& state, double cells) {
  if (cells == 0) return;
  const size_t layer_size = layer_.size();
  for (int t = 0; t < dim_th_; ++t) {
    double* layer = state.activity.data() + static_cast<size_t>(t) * layer_size;
    if (AllZero(layer, layer_size)) continue;
    const double sx = cells * cos_th_[static_cast<size_t>(t)];
    const double sy = cells * sin_th_[static_cast<size_t>(t)];
    const double fx0 = std::floor(sx), fy0 = std::floor(sy);
    const double fx = sx - fx0, fy = sy - fy0;
    const int ix = static_cast<int>(WrapCell(fx0, dim_xy_));
    const int iy = static_cast<int>(WrapCell(fy0, dim_xy_));
    std::copy(layer, layer + layer_size, layer_.begin());
    // Cell (x, y) receives from (x - ix - a, y - iy - b), a, b in {0, 1}, bilinearly.
    for (int y = 0; y < dim_xy_; ++y) {
      const int y0 = (y - iy + dim_xy_) % dim_xy_;
      const int y1 = (y0 - 1 + dim_xy_) % dim_xy_;
      const double* r0 = &layer_[static_cast<size_t>(y0) * dim_xy_];
      const double* r1 = &layer_[static_cast<size_t>(y1) * dim_xy_];
      double* out = layer + static_cast<size_t>(y) * dim_xy_;
      for (int x = 0; x < dim_xy_; ++x) {
        const int x0 = (x - ix + dim_xy_) % dim_xy_;
        const int x1 = (x0 - 1 + dim_xy_) % dim_xy_;
        out[x] = (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x1]) + fy * ((1 - fx) * r1[x0] + fx * r1[x1]);
      }
    }
  }
}

void ReferencePoseCellNetwork::Rotate(PoseCellState& state, double cells) {
  if (cells == 0) return;
  const double floor_cells = std::floor(cells);
  const double f = cells - floor_cells;
  const int shift = static_cast<int>(WrapCell(floor_cells, dim_th_));
  const size_t layer_size = layer_.size();
  std::copy(state.activity.begin(), state.activity.end(), a_.begin());
  // Layer t receives (1 - f) of layer t - shift and f of layer t - shift - 1.
  for (int t = 0; t < dim_th_; ++t) {
    const int t0 = (t - shift + dim_th_) % dim_th_;
    const int t1 = (t0 - 1 + dim_th_) % dim_th_;
    const double* l0 = &a_[static_cast<size_t>(t0) * layer_size];
    const double* l1 = &a_[static_cast<size_t>(t1) * layer_size];
    double* out = &state.activity[static_cast<size_t>(t) * layer_size];
    for (size_t i = 0; i < layer_size; ++i) out[i] = (1 - f) * l0[i] + f * l1[i];
  }
}

void ReferencePoseCellNetwork::Decode(PoseCellState& state) const {
  const std::vector<double>& p = state.activity;
  size_t best = 0;
  for (size_t i = 1; i < p.size(); ++i) {
    if (p[i] > p[best]) best = i;
  }
  const int mx = static_cast<int>(best % static_cast<size_t>(dim_xy_));
  const int my = static_cast<int>((best / static_cast<size_t>(dim_xy_)) % static_cast<size_t>(dim_xy_));
  const int mt = static_cast<int>(best / (static_cast<size_t>(dim_xy_) * dim_xy_));
  // The box is narrower than 7 cells only on rings too small to hold it without overlap.
  const int hxy = std::min(kDecodeHalfWidth, (dim_xy_ - 1) / 2);
  const int hth = std::min(kDecodeHalfWidth, (dim_th_ - 1) / 2);
  double x_sums[2 * kDecodeHalfWidth + 1] = {};
  double y_sums[2 * kDecodeHalfWidth + 1] = {};
  double t_sums[2 * kDecodeHalfWidth + 1] = {};
  auto wrap = [](int v, int n) { return ((v % n) + n) % n; };
  for (int dt = -hth; dt <= hth; ++dt) {
    const int t = wrap(mt + dt, dim_th_);
    for (int dy = -hxy; dy <= hxy; ++dy) {
      const int y = wrap(my + dy, dim_xy_);
      for (int dx = -hxy; dx <= hxy; ++dx) {
        const double v = p[Index(wrap(mx + dx, dim_xy_), y, t)];
        x_sums[dx + hxy] += v;
        y_sums[dy + hxy] += v;
        t_sums[dt + hth] += v;
      }
    }
  }
  // Population-vector (circular mean) decoding handles the wrap-around.
  auto circular_mean = [&](const double* sums, int centre, int half, int n, const std::vector<double>& sin_table,
                           const std::vector<double>& cos_table) {
    double s = 0, c = 0;
    for (int d = -half; d <= half; ++d) {
      const size_t cell = static_cast<size_t>(wrap(centre + d, n));
      s += sin_table[cell] * sums[d + half];
      c += cos_table[cell] * sums[d + half];
    }
    return WrapCell(std::atan2(s, c) * n / kTwoPi, n);
  };
  state.best_x = circular_mean(x_sums, mx, hxy, dim_xy_, sin_xy_, cos_xy_);
  state.best_y = circular_mean(y_sums, my, hxy, dim_xy_, sin_xy_, cos_xy_);
  state.best_th = circular_mean(t_sums, mt, hth, dim_th_, sin_th_, cos_th_);
}

void ReferencePoseCellNetwork::Step(PoseCellState& state, double translation_m, double rotation_rad) {
  std::vector<double>& p = state.activity;
  Convolve(excite_kernel_, p, c_);  // c_: excited activity
  Convolve(inhibit_kernel_, c_, p);
  const double global = options_.pc_global_inhib();
  double total = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    const double v = c_[i] - p[i];
    p[i] = v >= global ? v - global : 0.0;
    total += p[i];
  }
  if (total > 0 && std::isfinite(total)) {
    for (double& v : p) v /= total;
  } else {
    // Global inhibition wiped out every cell (possible only with extreme options):
    // restart the packet where it was rather than dividing by zero.
    std::fill(p.begin(), p.end(), 0.0);
    p[Index(static_cast<int>(std::lround(state.best_x)) % dim_xy_,
            static_cast<int>(std::lround(state.best_y)) % dim_xy_,
            static_cast<int>(std::lround(state.best_th)) % dim_th_)] = 1.0;
  }
  Translate(state, translation_m / options_.pc_cell_x_size());
  Rotate(state, rotation_rad / (kTwoPi / dim_th_));
  Decode(state);
}

}  // namespace ratslam::testing
