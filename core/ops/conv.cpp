#include "core/ops/conv.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/kernels/gemm.h"
#include "core/ops/map.h"

namespace pup {

namespace {

// Every op below works on up to three spatial axes; 1-D and 2-D problems get leading size-1 axes
// so one lowering serves all ranks.
using Ax3 = std::array<int64_t, 3>;

// Spatial geometry of one lowering. The "image" side is the tensor whose patches form the column
// matrix (a conv's input, a transposed conv's output); the "column" side has one column per
// kernel placement (a conv's output, a transposed conv's input).
struct Geom {
  int64_t C = 0;  // image channels per group
  Ax3 in{1, 1, 1}, out{1, 1, 1};
  Ax3 k{1, 1, 1}, s{1, 1, 1}, p{0, 0, 0}, d{1, 1, 1};
  int64_t kprod() const { return k[0] * k[1] * k[2]; }
  int64_t lin() const { return in[0] * in[1] * in[2]; }
  int64_t lout() const { return out[0] * out[1] * out[2]; }
  int64_t K() const { return C * kprod(); }
  // 1x1 kernels with unit stride and no padding read the image itself as the column matrix.
  bool identity() const {
    for (int a = 0; a < 3; ++a)
      if (k[a] != 1 || s[a] != 1 || p[a] != 0 || in[a] != out[a]) return false;
    return true;
  }
};

// Smallest t >= 0 with t * s >= a.
inline int64_t first_at_least(int64_t a, int64_t s) { return a <= 0 ? 0 : (a + s - 1) / s; }

// Column rows are (c, kd, kh, kw), columns are the output rows [r0, r1) (r = od * out[1] + oh)
// times out[2]. Each column row reads one image channel, so rows run in parallel.
template <class T>
void im2col(const T* img, const Geom& g, int64_t r0, int64_t r1, T* col) {
  const int64_t nc = (r1 - r0) * g.out[2], kp = g.kprod(), rows = g.K();
  const int64_t W = g.in[2], OW = g.out[2];
#pragma omp parallel for schedule(static) if (rows * nc > (1 << 16))
  for (int64_t row = 0; row < rows; ++row) {
    const int64_t c = row / kp, kk = row % kp;
    const int64_t kd = kk / (g.k[1] * g.k[2]), kh = (kk / g.k[2]) % g.k[1], kw = kk % g.k[2];
    const int64_t off_w = kw * g.d[2] - g.p[2];
    const int64_t lo = std::min(OW, first_at_least(-off_w, g.s[2]));
    const int64_t hi = std::max(lo, std::min(OW, first_at_least(W - off_w, g.s[2])));
    const T* src = img + c * g.lin();
    T* dst = col + row * nc;
    for (int64_t r = r0; r < r1; ++r, dst += OW) {
      const int64_t od = r / g.out[1], oh = r % g.out[1];
      const int64_t id = od * g.s[0] - g.p[0] + kd * g.d[0];
      const int64_t ih = oh * g.s[1] - g.p[1] + kh * g.d[1];
      if (id < 0 || id >= g.in[0] || ih < 0 || ih >= g.in[1]) {
        std::fill(dst, dst + OW, T(0));
        continue;
      }
      // base + ow * s stays inside the row for ow in [lo, hi).
      const int64_t base = (id * g.in[1] + ih) * W + off_w;
      std::fill(dst, dst + lo, T(0));
      if (g.s[2] == 1) {
        for (int64_t ow = lo; ow < hi; ++ow) dst[ow] = src[base + ow];
      } else {
        for (int64_t ow = lo; ow < hi; ++ow) dst[ow] = src[base + ow * g.s[2]];
      }
      std::fill(dst + hi, dst + OW, T(0));
    }
  }
}

// The adjoint of im2col: adds every column entry back onto its image element. Parallel over
// channels (a channel's rows only touch that channel), each channel summed in a fixed order.
template <class T>
void col2im(const T* col, const Geom& g, int64_t r0, int64_t r1, T* img) {
  const int64_t nc = (r1 - r0) * g.out[2], kp = g.kprod();
  const int64_t W = g.in[2], OW = g.out[2];
#pragma omp parallel for schedule(static) if (g.K() * nc > (1 << 16))
  for (int64_t c = 0; c < g.C; ++c) {
    T* dstc = img + c * g.lin();
    for (int64_t kk = 0; kk < kp; ++kk) {
      const int64_t kd = kk / (g.k[1] * g.k[2]), kh = (kk / g.k[2]) % g.k[1], kw = kk % g.k[2];
      const int64_t off_w = kw * g.d[2] - g.p[2];
      const int64_t lo = std::min(OW, first_at_least(-off_w, g.s[2]));
      const int64_t hi = std::max(lo, std::min(OW, first_at_least(W - off_w, g.s[2])));
      const T* src = col + (c * kp + kk) * nc;
      for (int64_t r = r0; r < r1; ++r, src += OW) {
        const int64_t od = r / g.out[1], oh = r % g.out[1];
        const int64_t id = od * g.s[0] - g.p[0] + kd * g.d[0];
        const int64_t ih = oh * g.s[1] - g.p[1] + kh * g.d[1];
        if (id < 0 || id >= g.in[0] || ih < 0 || ih >= g.in[1]) continue;
        const int64_t base = (id * g.in[1] + ih) * W + off_w;
        if (g.s[2] == 1) {
          for (int64_t ow = lo; ow < hi; ++ow) dstc[base + ow] += src[ow];
        } else {
          for (int64_t ow = lo; ow < hi; ++ow) dstc[base + ow * g.s[2]] += src[ow];
        }
      }
    }
  }
}

// The column matrix is built a slab of output rows at a time, so a 256-channel 3x3x3 conv on 32^3
// voxels needs tens of megabytes, not a gigabyte. The slab size depends only on the shapes, so
// results do not depend on the thread count.
constexpr int64_t kColBudget = int64_t(1) << 22;  // elements

// The three products every convolution and its gradients reduce to, for one (batch, group):
// with cols(img) the [K, Lout] column matrix and A a [M, Lout] column-side block,
//   gather:      A = W cols(img)              (W [M, K])
//   scatter:     img += cols^T(W^T A)         (the adjoint of gather in img)
//   weight_grad: Wt += cols(img) A^T          (Wt [K, M], the adjoint of gather in W, transposed)
template <class T>
class Lowering {
 public:
  explicit Lowering(const Geom& g) : g_(g), R_(g.out[0] * g.out[1]) {
    rpc_ = std::max<int64_t>(1, kColBudget / std::max<int64_t>(1, g.K() * g.out[2]));
    rpc_ = std::min(rpc_, std::max<int64_t>(R_, 1));
    if (!g.identity()) col_.resize(size_t(g.K() * rpc_ * g.out[2]));
  }

  void gather(const T* img, const T* w, int64_t M, T* a) {
    const int64_t K = g_.K(), L = g_.lout();
    if (g_.identity()) {
      kernels::gemm(false, false, M, L, K, T(1), w, K, img, L, T(0), a, L);
      return;
    }
    for (int64_t r0 = 0; r0 < R_; r0 += rpc_) {
      const int64_t r1 = std::min(R_, r0 + rpc_), nc = (r1 - r0) * g_.out[2];
      im2col(img, g_, r0, r1, col_.data());
      kernels::gemm(false, false, M, nc, K, T(1), w, K, col_.data(), nc, T(0), a + r0 * g_.out[2], L);
    }
  }

  void scatter(const T* a, const T* w, int64_t M, T* img) {
    const int64_t K = g_.K(), L = g_.lout();
    if (g_.identity()) {
      kernels::gemm(true, false, K, L, M, T(1), w, K, a, L, T(1), img, L);
      return;
    }
    for (int64_t r0 = 0; r0 < R_; r0 += rpc_) {
      const int64_t r1 = std::min(R_, r0 + rpc_), nc = (r1 - r0) * g_.out[2];
      kernels::gemm(true, false, K, nc, M, T(1), w, K, a + r0 * g_.out[2], L, T(0), col_.data(), nc);
      col2im(col_.data(), g_, r0, r1, img);
    }
  }

  void weight_grad(const T* img, const T* a, int64_t M, T* wt) {
    const int64_t K = g_.K(), L = g_.lout();
    if (g_.identity()) {
      kernels::gemm(false, true, K, M, L, T(1), img, L, a, L, T(1), wt, M);
      return;
    }
    for (int64_t r0 = 0; r0 < R_; r0 += rpc_) {
      const int64_t r1 = std::min(R_, r0 + rpc_), nc = (r1 - r0) * g_.out[2];
      im2col(img, g_, r0, r1, col_.data());
      kernels::gemm(false, true, K, M, nc, T(1), col_.data(), nc, a + r0 * g_.out[2], L, T(1), wt, M);
    }
  }

 private:
  const Geom& g_;
  int64_t R_, rpc_ = 1;
  std::vector<T> col_;
};

// wt [groups][K, M] -> w [groups][M, K].
template <class T>
void untranspose_groups(const std::vector<T>& wt, int64_t groups, int64_t K, int64_t M, T* w) {
  for (int64_t gi = 0; gi < groups; ++gi)
    for (int64_t m = 0; m < M; ++m)
      for (int64_t k = 0; k < K; ++k) w[(gi * M + m) * K + k] = wt[size_t((gi * K + k) * M + m)];
}

template <class T>
void add_bias(T* y, const T* b, int64_t N, int64_t C, int64_t L) {
#pragma omp parallel for schedule(static) if (N * C * L > (1 << 16))
  for (int64_t nc = 0; nc < N * C; ++nc) {
    const T bv = b[nc % C];
    T* p = y + nc * L;
    for (int64_t i = 0; i < L; ++i) p[i] += bv;
  }
}

template <class T>
void bias_grad(const T* gy, int64_t N, int64_t C, int64_t L, T* db) {
  for (int64_t c = 0; c < C; ++c) {
    double s = 0;
    for (int64_t n = 0; n < N; ++n) {
      const T* p = gy + (n * C + c) * L;
      for (int64_t i = 0; i < L; ++i) s += double(p[i]);
    }
    db[c] = T(s);
  }
}

// PyTorch's int-or-tuple arguments, placed on the trailing `nd` of the three axes.
Ax3 per_axis(const SizeArgs& v, int nd, int64_t fill, const char* where, const char* what) {
  PUP_CHECK(v.size() == 1 || int64_t(v.size()) == nd, where, what, ": got ", v.size(),
            " values, expected 1 or ", nd);
  Ax3 r{fill, fill, fill};
  for (int a = 0; a < nd; ++a) r[size_t(3 - nd + a)] = v.size() == 1 ? v[0] : v[size_t(a)];
  return r;
}

// Spatial sizes of x (batched [N, C, ...]) padded to three axes.
Ax3 spatial3(const Shape& s, int nd) {
  Ax3 r{1, 1, 1};
  for (int a = 0; a < nd; ++a) r[size_t(3 - nd + a)] = s[s.size() - size_t(nd) + size_t(a)];
  return r;
}

Shape with_spatial(const Shape& lead, const Ax3& sp, int nd) {
  Shape s = lead;
  for (int a = 0; a < nd; ++a) s.push_back(sp[size_t(3 - nd + a)]);
  return s;
}

std::string ax_str(const Ax3& v, int nd) {
  Shape s(v.end() - nd, v.end());
  return shape_str(s);
}

// The checks and shapes shared by conv and transposed conv.
struct ConvSetup {
  bool batched = true;
  int64_t N = 1, Cin = 0, Cout = 0, groups = 1;
  Geom g;
  Shape out_shape;
};

void check_common(const char* where, int nd, const Tensor& x, const Tensor& w, const Tensor& b,
                  int64_t groups) {
  PUP_CHECK(x.defined() && w.defined(), where, "undefined input or weight");
  PUP_CHECK(x.dim() == nd + 1 || x.dim() == nd + 2, where, "input rank: got ", shape_str(x.shape()),
            ", expected ", nd + 1, "-D (unbatched) or ", nd + 2, "-D (batched)");
  PUP_CHECK(w.dim() == nd + 2, where, "weight rank: got ", shape_str(w.shape()), ", expected ",
            nd + 2, "-D");
  PUP_CHECK(is_compute_float(x.dtype()), where, "dtype: got ", dtype_name(x.dtype()),
            ", expected f32 or f64");
  check_same_dtype(x, w, where);
  if (b.defined()) check_same_dtype(x, b, where);
  PUP_CHECK(groups >= 1, where, "groups: got ", groups, ", expected >= 1");
}

void check_geometry(const char* where, int nd, const Geom& g) {
  for (int a = 3 - nd; a < 3; ++a) {
    PUP_CHECK(g.s[a] >= 1, where, "stride: got ", ax_str(g.s, nd), ", expected all >= 1");
    PUP_CHECK(g.d[a] >= 1, where, "dilation: got ", ax_str(g.d, nd), ", expected all >= 1");
    PUP_CHECK(g.p[a] >= 0, where, "padding: got ", ax_str(g.p, nd), ", expected all >= 0");
  }
}

ConvSetup setup_conv(const char* where, int nd, const Tensor& x, const Tensor& w, const Tensor& b,
                     const SizeArgs& stride, const SizeArgs& padding, const SizeArgs& dilation,
                     int64_t groups) {
  check_common(where, nd, x, w, b, groups);
  ConvSetup cs;
  cs.batched = x.dim() == nd + 2;
  cs.N = cs.batched ? x.size(0) : 1;
  cs.Cin = x.size(cs.batched ? 1 : 0);
  cs.Cout = w.size(0);
  cs.groups = groups;
  PUP_CHECK(cs.Cout % groups == 0, where, "out channels: got ", cs.Cout,
            ", expected a multiple of groups ", groups);
  PUP_CHECK(w.size(1) * groups == cs.Cin, where, "input channels: got ", cs.Cin, ", expected ",
            w.size(1) * groups, " (weight ", shape_str(w.shape()), ", groups ", groups, ")");
  if (b.defined())
    PUP_CHECK(b.dim() == 1 && b.size(0) == cs.Cout, where, "bias shape: got ",
              shape_str(b.shape()), ", expected [", cs.Cout, "]");
  Geom& g = cs.g;
  g.C = cs.Cin / groups;
  g.in = spatial3(x.shape(), nd);
  g.k = spatial3(w.shape(), nd);
  g.s = per_axis(stride, nd, 1, where, "stride");
  g.p = per_axis(padding, nd, 0, where, "padding");
  g.d = per_axis(dilation, nd, 1, where, "dilation");
  check_geometry(where, nd, g);
  for (int a = 0; a < 3; ++a) {
    const int64_t span = g.d[a] * (g.k[a] - 1) + 1, padded = g.in[a] + 2 * g.p[a];
    PUP_CHECK(span <= padded, where, "kernel size: got ", ax_str(g.k, nd), " (dilated), expected ",
              "at most the padded input ", ax_str(Ax3{g.in[0] + 2 * g.p[0], g.in[1] + 2 * g.p[1],
                                                       g.in[2] + 2 * g.p[2]}, nd));
    g.out[a] = (padded - span) / g.s[a] + 1;
  }
  Shape lead = cs.batched ? Shape{cs.N, cs.Cout} : Shape{cs.Cout};
  cs.out_shape = with_spatial(lead, g.out, nd);
  return cs;
}

ConvSetup setup_conv_transpose(const char* where, int nd, const Tensor& x, const Tensor& w,
                               const Tensor& b, const SizeArgs& stride, const SizeArgs& padding,
                               const SizeArgs& output_padding, int64_t groups,
                               const SizeArgs& dilation) {
  check_common(where, nd, x, w, b, groups);
  ConvSetup cs;
  cs.batched = x.dim() == nd + 2;
  cs.N = cs.batched ? x.size(0) : 1;
  cs.Cin = x.size(cs.batched ? 1 : 0);
  cs.groups = groups;
  PUP_CHECK(w.size(0) == cs.Cin, where, "input channels: got ", cs.Cin, ", expected ", w.size(0),
            " (weight ", shape_str(w.shape()), ")");
  PUP_CHECK(cs.Cin % groups == 0, where, "in channels: got ", cs.Cin,
            ", expected a multiple of groups ", groups);
  cs.Cout = w.size(1) * groups;
  if (b.defined())
    PUP_CHECK(b.dim() == 1 && b.size(0) == cs.Cout, where, "bias shape: got ",
              shape_str(b.shape()), ", expected [", cs.Cout, "]");
  Geom& g = cs.g;
  g.C = cs.Cout / groups;
  g.out = spatial3(x.shape(), nd);  // the column side is the transposed conv's input
  g.k = spatial3(w.shape(), nd);
  g.s = per_axis(stride, nd, 1, where, "stride");
  g.p = per_axis(padding, nd, 0, where, "padding");
  g.d = per_axis(dilation, nd, 1, where, "dilation");
  Ax3 op = per_axis(output_padding, nd, 0, where, "output_padding");
  check_geometry(where, nd, g);
  for (int a = 0; a < 3; ++a) {
    PUP_CHECK(op[a] >= 0 && (op[a] < g.s[a] || op[a] < g.d[a]), where, "output_padding: got ",
              ax_str(op, nd), ", expected each smaller than its stride or dilation");
    g.in[a] = (g.out[a] - 1) * g.s[a] - 2 * g.p[a] + g.d[a] * (g.k[a] - 1) + op[a] + 1;
    PUP_CHECK(g.in[a] >= 1, where, "output size: got ", ax_str(g.in, nd), ", expected all >= 1");
  }
  Shape lead = cs.batched ? Shape{cs.N, cs.Cout} : Shape{cs.Cout};
  cs.out_shape = with_spatial(lead, g.in, nd);
  return cs;
}

// Convolution and transposed convolution are the same two products with the roles of input and
// output swapped: the image side (C channels per group, Limg positions) is the input of a
// convolution and the output of a transposed one; the column side (M channels per group, Lcol
// positions) the other way round. Forward of one is the gather / scatter the other uses for dx.
Tensor lowered_conv(const char* name, bool transposed, const ConvSetup& cs, const Tensor& x, const Tensor& w,
                    const Tensor& b) {
  Tensor xc = x.detach().contiguous(), wc = w.detach().contiguous();
  Tensor bc = b.defined() ? b.detach().contiguous() : Tensor();
  const Geom& g = cs.g;
  const int64_t G = cs.groups, K = g.K(), Limg = g.lin(), Lcol = g.lout();
  const int64_t M = (transposed ? cs.Cin : cs.Cout) / G;
  const int64_t img_ch = transposed ? cs.Cout : cs.Cin, col_ch = transposed ? cs.Cin : cs.Cout;
  auto img_off = [=](int64_t n, int64_t gi) { return (n * img_ch + gi * g.C) * Limg; };
  auto col_off = [=](int64_t n, int64_t gi) { return (n * col_ch + gi * M) * Lcol; };
  const int64_t Lout = transposed ? Limg : Lcol;
  // gather overwrites its output; scatter accumulates into it.
  Tensor out = transposed ? zeros(cs.out_shape, x.dtype()) : empty(cs.out_shape, x.dtype());
  dispatch_float(x.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    Lowering<T> low(g);
    const T* px = xc.data<T>();
    const T* pw = wc.data<T>();
    T* py = out.data<T>();
    for (int64_t n = 0; n < cs.N; ++n)
      for (int64_t gi = 0; gi < G; ++gi) {
        if (transposed) low.scatter(px + col_off(n, gi), pw + gi * M * K, M, py + img_off(n, gi));
        else low.gather(px + img_off(n, gi), pw + gi * M * K, M, py + col_off(n, gi));
      }
    if (bc.defined()) add_bias(py, bc.data<T>(), cs.N, cs.Cout, Lout);
    return 0;
  });
  if (needs_grad({x, w, b})) {
    const bool gx = x.requires_grad(), gw = w.requires_grad(), gb = b.defined() && b.requires_grad();
    Shape xs = x.shape(), ws = w.shape();
    attach(out, name, {x, w, b}, [=](const Tensor& grad) {
      Tensor gy = grad.contiguous();
      Tensor dx = gx ? (transposed ? empty(xs, xc.dtype()) : zeros(xs, xc.dtype())) : Tensor();
      Tensor dw = gw ? empty(ws, xc.dtype()) : Tensor();
      Tensor db = gb ? empty({cs.Cout}, xc.dtype()) : Tensor();
      dispatch_float(xc.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        Lowering<T> low(g);
        const T* px = xc.data<T>();
        const T* pw = wc.data<T>();
        const T* pg = gy.data<T>();
        std::vector<T> wt(gw ? size_t(G * K * M) : 0, T(0));
        for (int64_t n = 0; n < cs.N; ++n)
          for (int64_t gi = 0; gi < G; ++gi) {
            const T* wg = pw + gi * M * K;
            if (transposed) {
              if (gx) low.gather(pg + img_off(n, gi), wg, M, dx.data<T>() + col_off(n, gi));
              if (gw) low.weight_grad(pg + img_off(n, gi), px + col_off(n, gi), M, wt.data() + gi * K * M);
            } else {
              if (gx) low.scatter(pg + col_off(n, gi), wg, M, dx.data<T>() + img_off(n, gi));
              if (gw) low.weight_grad(px + img_off(n, gi), pg + col_off(n, gi), M, wt.data() + gi * K * M);
            }
          }
        if (gw) untranspose_groups(wt, G, K, M, dw.data<T>());
        if (gb) bias_grad(pg, cs.N, cs.Cout, Lout, db.data<T>());
        return 0;
      });
      return std::vector<Tensor>{dx, dw, db};
    });
  }
  return out;
}

Tensor conv_impl(const char* name, int nd, const Tensor& x, const Tensor& w, const Tensor& b,
                 const SizeArgs& stride, const SizeArgs& padding, const SizeArgs& dilation,
                 int64_t groups) {
  return lowered_conv(name, false, setup_conv(name, nd, x, w, b, stride, padding, dilation, groups), x, w, b);
}

Tensor conv_transpose_impl(const char* name, int nd, const Tensor& x, const Tensor& w,
                           const Tensor& b, const SizeArgs& stride, const SizeArgs& padding,
                           const SizeArgs& output_padding, int64_t groups,
                           const SizeArgs& dilation) {
  return lowered_conv(name, true,
                      setup_conv_transpose(name, nd, x, w, b, stride, padding, output_padding, groups, dilation),
                      x, w, b);
}

// ---- pooling ----

struct PoolSetup {
  bool batched = true;
  int64_t planes = 1;  // N * C
  Ax3 in{1, 1, 1}, out{1, 1, 1}, k{1, 1, 1}, s{1, 1, 1}, p{0, 0, 0}, d{1, 1, 1};
  Shape out_shape;
  int64_t lin() const { return in[0] * in[1] * in[2]; }
  int64_t lout() const { return out[0] * out[1] * out[2]; }
};

// torch's pooling_output_shape: floor (or ceil) division, and a ceil-mode window must start
// inside the input or its left padding.
int64_t pool_out_size(int64_t in, int64_t k, int64_t s, int64_t p, int64_t d, bool ceil_mode) {
  int64_t num = in + 2 * p - d * (k - 1) - 1 + (ceil_mode ? s - 1 : 0);
  int64_t q = num >= 0 ? num / s : -((-num + s - 1) / s);
  int64_t o = q + 1;
  if (ceil_mode && (o - 1) * s >= in + p) --o;
  return o;
}

PoolSetup setup_pool(const char* where, int nd, const Tensor& x, const SizeArgs& kernel,
                     const SizeArgs& stride, const SizeArgs& padding, const SizeArgs& dilation,
                     bool ceil_mode) {
  PUP_CHECK(x.defined(), where, "undefined input");
  PUP_CHECK(x.dim() == nd + 1 || x.dim() == nd + 2, where, "input rank: got ", shape_str(x.shape()),
            ", expected ", nd + 1, "-D (unbatched) or ", nd + 2, "-D (batched)");
  PUP_CHECK(is_compute_float(x.dtype()), where, "dtype: got ", dtype_name(x.dtype()),
            ", expected f32 or f64");
  PoolSetup ps;
  ps.batched = x.dim() == nd + 2;
  for (int64_t a = 0; a < x.dim() - nd; ++a) ps.planes *= x.size(a);
  ps.in = spatial3(x.shape(), nd);
  ps.k = per_axis(kernel, nd, 1, where, "kernel_size");
  ps.s = stride.empty() ? ps.k : per_axis(stride, nd, 1, where, "stride");
  ps.p = per_axis(padding, nd, 0, where, "padding");
  ps.d = per_axis(dilation, nd, 1, where, "dilation");
  for (int a = 3 - nd; a < 3; ++a) {
    PUP_CHECK(ps.k[a] >= 1, where, "kernel_size: got ", ax_str(ps.k, nd), ", expected all >= 1");
    PUP_CHECK(ps.s[a] >= 1, where, "stride: got ", ax_str(ps.s, nd), ", expected all >= 1");
    PUP_CHECK(ps.d[a] >= 1, where, "dilation: got ", ax_str(ps.d, nd), ", expected all >= 1");
    PUP_CHECK(ps.p[a] >= 0 && ps.p[a] <= ps.k[a] / 2, where, "padding: got ", ax_str(ps.p, nd),
              ", expected at most half the kernel size ", ax_str(ps.k, nd));
    ps.out[a] = pool_out_size(ps.in[a], ps.k[a], ps.s[a], ps.p[a], ps.d[a], ceil_mode);
    PUP_CHECK(ps.out[a] >= 1, where, "output size: got ", ps.out[a], " on an axis of input ",
              shape_str(x.shape()), ", expected >= 1 (input too small for the kernel)");
  }
  Shape lead(x.shape().begin(), x.shape().end() - nd);
  ps.out_shape = with_spatial(lead, ps.out, nd);
  return ps;
}

template <class T>
void max_pool_forward(const T* x, const PoolSetup& ps, T* y, int64_t* idx) {
  const int64_t Lin = ps.lin(), Lout = ps.lout();
#pragma omp parallel for schedule(static) if (ps.planes * Lout > (1 << 14))
  for (int64_t pl = 0; pl < ps.planes; ++pl) {
    const T* xp = x + pl * Lin;
    int64_t o = pl * Lout;
    for (int64_t od = 0; od < ps.out[0]; ++od)
      for (int64_t oh = 0; oh < ps.out[1]; ++oh)
        for (int64_t ow = 0; ow < ps.out[2]; ++ow, ++o) {
          const int64_t d0 = od * ps.s[0] - ps.p[0], h0 = oh * ps.s[1] - ps.p[1],
                        w0 = ow * ps.s[2] - ps.p[2];
          // The index reported when every tap is -inf is the first in-bounds tap (as torch);
          // -1 marks a window without one, which the backward skips.
          int64_t best_i = -1;
          T best = -std::numeric_limits<T>::infinity();
          for (int64_t kd = 0; kd < ps.k[0]; ++kd) {
            const int64_t id = d0 + kd * ps.d[0];
            if (id < 0 || id >= ps.in[0]) continue;
            for (int64_t kh = 0; kh < ps.k[1]; ++kh) {
              const int64_t ih = h0 + kh * ps.d[1];
              if (ih < 0 || ih >= ps.in[1]) continue;
              for (int64_t kw = 0; kw < ps.k[2]; ++kw) {
                const int64_t iw = w0 + kw * ps.d[2];
                if (iw < 0 || iw >= ps.in[2]) continue;
                const int64_t i = (id * ps.in[1] + ih) * ps.in[2] + iw;
                const T v = xp[i];
                if (best_i < 0 || v > best || std::isnan(v)) {
                  best = v;
                  best_i = i;
                }
              }
            }
          }
          y[o] = best;
          if (idx) idx[o] = best_i;
        }
  }
}

std::pair<Tensor, Tensor> max_pool_impl(const char* name, int nd, const Tensor& x,
                                        const SizeArgs& kernel, const SizeArgs& stride,
                                        const SizeArgs& padding, const SizeArgs& dilation,
                                        bool ceil_mode, bool return_indices) {
  const PoolSetup ps = setup_pool(name, nd, x, kernel, stride, padding, dilation, ceil_mode);
  Tensor xc = x.detach().contiguous();
  Tensor out = empty(ps.out_shape, x.dtype());
  // Inference skips the i64 index tensor: it is twice the size of an f32 output.
  const bool grad = needs_grad({x});
  Tensor idx = grad || return_indices ? empty(ps.out_shape, DType::I64) : Tensor();
  dispatch_float(x.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    max_pool_forward(xc.data<T>(), ps, out.data<T>(), idx.defined() ? idx.data<int64_t>() : nullptr);
    return 0;
  });
  if (grad) {
    Shape xs = x.shape();
    const int64_t planes = ps.planes, Lin = ps.lin(), Lout = ps.lout();
    attach(out, name, {x}, [idx, xs, planes, Lin, Lout, name](const Tensor& grad) {
      Tensor gy = grad.contiguous();
      Tensor dx = zeros(xs, gy.dtype());
      dispatch_float(gy.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        const T* pg = gy.data<T>();
        const int64_t* pi = idx.data<int64_t>();
        T* pd = dx.data<T>();
#pragma omp parallel for schedule(static) if (planes * Lout > (1 << 14))
        for (int64_t pl = 0; pl < planes; ++pl)
          for (int64_t o = pl * Lout; o < (pl + 1) * Lout; ++o)
            if (pi[o] >= 0) pd[pl * Lin + pi[o]] += pg[o];
        return 0;
      });
      return std::vector<Tensor>{dx};
    });
  }
  return {out, idx};
}

// One window of average pooling: the clipped range per axis and the divisor.
struct AvgWindow {
  Ax3 lo, hi;
  int64_t divisor;
  bool empty;
};

AvgWindow avg_window(const PoolSetup& ps, const Ax3& o, bool count_include_pad,
                     int64_t divisor_override) {
  AvgWindow w{};
  int64_t padded_count = 1, count = 1;
  w.empty = false;
  for (int a = 0; a < 3; ++a) {
    int64_t lo = o[a] * ps.s[a] - ps.p[a];
    int64_t hi = std::min(lo + ps.k[a], ps.in[a] + ps.p[a]);
    padded_count *= hi - lo;
    lo = std::max<int64_t>(lo, 0);
    hi = std::min(hi, ps.in[a]);
    if (lo >= hi) w.empty = true;
    count *= std::max<int64_t>(hi - lo, 0);
    w.lo[a] = lo;
    w.hi[a] = hi;
  }
  w.divisor = divisor_override > 0 ? divisor_override : (count_include_pad ? padded_count : count);
  return w;
}

Tensor avg_pool_impl(const char* name, int nd, const Tensor& x, const SizeArgs& kernel,
                     const SizeArgs& stride, const SizeArgs& padding, bool ceil_mode,
                     bool count_include_pad, int64_t divisor_override) {
  const PoolSetup ps = setup_pool(name, nd, x, kernel, stride, padding, {1}, ceil_mode);
  PUP_CHECK(divisor_override >= 0, name, "divisor_override: got ", divisor_override,
            ", expected > 0 (or 0 for none)");
  Tensor xc = x.detach().contiguous();
  Tensor out = empty(ps.out_shape, x.dtype());
  dispatch_float(x.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    const T* px = xc.data<T>();
    T* py = out.data<T>();
    const int64_t Lin = ps.lin(), Lout = ps.lout();
#pragma omp parallel for schedule(static) if (ps.planes * Lout > (1 << 14))
    for (int64_t pl = 0; pl < ps.planes; ++pl) {
      const T* xp = px + pl * Lin;
      int64_t o = pl * Lout;
      for (int64_t od = 0; od < ps.out[0]; ++od)
        for (int64_t oh = 0; oh < ps.out[1]; ++oh)
          for (int64_t ow = 0; ow < ps.out[2]; ++ow, ++o) {
            AvgWindow w = avg_window(ps, {od, oh, ow}, count_include_pad, divisor_override);
            T s = 0;
            if (!w.empty)
              for (int64_t id = w.lo[0]; id < w.hi[0]; ++id)
                for (int64_t ih = w.lo[1]; ih < w.hi[1]; ++ih)
                  for (int64_t iw = w.lo[2]; iw < w.hi[2]; ++iw)
                    s += xp[(id * ps.in[1] + ih) * ps.in[2] + iw];
            py[o] = w.empty ? T(0) : s / T(w.divisor);
          }
    }
    return 0;
  });
  if (needs_grad({x})) {
    Shape xs = x.shape();
    attach(out, name, {x}, [ps, xs, count_include_pad, divisor_override, name](const Tensor& grad) {
      Tensor gy = grad.contiguous();
      Tensor dx = zeros(xs, gy.dtype());
      dispatch_float(gy.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        const T* pg = gy.data<T>();
        T* pd = dx.data<T>();
        const int64_t Lin = ps.lin(), Lout = ps.lout();
#pragma omp parallel for schedule(static) if (ps.planes * Lout > (1 << 14))
        for (int64_t pl = 0; pl < ps.planes; ++pl) {
          T* dp = pd + pl * Lin;
          int64_t o = pl * Lout;
          for (int64_t od = 0; od < ps.out[0]; ++od)
            for (int64_t oh = 0; oh < ps.out[1]; ++oh)
              for (int64_t ow = 0; ow < ps.out[2]; ++ow, ++o) {
                AvgWindow w = avg_window(ps, {od, oh, ow}, count_include_pad, divisor_override);
                if (w.empty) continue;
                const T v = pg[o] / T(w.divisor);
                for (int64_t id = w.lo[0]; id < w.hi[0]; ++id)
                  for (int64_t ih = w.lo[1]; ih < w.hi[1]; ++ih)
                    for (int64_t iw = w.lo[2]; iw < w.hi[2]; ++iw)
                      dp[(id * ps.in[1] + ih) * ps.in[2] + iw] += v;
              }
        }
        return 0;
      });
      return std::vector<Tensor>{dx};
    });
  }
  return out;
}

}  // namespace

Tensor conv1d(const Tensor& x, const Tensor& w, const Tensor& b, const SizeArgs& stride,
              const SizeArgs& padding, const SizeArgs& dilation, int64_t groups) {
  return conv_impl("conv1d", 1, x, w, b, stride, padding, dilation, groups);
}
Tensor conv2d(const Tensor& x, const Tensor& w, const Tensor& b, const SizeArgs& stride,
              const SizeArgs& padding, const SizeArgs& dilation, int64_t groups) {
  return conv_impl("conv2d", 2, x, w, b, stride, padding, dilation, groups);
}
Tensor conv3d(const Tensor& x, const Tensor& w, const Tensor& b, const SizeArgs& stride,
              const SizeArgs& padding, const SizeArgs& dilation, int64_t groups) {
  return conv_impl("conv3d", 3, x, w, b, stride, padding, dilation, groups);
}

Tensor conv_transpose1d(const Tensor& x, const Tensor& w, const Tensor& b, const SizeArgs& stride,
                        const SizeArgs& padding, const SizeArgs& output_padding, int64_t groups,
                        const SizeArgs& dilation) {
  return conv_transpose_impl("conv_transpose1d", 1, x, w, b, stride, padding, output_padding,
                             groups, dilation);
}
Tensor conv_transpose2d(const Tensor& x, const Tensor& w, const Tensor& b, const SizeArgs& stride,
                        const SizeArgs& padding, const SizeArgs& output_padding, int64_t groups,
                        const SizeArgs& dilation) {
  return conv_transpose_impl("conv_transpose2d", 2, x, w, b, stride, padding, output_padding,
                             groups, dilation);
}
Tensor conv_transpose3d(const Tensor& x, const Tensor& w, const Tensor& b, const SizeArgs& stride,
                        const SizeArgs& padding, const SizeArgs& output_padding, int64_t groups,
                        const SizeArgs& dilation) {
  return conv_transpose_impl("conv_transpose3d", 3, x, w, b, stride, padding, output_padding,
                             groups, dilation);
}

Tensor max_pool2d(const Tensor& x, const SizeArgs& kernel, const SizeArgs& stride,
                  const SizeArgs& padding, const SizeArgs& dilation, bool ceil_mode) {
  return max_pool_impl("max_pool2d", 2, x, kernel, stride, padding, dilation, ceil_mode, false).first;
}
Tensor max_pool3d(const Tensor& x, const SizeArgs& kernel, const SizeArgs& stride,
                  const SizeArgs& padding, const SizeArgs& dilation, bool ceil_mode) {
  return max_pool_impl("max_pool3d", 3, x, kernel, stride, padding, dilation, ceil_mode, false).first;
}
std::pair<Tensor, Tensor> max_pool2d_with_indices(const Tensor& x, const SizeArgs& kernel,
                                                  const SizeArgs& stride, const SizeArgs& padding,
                                                  const SizeArgs& dilation, bool ceil_mode) {
  return max_pool_impl("max_pool2d", 2, x, kernel, stride, padding, dilation, ceil_mode, true);
}

Tensor avg_pool2d(const Tensor& x, const SizeArgs& kernel, const SizeArgs& stride,
                  const SizeArgs& padding, bool ceil_mode, bool count_include_pad,
                  int64_t divisor_override) {
  return avg_pool_impl("avg_pool2d", 2, x, kernel, stride, padding, ceil_mode, count_include_pad,
                       divisor_override);
}
Tensor avg_pool3d(const Tensor& x, const SizeArgs& kernel, const SizeArgs& stride,
                  const SizeArgs& padding, bool ceil_mode, bool count_include_pad,
                  int64_t divisor_override) {
  return avg_pool_impl("avg_pool3d", 3, x, kernel, stride, padding, ceil_mode, count_include_pad,
                       divisor_override);
}

}  // namespace pup
