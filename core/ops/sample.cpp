#include "core/ops/sample.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/ops/map.h"

namespace pup {

namespace {

// ---- grid_sample ----

// torch's clip_coordinates_set_grad: the borders themselves count as outside, so the gradient is
// zero there.
template <class T>
T clip_coord(T x, int64_t size, T& grad) {
  if (x <= T(0)) {
    grad = T(0);
    return T(0);
  }
  const T hi = T(size - 1);
  if (x >= hi) {
    grad = T(0);
    return hi;
  }
  grad = T(1);
  return x;
}

// Reflect x about the interval [twice_low / 2, twice_high / 2] until it falls inside it.
template <class T>
T reflect_coord(T x, int64_t twice_low, int64_t twice_high, T& grad) {
  if (twice_low == twice_high) {
    grad = T(0);
    return T(0);
  }
  const T lo = T(twice_low) / 2, span = T(twice_high - twice_low) / 2;
  T sign = T(1);
  if (x < lo) {
    sign = T(-1);
    x = lo - x;
  } else {
    x = x - lo;
  }
  const T extra = std::fmod(x, span);
  const int64_t flips = int64_t(std::floor(x / span));
  if (flips % 2 == 0) {
    grad = sign;
    return extra + lo;
  }
  grad = -sign;
  return span - extra + lo;
}

// Grid coordinate -> continuous source index, with d(index)/d(coordinate) in `mult`.
template <class T>
T source_index(T coord, int64_t size, GridPadding pad, bool align, T& mult) {
  T x;
  if (align) {
    x = (coord + 1) / 2 * T(size - 1);
    mult = T(size - 1) / 2;
  } else {
    x = ((coord + 1) * T(size) - 1) / 2;
    mult = T(size) / 2;
  }
  T g = T(1);
  if (pad == GridPadding::Border) {
    x = clip_coord(x, size, g);
    mult *= g;
  } else if (pad == GridPadding::Reflection) {
    x = align ? reflect_coord(x, 0, 2 * (size - 1), g) : reflect_coord(x, -1, 2 * size - 1, g);
    mult *= g;
    x = clip_coord(x, size, g);
    mult *= g;
  }
  // Non-finite or huge indices would overflow the integer corners: send them far outside, where
  // zero padding reads nothing (torch's safe_downgrade_to_int_range does the same on CUDA).
  if (!(std::abs(x) < T(1 << 30))) x = T(-100);
  return x;
}

// The in-bounds taps of one sample point: flat plane offsets, weights and, for bilinear, the
// weights' derivatives with respect to each source coordinate. Corner c has bit a set when it
// takes the upper neighbour on axis a (a = 0 is x/W), so the order matches torch's nw, ne, sw, se
// (then the back face in 3-D).
template <class T, int ND>
struct Taps {
  int n = 0;
  std::array<int64_t, (1 << ND)> off{};
  std::array<T, (1 << ND)> w{};
  std::array<std::array<T, ND>, (1 << ND)> dw{};
};

template <class T, int ND>
struct GridGeom {
  std::array<int64_t, ND> size;    // per grid axis: W, H(, D)
  std::array<int64_t, ND> stride;  // plane strides: 1, W(, H*W)
  GridSampleMode mode;
  GridPadding pad;
  bool align;

  void taps(const T* coord, Taps<T, ND>& t, std::array<T, ND>& mult) const {
    std::array<T, ND> src;
    for (int a = 0; a < ND; ++a) src[a] = source_index(coord[a], size[a], pad, align, mult[a]);
    t.n = 0;
    if (mode == GridSampleMode::Nearest) {
      int64_t off = 0;
      for (int a = 0; a < ND; ++a) {
        const int64_t i = int64_t(std::nearbyint(src[a]));
        if (i < 0 || i >= size[a]) return;
        off += i * stride[a];
      }
      t.off[0] = off;
      t.w[0] = T(1);
      t.dw[0].fill(T(0));
      t.n = 1;
      return;
    }
    std::array<int64_t, ND> i0;
    std::array<std::array<T, 2>, ND> wt;
    for (int a = 0; a < ND; ++a) {
      const T f = std::floor(src[a]);
      i0[a] = int64_t(f);
      wt[a][0] = (f + 1) - src[a];
      wt[a][1] = src[a] - f;
    }
    for (int c = 0; c < (1 << ND); ++c) {
      int64_t off = 0;
      bool inside = true;
      for (int a = 0; a < ND; ++a) {
        const int64_t i = i0[a] + ((c >> a) & 1);
        inside = inside && i >= 0 && i < size[a];
        off += i * stride[a];
      }
      if (!inside) continue;
      T w = T(1);
      for (int a = 0; a < ND; ++a) w *= wt[a][(c >> a) & 1];
      for (int a = 0; a < ND; ++a) {
        T d = ((c >> a) & 1) ? T(1) : T(-1);
        for (int b = 0; b < ND; ++b)
          if (b != a) d *= wt[b][(c >> b) & 1];
        t.dw[t.n][a] = d;
      }
      t.off[t.n] = off;
      t.w[t.n] = w;
      ++t.n;
    }
  }
};

// Points are handled in blocks: the taps of a block are computed once, then each channel plane is
// swept over the whole block, so the plane stays in cache instead of every point touching every
// channel (random points in an N, C, D, H, W tensor otherwise miss the cache on each tap).
constexpr int64_t kPointBlock = 128;

template <class T, int ND>
void grid_forward(const T* in, const T* grid, const GridGeom<T, ND>& gg, int64_t N, int64_t C,
                  int64_t Lin, int64_t P, T* out) {
  const int64_t nblk = (P + kPointBlock - 1) / kPointBlock;
#pragma omp parallel if (N * P * C > (1 << 14))
  {
    std::vector<Taps<T, ND>> tb(static_cast<size_t>(kPointBlock));
    std::array<T, ND> mult;
#pragma omp for schedule(static)
    for (int64_t blk = 0; blk < N * nblk; ++blk) {
      const int64_t n = blk / nblk, p0 = (blk % nblk) * kPointBlock,
                    np = std::min(P, p0 + kPointBlock) - p0;
      for (int64_t j = 0; j < np; ++j) gg.taps(grid + (n * P + p0 + j) * ND, tb[size_t(j)], mult);
      for (int64_t c = 0; c < C; ++c) {
        const T* plane = in + (n * C + c) * Lin;
        T* o = out + (n * C + c) * P + p0;
        for (int64_t j = 0; j < np; ++j) {
          const Taps<T, ND>& t = tb[size_t(j)];
          T s = T(0);
          for (int k = 0; k < t.n; ++k) s += plane[t.off[k]] * t.w[k];
          o[j] = s;
        }
      }
    }
  }
}

template <class T, int ND>
void grid_backward_grid(const T* in, const T* grid, const T* gout, const GridGeom<T, ND>& gg,
                        int64_t N, int64_t C, int64_t Lin, int64_t P, T* ggrid) {
  const int64_t nblk = (P + kPointBlock - 1) / kPointBlock;
#pragma omp parallel if (N * P * C > (1 << 14))
  {
    std::vector<Taps<T, ND>> tb(static_cast<size_t>(kPointBlock));
    std::vector<std::array<T, ND>> mb(static_cast<size_t>(kPointBlock)), gs(static_cast<size_t>(kPointBlock));
#pragma omp for schedule(static)
    for (int64_t blk = 0; blk < N * nblk; ++blk) {
      const int64_t n = blk / nblk, p0 = (blk % nblk) * kPointBlock,
                    np = std::min(P, p0 + kPointBlock) - p0;
      for (int64_t j = 0; j < np; ++j) {
        gg.taps(grid + (n * P + p0 + j) * ND, tb[size_t(j)], mb[size_t(j)]);
        gs[size_t(j)].fill(T(0));
      }
      if (gg.mode == GridSampleMode::Bilinear)
        for (int64_t c = 0; c < C; ++c) {
          const T* plane = in + (n * C + c) * Lin;
          const T* go = gout + (n * C + c) * P + p0;
          for (int64_t j = 0; j < np; ++j) {
            const Taps<T, ND>& t = tb[size_t(j)];
            for (int k = 0; k < t.n; ++k) {
              const T v = plane[t.off[k]] * go[j];
              for (int a = 0; a < ND; ++a) gs[size_t(j)][a] += v * t.dw[k][a];
            }
          }
        }
      for (int64_t j = 0; j < np; ++j)
        for (int a = 0; a < ND; ++a)
          ggrid[(n * P + p0 + j) * ND + a] = gs[size_t(j)][a] * mb[size_t(j)][a];
    }
  }
}

// Scatter into the input gradient. Taps are computed once per slab of points; then one thread per
// (n, c) plane adds the slab's points in order, so no two threads touch the same element and the
// sum order is fixed.
template <class T, int ND>
void grid_backward_input(const T* grid, const T* gout, const GridGeom<T, ND>& gg, int64_t N,
                         int64_t C, int64_t Lin, int64_t P, T* gin) {
  const int64_t slab = std::min<int64_t>(P, 1 << 14);
  std::vector<Taps<T, ND>> tb(static_cast<size_t>(slab));
  const bool par = N * P * C > (1 << 14);
  for (int64_t n = 0; n < N; ++n)
    for (int64_t p0 = 0; p0 < P; p0 += slab) {
      const int64_t np = std::min(P, p0 + slab) - p0;
#pragma omp parallel for schedule(static) if (par)
      for (int64_t j = 0; j < np; ++j) {
        std::array<T, ND> mult;
        gg.taps(grid + (n * P + p0 + j) * ND, tb[size_t(j)], mult);
      }
#pragma omp parallel for schedule(static) if (par)
      for (int64_t c = 0; c < C; ++c) {
        T* plane = gin + (n * C + c) * Lin;
        const T* go = gout + (n * C + c) * P + p0;
        for (int64_t j = 0; j < np; ++j) {
          const Taps<T, ND>& t = tb[size_t(j)];
          for (int k = 0; k < t.n; ++k) plane[t.off[k]] += t.w[k] * go[j];
        }
      }
    }
}

template <int ND>
Tensor grid_sample_nd(const Tensor& input, const Tensor& grid, GridSampleMode mode,
                      GridPadding pad, bool align) {
  const char* name = "grid_sample";
  const int64_t N = input.size(0), C = input.size(1);
  Shape out_shape{N, C};
  int64_t P = 1, Lin = 1;
  for (int a = 0; a < ND; ++a) {
    out_shape.push_back(grid.size(1 + a));
    P *= grid.size(1 + a);
    Lin *= input.size(2 + a);
  }
  Tensor ic = input.detach().contiguous(), gc = grid.detach().contiguous();
  Tensor out = empty(out_shape, input.dtype());
  auto make_geom = [&](auto tag) {
    using T = decltype(tag);
    GridGeom<T, ND> gg;
    int64_t st = 1;
    for (int a = 0; a < ND; ++a) {  // grid axis a reads input axis dim - 1 - a
      gg.size[a] = input.size(input.dim() - 1 - a);
      gg.stride[a] = st;
      st *= gg.size[a];
    }
    gg.mode = mode;
    gg.pad = pad;
    gg.align = align;
    return gg;
  };
  dispatch_float(input.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    auto gg = make_geom(tag);
    grid_forward<T, ND>(ic.data<T>(), gc.data<T>(), gg, N, C, Lin, P, out.data<T>());
    return 0;
  });
  if (needs_grad({input, grid})) {
    const bool gi = input.requires_grad(), gg_needed = grid.requires_grad();
    Shape is = input.shape(), gs = grid.shape();
    GridGeom<double, ND> g64 = make_geom(double{});
    attach(out, name, {input, grid}, [=](const Tensor& grad) {
      Tensor go = grad.contiguous();
      Tensor din = gi ? zeros(is, ic.dtype()) : Tensor();
      Tensor dgrid = gg_needed ? empty(gs, ic.dtype()) : Tensor();
      dispatch_float(ic.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        GridGeom<T, ND> gg{g64.size, g64.stride, g64.mode, g64.pad, g64.align};
        if (gi)
          grid_backward_input<T, ND>(gc.data<T>(), go.data<T>(), gg, N, C, Lin, P, din.data<T>());
        if (gg_needed)
          grid_backward_grid<T, ND>(ic.data<T>(), gc.data<T>(), go.data<T>(), gg, N, C, Lin, P,
                                    dgrid.data<T>());
        return 0;
      });
      return std::vector<Tensor>{din, dgrid};
    });
  }
  return out;
}

// ---- interpolate ----

// Per output index along one axis: two source indices and their weights (nearest uses one).
template <class T>
struct AxisTable {
  std::vector<int64_t> i0, i1;
  std::vector<T> l0, l1;
  int64_t in = 1, out = 1;
  bool two = false;  // linear on this axis: both taps are read
};

// torch's compute_scales_value: 1/scale when the caller gave a scale factor, else in/out.
template <class R>
R ratio(int64_t in, int64_t out, std::optional<double> scale) {
  return scale && *scale > 0 ? R(1.0 / *scale) : R(in) / R(out);
}

template <class T>
AxisTable<T> axis_table(int64_t in, int64_t out, std::optional<double> scale, InterpMode mode,
                        bool align) {
  AxisTable<T> t;
  t.in = in;
  t.out = out;
  t.i0.resize(size_t(out));
  t.i1.resize(size_t(out));
  t.l0.assign(size_t(out), T(1));
  t.l1.assign(size_t(out), T(0));
  if (mode == InterpMode::Nearest || mode == InterpMode::NearestExact) {
    // Nearest indices are computed in float whatever the dtype, as torch does.
    const float r = ratio<float>(in, out, scale);
    for (int64_t o = 0; o < out; ++o) {
      int64_t i;
      if (mode == InterpMode::Nearest) {
        if (out == in) i = o;
        else if (out == 2 * in) i = o >> 1;
        else i = std::min(int64_t(std::floor(float(o) * r)), in - 1);
      } else {
        i = std::min(int64_t(std::floor((float(o) + 0.5f) * r)), in - 1);
      }
      t.i0[size_t(o)] = t.i1[size_t(o)] = i;
    }
    return t;
  }
  t.two = true;
  T r;
  if (align) r = out > 1 ? T(in - 1) / T(out - 1) : T(0);
  else r = ratio<T>(in, out, scale);
  for (int64_t o = 0; o < out; ++o) {
    if (in == out) {
      t.i0[size_t(o)] = t.i1[size_t(o)] = o;
      continue;
    }
    T src = align ? r * T(o) : std::max(r * (T(o) + T(0.5)) - T(0.5), T(0));
    const int64_t i = std::min(int64_t(std::floor(src)), in - 1);
    const T lam = std::min(std::max(src - T(i), T(0)), T(1));
    t.i0[size_t(o)] = i;
    t.i1[size_t(o)] = i + (i < in - 1 ? 1 : 0);
    t.l0[size_t(o)] = T(1) - lam;
    t.l1[size_t(o)] = lam;
  }
  return t;
}

// Three axes (D, H, W); missing leading axes are identity tables with a single tap.
template <class T>
struct InterpPlan {
  std::array<AxisTable<T>, 3> ax;
  int64_t lin() const { return ax[0].in * ax[1].in * ax[2].in; }
  int64_t lout() const { return ax[0].out * ax[1].out * ax[2].out; }
};

template <class T>
void interp_forward(const T* x, const InterpPlan<T>& pl, int64_t planes, T* y) {
  const int64_t Lin = pl.lin(), Lout = pl.lout();
  const auto &A = pl.ax[0], &B = pl.ax[1], &Cx = pl.ax[2];
  const int nd = A.two ? 2 : 1, nh = B.two ? 2 : 1, nw = Cx.two ? 2 : 1;
#pragma omp parallel for schedule(static) if (planes * Lout > (1 << 14))
  for (int64_t p = 0; p < planes; ++p) {
    const T* xp = x + p * Lin;
    T* yp = y + p * Lout;
    for (int64_t od = 0; od < A.out; ++od)
      for (int64_t oh = 0; oh < B.out; ++oh)
        for (int64_t ow = 0; ow < Cx.out; ++ow) {
          const int64_t id[2] = {A.i0[od], A.i1[od]}, ih[2] = {B.i0[oh], B.i1[oh]},
                        iw[2] = {Cx.i0[ow], Cx.i1[ow]};
          const T ld[2] = {A.l0[od], A.l1[od]}, lh[2] = {B.l0[oh], B.l1[oh]},
                  lw[2] = {Cx.l0[ow], Cx.l1[ow]};
          T sd = T(0);
          for (int a = 0; a < nd; ++a) {
            T sh = T(0);
            for (int b = 0; b < nh; ++b) {
              const T* row = xp + (id[a] * B.in + ih[b]) * Cx.in;
              T sw = T(0);
              for (int c = 0; c < nw; ++c) sw += lw[c] * row[iw[c]];
              sh += lh[b] * sw;
            }
            sd += ld[a] * sh;
          }
          yp[(od * B.out + oh) * Cx.out + ow] = sd;
        }
  }
}

template <class T>
void interp_backward(const T* gy, const InterpPlan<T>& pl, int64_t planes, T* gx) {
  const int64_t Lin = pl.lin(), Lout = pl.lout();
  const auto &A = pl.ax[0], &B = pl.ax[1], &Cx = pl.ax[2];
  const int nd = A.two ? 2 : 1, nh = B.two ? 2 : 1, nw = Cx.two ? 2 : 1;
#pragma omp parallel for schedule(static) if (planes * Lout > (1 << 14))
  for (int64_t p = 0; p < planes; ++p) {
    T* xp = gx + p * Lin;
    const T* yp = gy + p * Lout;
    for (int64_t od = 0; od < A.out; ++od)
      for (int64_t oh = 0; oh < B.out; ++oh)
        for (int64_t ow = 0; ow < Cx.out; ++ow) {
          const int64_t id[2] = {A.i0[od], A.i1[od]}, ih[2] = {B.i0[oh], B.i1[oh]},
                        iw[2] = {Cx.i0[ow], Cx.i1[ow]};
          const T ld[2] = {A.l0[od], A.l1[od]}, lh[2] = {B.l0[oh], B.l1[oh]},
                  lw[2] = {Cx.l0[ow], Cx.l1[ow]};
          const T g = yp[(od * B.out + oh) * Cx.out + ow];
          for (int a = 0; a < nd; ++a)
            for (int b = 0; b < nh; ++b) {
              T* row = xp + (id[a] * B.in + ih[b]) * Cx.in;
              const T gab = ld[a] * lh[b] * g;
              for (int c = 0; c < nw; ++c) row[iw[c]] += lw[c] * gab;
            }
        }
  }
}

const char* mode_name(InterpMode m) {
  switch (m) {
    case InterpMode::Nearest: return "nearest";
    case InterpMode::NearestExact: return "nearest-exact";
    default: return "linear";
  }
}

Tensor interpolate_impl(const Tensor& x, const Shape& size_in,
                        const std::vector<double>& scale_in, InterpMode mode, bool align) {
  const char* name = "interpolate";
  PUP_CHECK(x.defined(), name, "undefined input");
  PUP_CHECK(x.dim() >= 3 && x.dim() <= 5, name, "input rank: got ", shape_str(x.shape()),
            ", expected 3-D, 4-D or 5-D [N, C, spatial...]");
  PUP_CHECK(is_compute_float(x.dtype()), name, "dtype: got ", dtype_name(x.dtype()),
            ", expected f32 or f64");
  PUP_CHECK(!align || mode == InterpMode::Linear, name, "align_corners: got true with mode ",
            mode_name(mode), ", expected it only with linear modes");
  const int nd = int(x.dim()) - 2;
  const bool by_scale = !scale_in.empty();
  const size_t nv = by_scale ? scale_in.size() : size_in.size();
  PUP_CHECK(nv == 1 || int(nv) == nd, name, by_scale ? "scale_factor" : "size", ": got ", nv,
            " values, expected 1 or ", nd);
  Shape out_shape{x.size(0), x.size(1)};
  std::array<int64_t, 3> ins{1, 1, 1}, outs{1, 1, 1};
  std::array<std::optional<double>, 3> scales;
  for (int a = 0; a < nd; ++a) {
    const size_t k = nv == 1 ? 0 : size_t(a), slot = size_t(3 - nd + a);
    ins[slot] = x.size(2 + a);
    if (by_scale) {
      const double s = scale_in[k];
      PUP_CHECK(s > 0, name, "scale_factor: got ", s, ", expected > 0");
      outs[slot] = int64_t(std::floor(double(ins[slot]) * s));
      scales[slot] = s;
    } else {
      outs[slot] = size_in[k];
    }
    PUP_CHECK(outs[slot] >= 1 && ins[slot] >= 1, name, "sizes: input ", shape_str(x.shape()),
              " to spatial size ", outs[slot], " on axis ", a, ", expected both >= 1");
    out_shape.push_back(outs[slot]);
  }
  const int64_t planes = x.size(0) * x.size(1);
  Tensor xc = x.detach().contiguous();
  Tensor out = empty(out_shape, x.dtype());
  // By value: the backward rebuilds the tables after this frame is gone.
  auto make_plan = [ins, outs, scales, nd, mode, align](auto tag) {
    using T = decltype(tag);
    InterpPlan<T> pl;
    for (int a = 0; a < 3; ++a) {
      if (a < 3 - nd) continue;  // padded axis: the default one-tap identity table
      pl.ax[a] = axis_table<T>(ins[a], outs[a], scales[a], mode, align);
    }
    for (int a = 0; a < 3 - nd; ++a) {
      pl.ax[a].i0 = pl.ax[a].i1 = {0};
      pl.ax[a].l0 = {T(1)};
      pl.ax[a].l1 = {T(0)};
    }
    return pl;
  };
  dispatch_float(x.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    InterpPlan<T> pl = make_plan(tag);
    interp_forward(xc.data<T>(), pl, planes, out.data<T>());
    return 0;
  });
  if (needs_grad({x})) {
    Shape xs = x.shape();
    attach(out, name, {x}, [=](const Tensor& grad) {
      Tensor gy = grad.contiguous();
      Tensor gx = zeros(xs, gy.dtype());
      dispatch_float(gy.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        InterpPlan<T> pl = make_plan(tag);
        interp_backward(gy.data<T>(), pl, planes, gx.data<T>());
        return 0;
      });
      return std::vector<Tensor>{gx};
    });
  }
  return out;
}

}  // namespace

Tensor grid_sample(const Tensor& input, const Tensor& grid, GridSampleMode mode,
                   GridPadding padding, bool align_corners) {
  const char* name = "grid_sample";
  PUP_CHECK(input.defined() && grid.defined(), name, "undefined input or grid");
  PUP_CHECK(input.dim() == 4 || input.dim() == 5, name, "input rank: got ",
            shape_str(input.shape()), ", expected [N, C, H, W] or [N, C, D, H, W]");
  PUP_CHECK(is_compute_float(input.dtype()), name, "dtype: got ", dtype_name(input.dtype()),
            ", expected f32 or f64");
  check_same_dtype(input, grid, name);
  const int64_t nd = input.dim() - 2;
  PUP_CHECK(grid.dim() == input.dim() && grid.size(-1) == nd, name, "grid shape: got ",
            shape_str(grid.shape()), ", expected [N, ", nd == 2 ? "Ho, Wo, 2]" : "Do, Ho, Wo, 3]",
            " for input ", shape_str(input.shape()));
  PUP_CHECK(grid.size(0) == input.size(0), name, "batch: got grid ", grid.size(0), ", expected ",
            input.size(0), " (input ", shape_str(input.shape()), ")");
  for (int64_t d = 2; d < input.dim(); ++d)
    PUP_CHECK(input.size(d) >= 1, name, "input spatial size: got ", shape_str(input.shape()),
              ", expected non-empty");
  if (nd == 2) return grid_sample_nd<2>(input, grid, mode, padding, align_corners);
  return grid_sample_nd<3>(input, grid, mode, padding, align_corners);
}

Tensor interpolate(const Tensor& x, const Shape& size, InterpMode mode, bool align_corners) {
  PUP_CHECK(!size.empty(), "interpolate", "size: got none, expected 1 or one per spatial axis");
  return interpolate_impl(x, size, {}, mode, align_corners);
}

Tensor interpolate_scale(const Tensor& x, const std::vector<double>& scale_factor, InterpMode mode,
                         bool align_corners) {
  PUP_CHECK(!scale_factor.empty(), "interpolate", "scale_factor: got none, expected 1 or one per spatial axis");
  return interpolate_impl(x, {}, scale_factor, mode, align_corners);
}

Tensor upsample_nearest(const Tensor& x, int64_t factor) {
  PUP_CHECK(factor >= 1, "upsample_nearest", "factor: got ", factor, ", expected >= 1");
  return interpolate_impl(x, {}, {double(factor)}, InterpMode::Nearest, false);
}

}  // namespace pup
