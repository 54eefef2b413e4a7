#include "core/pose_cells.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <utility>

#include "core/angles.h"

namespace ratslam {
namespace {

// Energy injection stops for the templates created most recently: their cells are where
// the packet already is. Only once a map has that many: before, every template injects.
// That is OpenRatSLAM's behaviour (its unsigned `vt < templates.size() - 10` wraps below
// 10 templates), kept on purpose: without it a young map runs on path integration alone,
// and on the demo loop the KITTI configs then close a false loop (docs/deviations.md, P2).
constexpr uint32_t kNewestTemplatesWithoutInjection = 10;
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
  // On the bits without the sign (so -0 counts as zero and NaN as not, as != 0 would), in
  // blocks the compiler vectorises: most of what is tested is zero, and all of it is read.
  constexpr size_t kBlock = 16;
  size_t i = 0;
  for (; i + kBlock <= n; i += kBlock) {
    uint64_t bits[kBlock];
    std::memcpy(bits, values + i, sizeof(bits));
    uint64_t any = 0;
    for (size_t k = 0; k < kBlock; ++k) any |= bits[k] << 1;
    if (any != 0) return false;
  }
  for (; i < n; ++i) {
    if (values[i] != 0) return false;
  }
  return true;
}

// out[i] = sum_d kernel[d] * in[(i + d - half) mod n] for one contiguous line, summed in
// ascending d from 0 as the plain loop would (so bit for bit the same). `pad` is scratch of
// n + kernel.size() values: the line with its wrap-around laid out flat, so that the
// loops run over contiguous memory without a branch.
void ConvolveLine(const std::vector<double>& kernel, const double* in, double* out, int n, double* pad) {
  const int half = static_cast<int>(kernel.size()) / 2;
  const int size = static_cast<int>(kernel.size());
  if (half <= n && size - 1 - half <= n) {
    // [the last `half` values | the line | its first size - 1 - half values]
    std::copy(in + n - half, in + n, pad);
    std::copy(in, in + n, pad + half);
    std::copy(in, in + (size - 1 - half), pad + half + n);
  } else {
    for (int m = 0; m < n + size - 1; ++m) pad[m] = in[((m - half) % n + n) % n];
  }
  std::fill(out, out + n, 0.0);
  for (int d = 0; d < size; ++d) {
    const double k = kernel[static_cast<size_t>(d)];
    const double* p = pad + d;
    for (int i = 0; i < n; ++i) out[i] += k * p[i];
  }
}

using RowRange = PoseCellRows;

// The rows of a layer (n rows of `width`) that hold a nonzero value, as one range from the
// first to the last (not wrapping; the whole ring when the activity does).
RowRange NonzeroRows(const double* layer, int n, size_t width) {
  int first = 0;
  while (first < n && AllZero(layer + static_cast<size_t>(first) * width, width)) ++first;
  if (first == n) return {};
  int last = n;
  while (AllZero(layer + static_cast<size_t>(last - 1) * width, width)) --last;
  return {first, last - first};
}

// The rows from the first of `a` and `b` to the last of either (neither wrapping).
RowRange Hull(RowRange a, RowRange b) {
  if (a.count == 0) return b;
  if (b.count == 0) return a;
  const int begin = std::min(a.begin, b.begin);
  return {begin, std::max(a.begin + a.count, b.begin + b.count) - begin};
}

// `rows` grown by `half` on each side, on the ring.
RowRange Dilated(RowRange rows, int half, int n) {
  if (rows.count == 0) return rows;
  if (rows.count + 2 * half >= n) return {0, n};
  return {((rows.begin - half) % n + n) % n, rows.count + 2 * half};
}

// Calls f(first, last) for the flat index ranges (within a layer) of `rows`: one, or two
// when the range wraps.
template <class F>
void ForEachSpan(RowRange rows, int n, size_t width, F&& f) {
  const int end = rows.begin + rows.count;
  if (end <= n) {
    f(static_cast<size_t>(rows.begin) * width, static_cast<size_t>(end) * width);
  } else {
    f(static_cast<size_t>(rows.begin) * width, static_cast<size_t>(n) * width);
    f(size_t{0}, static_cast<size_t>(end - n) * width);
  }
}

// out_block[i] = sum_d kernel[d] * in_block[(i + d - half) mod n], where a block is a
// contiguous run of `width` values and blocks are `width` apart, for input blocks `rows`
// (every other one is zero). Writes only the output blocks those reach, which it returns.
RowRange ConvolveBlocks(const std::vector<double>& kernel, const double* in, double* out, int n, size_t width,
                        RowRange rows) {
  const int half = static_cast<int>(kernel.size()) / 2;
  const RowRange written = Dilated(rows, half, n);
  ForEachSpan(written, n, width, [&](size_t first, size_t last) { std::fill(out + first, out + last, 0.0); });
  for (int r = 0; r < rows.count; ++r) {
    const int j = (rows.begin + r) % n;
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
  return written;
}

}  // namespace

PoseCellNetwork::PoseCellNetwork(const PoseCellOptions& options)
    : options_(options),
      dim_xy_(options.pc_dim_xy()),
      dim_th_(options.pc_dim_th()),
      excite_kernel_(GaussianKernel(options.pc_w_e_dim(), options.pc_w_e_var())),
      inhibit_kernel_(GaussianKernel(options.pc_w_i_dim(), options.pc_w_i_var())),
      a_(cell_count()),
      b_(cell_count()),
      c_(cell_count()),
      layer_(static_cast<size_t>(dim_xy_) * dim_xy_),
      zero_layer_(static_cast<size_t>(dim_xy_) * dim_xy_, 0.0),
      pad_(static_cast<size_t>(dim_xy_) + std::max(excite_kernel_.size(), inhibit_kernel_.size())),
      from_x0_(static_cast<size_t>(dim_xy_)),
      from_x1_(static_cast<size_t>(dim_xy_)),
      zero_rows_(static_cast<size_t>(dim_xy_)),
      active_(static_cast<size_t>(dim_th_)),
      excited_(static_cast<size_t>(dim_th_)),
      inhibited_(static_cast<size_t>(dim_th_)),
      rotated_(static_cast<size_t>(dim_th_)),
      rows_(static_cast<size_t>(dim_th_)) {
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

PoseCellState PoseCellNetwork::InitialState() const {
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

void PoseCellNetwork::MoveTo(PoseCellState& state, double x, double y, double th) const {
  std::fill(state.activity.begin(), state.activity.end(), 0.0);
  const int cx = static_cast<int>(std::lround(WrapCell(x, dim_xy_))) % dim_xy_;
  const int cy = static_cast<int>(std::lround(WrapCell(y, dim_xy_))) % dim_xy_;
  const int ct = static_cast<int>(std::lround(WrapCell(th, dim_th_))) % dim_th_;
  state.activity[Index(cx, cy, ct)] = 1.0;
  state.best_x = cx;
  state.best_y = cy;
  state.best_th = ct;
  state.vt_delta_th = 0;
}

void PoseCellNetwork::FindActiveLayers(const std::vector<double>& activity, Layers& layers) const {
  const size_t layer = layer_.size();
  for (int t = 0; t < dim_th_; ++t) {
    layers[static_cast<size_t>(t)] = !AllZero(activity.data() + static_cast<size_t>(t) * layer, layer);
  }
}

void PoseCellNetwork::Dilate(const Layers& in, int half, Layers& out) const {
  std::fill(out.begin(), out.end(), 0);
  for (int t = 0; t < dim_th_; ++t) {
    if (!in[static_cast<size_t>(t)]) continue;
    for (int d = -half; d <= half; ++d) out[static_cast<size_t>(((t + d) % dim_th_ + dim_th_) % dim_th_)] = 1;
  }
}

void PoseCellNetwork::Convolve(const std::vector<double>& kernel, const std::vector<double>& in,
                               const Layers& in_layers, std::vector<double>& out, const Layers& out_layers) {
  const size_t row = static_cast<size_t>(dim_xy_);
  const size_t layer = row * row;
  for (int t = 0; t < dim_th_; ++t) {
    if (!in_layers[static_cast<size_t>(t)]) continue;
    const size_t start = static_cast<size_t>(t) * layer;
    // Only the rows from the first to the last with activity: the others are zero, and
    // so is everything they would add.
    const RowRange active = NonzeroRows(&in[start], dim_xy_, row);
    // Along x: contiguous lines.
    for (int r = 0; r < active.count; ++r) {
      const size_t line = start + static_cast<size_t>(active.begin + r) * row;
      if (AllZero(&in[line], row)) {
        std::fill(&a_[line], &a_[line] + row, 0.0);
      } else {
        ConvolveLine(kernel, &in[line], &a_[line], dim_xy_, pad_.data());
      }
    }
    // Along y: rows within the layer; b_ is valid in rows_[t] only.
    rows_[static_cast<size_t>(t)] = ConvolveBlocks(kernel, &a_[start], &b_[start], dim_xy_, row, active);
  }
  // Along theta: whole layers, from the active ones (ascending, as over all of them) into
  // their dilation.
  const int half = static_cast<int>(kernel.size()) / 2;
  for (int t = 0; t < dim_th_; ++t) {
    if (out_layers[static_cast<size_t>(t)]) std::fill_n(&out[static_cast<size_t>(t) * layer], layer, 0.0);
  }
  for (int j = 0; j < dim_th_; ++j) {
    if (!in_layers[static_cast<size_t>(j)]) continue;
    const double* src = &b_[static_cast<size_t>(j) * layer];
    // Outside its rows a layer adds k * 0 = +0, which changes nothing.
    ForEachSpan(rows_[static_cast<size_t>(j)], dim_xy_, row, [&](size_t first, size_t last) {
      for (size_t d = 0; d < kernel.size(); ++d) {
        int i = (j - static_cast<int>(d) + half) % dim_th_;
        if (i < 0) i += dim_th_;
        double* dst = &out[static_cast<size_t>(i) * layer];
        const double k = kernel[d];
        for (size_t x = first; x < last; ++x) dst[x] += k * src[x];
      }
    });
  }
}

void PoseCellNetwork::Translate(PoseCellState& state, double cells, const Layers& layers) {
  if (cells == 0) return;
  const size_t layer_size = layer_.size();
  for (int t = 0; t < dim_th_; ++t) {
    if (!layers[static_cast<size_t>(t)]) continue;
    double* layer = state.activity.data() + static_cast<size_t>(t) * layer_size;
    if (AllZero(layer, layer_size)) continue;
    const double sx = cells * cos_th_[static_cast<size_t>(t)];
    const double sy = cells * sin_th_[static_cast<size_t>(t)];
    const double fx0 = std::floor(sx), fy0 = std::floor(sy);
    const double fx = sx - fx0, fy = sy - fy0;
    const int ix = static_cast<int>(WrapCell(fx0, dim_xy_));
    const int iy = static_cast<int>(WrapCell(fy0, dim_xy_));
    std::copy(layer, layer + layer_size, layer_.begin());
    for (int y = 0; y < dim_xy_; ++y) {
      zero_rows_[static_cast<size_t>(y)] =
          AllZero(&layer_[static_cast<size_t>(y) * dim_xy_], static_cast<size_t>(dim_xy_));
    }
    for (int x = 0; x < dim_xy_; ++x) {
      const int x0 = (x - ix + dim_xy_) % dim_xy_;
      from_x0_[static_cast<size_t>(x)] = x0;
      from_x1_[static_cast<size_t>(x)] = (x0 - 1 + dim_xy_) % dim_xy_;
    }
    // Cell (x, y) receives from (x - ix - a, y - iy - b), a, b in {0, 1}, bilinearly; from
    // two zero rows that is +0, as computing it would give.
    for (int y = 0; y < dim_xy_; ++y) {
      const int y0 = (y - iy + dim_xy_) % dim_xy_;
      const int y1 = (y0 - 1 + dim_xy_) % dim_xy_;
      double* out = layer + static_cast<size_t>(y) * dim_xy_;
      if (zero_rows_[static_cast<size_t>(y0)] && zero_rows_[static_cast<size_t>(y1)]) {
        std::fill(out, out + dim_xy_, 0.0);
        continue;
      }
      const double* r0 = &layer_[static_cast<size_t>(y0) * dim_xy_];
      const double* r1 = &layer_[static_cast<size_t>(y1) * dim_xy_];
      for (int x = 0; x < dim_xy_; ++x) {
        const int x0 = from_x0_[static_cast<size_t>(x)];
        const int x1 = from_x1_[static_cast<size_t>(x)];
        out[x] = (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x1]) + fy * ((1 - fx) * r1[x0] + fx * r1[x1]);
      }
    }
  }
}

void PoseCellNetwork::Rotate(PoseCellState& state, double cells, Layers& layers) {
  if (cells == 0) return;
  const double floor_cells = std::floor(cells);
  const double f = cells - floor_cells;
  const int shift = static_cast<int>(WrapCell(floor_cells, dim_th_));
  const size_t layer_size = layer_.size();
  // Layer t receives (1 - f) of layer t - shift and f of layer t - shift - 1; an inactive
  // source reads as zeros.
  auto source = [&](int t) -> const double* {
    return layers[static_cast<size_t>(t)] ? &a_[static_cast<size_t>(t) * layer_size] : zero_layer_.data();
  };
  for (int t = 0; t < dim_th_; ++t) {
    if (layers[static_cast<size_t>(t)]) {
      std::copy_n(&state.activity[static_cast<size_t>(t) * layer_size], layer_size,
                  &a_[static_cast<size_t>(t) * layer_size]);
    }
  }
  for (int t = 0; t < dim_th_; ++t) {
    const int t0 = (t - shift + dim_th_) % dim_th_;
    const int t1 = (t0 - 1 + dim_th_) % dim_th_;
    const bool active = layers[static_cast<size_t>(t0)] || layers[static_cast<size_t>(t1)];
    rotated_[static_cast<size_t>(t)] = active;
    double* out = &state.activity[static_cast<size_t>(t) * layer_size];
    if (!active) {
      // Both sources are zero: so is the result (it was nonzero only if active before).
      if (layers[static_cast<size_t>(t)]) std::fill_n(out, layer_size, 0.0);
      continue;
    }
    const double* l0 = source(t0);
    const double* l1 = source(t1);
    for (size_t i = 0; i < layer_size; ++i) out[i] = (1 - f) * l0[i] + f * l1[i];
  }
  layers.swap(rotated_);
}

void PoseCellNetwork::Decode(PoseCellState& state, const Layers& layers) const {
  const std::vector<double>& p = state.activity;
  // The most active cell, the first of equals in index order; inactive layers are zero and
  // cannot hold it.
  const size_t layer_size = layer_.size();
  size_t best = 0;
  for (int t = 0; t < dim_th_; ++t) {
    if (!layers[static_cast<size_t>(t)]) continue;
    const size_t start = static_cast<size_t>(t) * layer_size;
    const RowRange rows = NonzeroRows(&p[start], dim_xy_, static_cast<size_t>(dim_xy_));
    const size_t end = start + static_cast<size_t>(rows.begin + rows.count) * static_cast<size_t>(dim_xy_);
    for (size_t i = start + static_cast<size_t>(rows.begin) * static_cast<size_t>(dim_xy_); i < end; ++i) {
      if (p[i] > p[best]) best = i;
    }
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

void PoseCellNetwork::Step(PoseCellState& state, double translation_m, double rotation_rad) {
  std::vector<double>& p = state.activity;
  const size_t layer_size = layer_.size();
  FindActiveLayers(p, active_);
  Dilate(active_, static_cast<int>(excite_kernel_.size()) / 2, excited_);
  Dilate(excited_, static_cast<int>(inhibit_kernel_.size()) / 2, inhibited_);
  Convolve(excite_kernel_, p, active_, c_, excited_);  // c_: excited activity, in excited_ layers
  Convolve(inhibit_kernel_, c_, excited_, p, inhibited_);
  // Outside inhibited_ both are zero and stay so; within it, c_ is zero outside excited_.
  const double global = options_.pc_global_inhib();
  // Only the rows where the excited or the inhibited activity is nonzero: elsewhere both
  // are zero, and so (global >= 0) is the result, which adds +0 to the total.
  const size_t row = static_cast<size_t>(dim_xy_);
  double total = 0;
  for (int t = 0; t < dim_th_; ++t) {
    if (!inhibited_[static_cast<size_t>(t)]) continue;
    const bool excited = excited_[static_cast<size_t>(t)] != 0;
    const size_t start = static_cast<size_t>(t) * layer_size;
    RowRange rows = NonzeroRows(&p[start], dim_xy_, row);
    if (excited) rows = Hull(rows, NonzeroRows(&c_[start], dim_xy_, row));
    rows_[static_cast<size_t>(t)] = rows;
    const size_t end = start + static_cast<size_t>(rows.begin + rows.count) * row;
    for (size_t i = start + static_cast<size_t>(rows.begin) * row; i < end; ++i) {
      const double v = (excited ? c_[i] : 0.0) - p[i];
      p[i] = v >= global ? v - global : 0.0;
      total += p[i];
    }
  }
  if (total > 0 && std::isfinite(total)) {
    for (int t = 0; t < dim_th_; ++t) {
      if (!inhibited_[static_cast<size_t>(t)]) continue;
      const RowRange rows = rows_[static_cast<size_t>(t)];
      double* layer = &p[static_cast<size_t>(t) * layer_size];
      const size_t end = static_cast<size_t>(rows.begin + rows.count) * row;
      for (size_t i = static_cast<size_t>(rows.begin) * row; i < end; ++i) layer[i] /= total;
    }
  } else {
    // Global inhibition wiped out every cell (possible only with extreme options):
    // restart the packet where it was rather than dividing by zero.
    std::fill(p.begin(), p.end(), 0.0);
    p[Index(static_cast<int>(std::lround(state.best_x)) % dim_xy_,
            static_cast<int>(std::lround(state.best_y)) % dim_xy_,
            static_cast<int>(std::lround(state.best_th)) % dim_th_)] = 1.0;
    std::fill(inhibited_.begin(), inhibited_.end(), 1);
  }
  Translate(state, translation_m / options_.pc_cell_x_size(), inhibited_);
  Rotate(state, rotation_rad / (kTwoPi / dim_th_), inhibited_);
  Decode(state, inhibited_);
}

void PoseCellNetwork::OnLandmark(PoseCellState& state, uint32_t template_id, bool created, double pc_x, double pc_y,
                                 double pc_th, uint32_t template_count, double relative_rad) const {
  const double floor = options_.vt_active_decay();
  auto& decays = state.decays;
  const bool recent = template_count >= kNewestTemplatesWithoutInjection &&
                      template_id + kNewestTemplatesWithoutInjection >= template_count;
  if (!created && !recent) {
    auto it = std::lower_bound(decays.begin(), decays.end(), template_id,
                               [](const TemplateDecay& d, uint32_t id) { return d.template_id < id; });
    const bool listed = it != decays.end() && it->template_id == template_id;
    double decay = listed ? it->decay : floor;
    if (state.current_template == template_id) {
      decay += options_.vt_active_decay();
      if (listed) {
        it->decay = decay;
      } else {
        decays.insert(it, TemplateDecay{template_id, decay});
      }
    }
    const double energy = options_.pc_vt_inject_energy() * (30.0 - std::exp(1.2 * decay)) / 30.0;
    if (energy > 0) {
      state.vt_delta_th = relative_rad / kTwoPi * dim_th_;
      const int x = static_cast<int>(std::lround(WrapCell(pc_x, dim_xy_))) % dim_xy_;
      const int y = static_cast<int>(std::lround(WrapCell(pc_y, dim_xy_))) % dim_xy_;
      const int th = static_cast<int>(std::lround(WrapCell(pc_th + state.vt_delta_th, dim_th_))) % dim_th_;
      state.activity[Index(x, y, th)] += energy;
    }
  }
  const double restore = options_.pc_vt_restore();
  size_t kept = 0;
  for (TemplateDecay& d : decays) {
    d.decay -= restore;
    if (d.decay > floor) decays[kept++] = d;  // at the floor: implicit, dropped
  }
  decays.resize(kept);
  state.previous_template = state.current_template;
  state.current_template = template_id;
}

double PoseCellNetwork::DistanceTo(const PoseCellState& state, double x, double y, double th) const {
  const double th_corrected = WrapCell(state.best_th - state.vt_delta_th, dim_th_);
  const double dx = RingDistance(state.best_x, x, dim_xy_);
  const double dy = RingDistance(state.best_y, y, dim_xy_);
  const double dt = RingDistance(th_corrected, th, dim_th_);
  return std::sqrt(dx * dx + dy * dy + dt * dt);
}

double PoseCellNetwork::RelativeRad(const PoseCellState& state) const { return state.vt_delta_th * kTwoPi / dim_th_; }

}  // namespace ratslam
