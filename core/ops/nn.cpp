#include "core/ops/nn.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/ops/map.h"
#include "core/ops/view.h"

namespace pup {

namespace {

constexpr int64_t kParallelWork = 1 << 15;
constexpr int64_t kColBlock = 256;

// f(r) for every row; rows write disjoint outputs, so the thread count never changes a result.
template <class F>
void for_rows(int64_t rows, int64_t row_len, F&& f) {
  const bool par = rows > 1 && rows * row_len >= kParallelWork;
#pragma omp parallel for schedule(static) if (par)
  for (int64_t r = 0; r < rows; ++r) f(r);
}

// f(c0, c1) over fixed blocks of columns, for sums down the rows (parameter gradients): each
// block adds its rows in order, so the blocks' results are independent of the thread count.
template <class F>
void for_col_blocks(int64_t cols, int64_t rows, F&& f) {
  const int64_t nb = (cols + kColBlock - 1) / kColBlock;
  const bool par = nb > 1 && rows * cols >= kParallelWork;
#pragma omp parallel for schedule(static) if (par)
  for (int64_t b = 0; b < nb; ++b) f(b * kColBlock, std::min(cols, (b + 1) * kColBlock));
}

void check_float(const Tensor& x, const char* where) {
  PUP_CHECK(x.defined(), where, "undefined input");
  PUP_CHECK(is_compute_float(x.dtype()), where, "dtype: got ", dtype_name(x.dtype()),
            ", expected f32 or f64");
}

void check_param(const Tensor& p, const char* what, const Tensor& x, const Shape& shape,
                 const char* where) {
  if (!p.defined()) return;
  PUP_CHECK(p.dtype() == x.dtype(), where, what, " dtype: got ", dtype_name(p.dtype()),
            ", expected ", dtype_name(x.dtype()));
  PUP_CHECK(p.shape() == shape, where, what, " shape: got ", shape_str(p.shape()), ", expected ",
            shape_str(shape));
}

// x's elements, contiguous and outside the graph (a copy only when the layout needs one).
Tensor plain(const Tensor& x) {
  if (!x.defined()) return x;
  NoGrad ng;
  return x.detach().contiguous();
}

// plain(x) with axis `dim` moved last, so every op along `dim` runs over contiguous rows.
Tensor to_last(const Tensor& x, int64_t dim) {
  if (x.dim() == 0 || dim == x.dim() - 1) return plain(x);
  NoGrad ng;
  std::vector<int64_t> order;
  for (int64_t d = 0; d < x.dim(); ++d)
    if (d != dim) order.push_back(d);
  order.push_back(dim);
  return permute(x.detach(), order).contiguous();
}

// Inverse of to_last: y laid out as to_last(x, dim) back to x's `shape`, contiguous.
Tensor from_last(const Tensor& y, const Shape& shape, int64_t dim) {
  const int64_t nd = int64_t(shape.size());
  if (nd == 0 || dim == nd - 1) return y;
  NoGrad ng;
  std::vector<int64_t> order(static_cast<size_t>(nd));
  for (int64_t d = 0; d < nd; ++d) order[d] = d < dim ? d : (d == dim ? nd - 1 : d - 1);
  return permute(y, order).contiguous();
}

// ---- softmax / log_softmax -------------------------------------------------------------------

template <class T>
void softmax_row(const T* x, T* y, int64_t n, bool log) {
  T m = -std::numeric_limits<T>::infinity();
  for (int64_t i = 0; i < n; ++i) m = std::max(m, x[i]);
  double s = 0;
  if (log) {
    for (int64_t i = 0; i < n; ++i) s += double(std::exp(x[i] - m));
    const double lse = double(m) + std::log(s);
    for (int64_t i = 0; i < n; ++i) y[i] = T(double(x[i]) - lse);
  } else {
    for (int64_t i = 0; i < n; ++i) {
      T e = std::exp(x[i] - m);
      y[i] = e;
      s += double(e);
    }
    const T inv = T(1.0 / s);
    for (int64_t i = 0; i < n; ++i) y[i] *= inv;
  }
}

// softmax: gx = y (g - <g, y>). log_softmax: gx = g - exp(y) sum(g).
template <class T>
void softmax_backward_row(const T* y, const T* g, T* gx, int64_t n, bool log) {
  double s = 0;
  if (log) {
    for (int64_t i = 0; i < n; ++i) s += double(g[i]);
    for (int64_t i = 0; i < n; ++i) gx[i] = T(double(g[i]) - double(std::exp(y[i])) * s);
  } else {
    for (int64_t i = 0; i < n; ++i) s += double(g[i]) * double(y[i]);
    for (int64_t i = 0; i < n; ++i) gx[i] = T(double(y[i]) * (double(g[i]) - s));
  }
}

Tensor softmax_op(const Tensor& x, int64_t dim, bool log) {
  const char* name = log ? "log_softmax" : "softmax";
  check_float(x, name);
  dim = wrap_dim(dim, x.dim(), name);
  const Shape shape = x.shape();
  const int64_t n = x.dim() ? shape[dim] : 1;
  const int64_t rows = n ? x.numel() / n : 0;
  Tensor xl = to_last(x, dim);
  Tensor yl = empty(xl.shape(), x.dtype());
  dispatch_float(x.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    const T* px = xl.data<T>();
    T* py = yl.data<T>();
    for_rows(rows, n, [&](int64_t r) { softmax_row(px + r * n, py + r * n, n, log); });
  });
  Tensor out = from_last(yl, shape, dim);
  if (needs_grad({x})) {
    Tensor y = yl.detach();  // may be out itself: a fresh alias keeps the node free of cycles
    attach(out, name, {x}, [y, shape, dim, n, rows, log, name](const Tensor& g) {
      Tensor gl = to_last(g, dim);
      Tensor gx = empty(y.shape(), y.dtype());
      dispatch_float(y.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        const T* py = y.data<T>();
        const T* pg = gl.data<T>();
        T* pgx = gx.data<T>();
        for_rows(rows, n, [&](int64_t r) {
          softmax_backward_row(py + r * n, pg + r * n, pgx + r * n, n, log);
        });
      });
      return std::vector<Tensor>{from_last(gx, shape, dim)};
    });
  }
  return out;
}

// ---- layer / group / instance norm -----------------------------------------------------------

// A normalisation as rows of `segs` segments of `seg_len` elements. Statistics are per row; the
// affine parameters are per segment, and row r uses parameters [(r % groups) * segs, +segs).
// layer_norm: segs = row length, seg_len = 1, groups = 1. group_norm: segs = C / G channels,
// seg_len = spatial size, groups = G.
struct NormPlan {
  int64_t rows = 0, segs = 1, seg_len = 1, groups = 1;
  int64_t row_len() const { return segs * seg_len; }
  int64_t params() const { return groups * segs; }
};

template <class T>
void norm_forward_row(const T* x, T* y, const T* w, const T* b, const NormPlan& p, double eps,
                      double& mean, double& rstd) {
  const int64_t m = p.row_len();
  double s = 0;
  for (int64_t i = 0; i < m; ++i) s += double(x[i]);
  mean = s / double(m);
  double v = 0;
  for (int64_t i = 0; i < m; ++i) {
    double d = double(x[i]) - mean;
    v += d * d;
  }
  rstd = 1.0 / std::sqrt(v / double(m) + eps);
  for (int64_t j = 0; j < p.segs; ++j) {
    const double wj = w ? double(w[j]) : 1.0, bj = b ? double(b[j]) : 0.0;
    const int64_t o = j * p.seg_len;
    for (int64_t k = 0; k < p.seg_len; ++k)
      y[o + k] = T((double(x[o + k]) - mean) * rstd * wj + bj);
  }
}

// With xh = (x - mean) rstd and gh = g w: gx = rstd (gh - mean(gh) - xh mean(gh xh)).
template <class T>
void norm_backward_row(const T* x, const T* g, const T* w, T* gx, const NormPlan& p, double mean,
                       double rstd) {
  const int64_t m = p.row_len();
  double a = 0, c = 0;
  for (int64_t j = 0; j < p.segs; ++j) {
    const double wj = w ? double(w[j]) : 1.0;
    const int64_t o = j * p.seg_len;
    for (int64_t k = 0; k < p.seg_len; ++k) {
      double gh = double(g[o + k]) * wj, xh = (double(x[o + k]) - mean) * rstd;
      a += gh;
      c += gh * xh;
    }
  }
  a /= double(m);
  c /= double(m);
  for (int64_t j = 0; j < p.segs; ++j) {
    const double wj = w ? double(w[j]) : 1.0;
    const int64_t o = j * p.seg_len;
    for (int64_t k = 0; k < p.seg_len; ++k) {
      double gh = double(g[o + k]) * wj, xh = (double(x[o + k]) - mean) * rstd;
      gx[o + k] = T(rstd * (gh - a - xh * c));
    }
  }
}

// gw[c] = sum of g xh and gb[c] = sum of g over every element parameter c touches.
template <class T>
void norm_param_grads(const T* x, const T* g, const double* mean, const double* rstd,
                      const NormPlan& p, T* gw, T* gb) {
  const int64_t m = p.row_len(), per_group = p.rows / p.groups;
  for_col_blocks(p.params(), p.rows * p.seg_len, [&](int64_t c0, int64_t c1) {
    double aw[kColBlock] = {}, ab[kColBlock] = {};
    for (int64_t n = 0; n < per_group; ++n)
      for (int64_t c = c0; c < c1; ++c) {
        const int64_t r = n * p.groups + c / p.segs, o = r * m + (c % p.segs) * p.seg_len;
        const double mu = mean[r], rs = rstd[r];
        double sw = 0, sb = 0;
        for (int64_t k = 0; k < p.seg_len; ++k) {
          sw += double(g[o + k]) * (double(x[o + k]) - mu) * rs;
          sb += double(g[o + k]);
        }
        aw[c - c0] += sw;
        ab[c - c0] += sb;
      }
    for (int64_t c = c0; c < c1; ++c) {
      if (gw) gw[c] = T(aw[c - c0]);
      if (gb) gb[c] = T(ab[c - c0]);
    }
  });
}

Tensor norm_op(const Tensor& x, const NormPlan& plan, const Shape& param_shape, const Tensor& w,
               const Tensor& b, double eps, const char* name) {
  Tensor xc = plain(x), wc = plain(w), bc = plain(b);
  Tensor out = empty(x.shape(), x.dtype());
  Tensor mean = empty({plan.rows}, DType::F64), rstd = empty({plan.rows}, DType::F64);
  dispatch_float(x.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    const T* px = xc.data<T>();
    const T* pw = wc.defined() ? wc.data<T>() : nullptr;
    const T* pb = bc.defined() ? bc.data<T>() : nullptr;
    T* py = out.data<T>();
    double* pm = mean.data<double>();
    double* pr = rstd.data<double>();
    const int64_t m = plan.row_len();
    for_rows(plan.rows, m, [&](int64_t r) {
      const int64_t po = (r % plan.groups) * plan.segs;
      norm_forward_row(px + r * m, py + r * m, pw ? pw + po : nullptr, pb ? pb + po : nullptr, plan,
                       eps, pm[r], pr[r]);
    });
  });
  if (needs_grad({x, w, b})) {
    const bool need_x = x.requires_grad(), need_w = w.defined() && w.requires_grad(),
               need_b = b.defined() && b.requires_grad();
    Shape xs = x.shape();
    attach(
        out, name, {x, w, b},
        [xc, wc, mean, rstd, plan, param_shape, xs, need_x, need_w, need_b, name](const Tensor& g) {
          Tensor gc = plain(g);
          Tensor gx = need_x ? empty(xs, xc.dtype()) : Tensor();
          Tensor gw = need_w ? empty(param_shape, xc.dtype()) : Tensor();
          Tensor gb = need_b ? empty(param_shape, xc.dtype()) : Tensor();
          dispatch_float(xc.dtype(), name, [&](auto tag) {
            using T = decltype(tag);
            const T* px = xc.data<T>();
            const T* pg = gc.data<T>();
            const T* pw = wc.defined() ? wc.data<T>() : nullptr;
            const double* pm = mean.data<double>();
            const double* pr = rstd.data<double>();
            const int64_t m = plan.row_len();
            if (need_x) {
              T* pgx = gx.data<T>();
              for_rows(plan.rows, m, [&](int64_t r) {
                const int64_t po = (r % plan.groups) * plan.segs;
                norm_backward_row(px + r * m, pg + r * m, pw ? pw + po : nullptr, pgx + r * m, plan,
                                  pm[r], pr[r]);
              });
            }
            if (need_w || need_b)
              norm_param_grads(px, pg, pm, pr, plan, need_w ? gw.data<T>() : nullptr,
                               need_b ? gb.data<T>() : nullptr);
          });
          return std::vector<Tensor>{gx, gw, gb};
        });
  }
  return out;
}

Tensor group_norm_impl(const Tensor& x, int64_t groups, const Tensor& w, const Tensor& b,
                       double eps, const char* name) {
  check_float(x, name);
  PUP_CHECK(x.dim() >= 2, name, "input shape: got ", shape_str(x.shape()), ", expected [N, C, *]");
  const int64_t N = x.size(0), C = x.size(1);
  const int64_t S = shape_numel(Shape(x.shape().begin() + 2, x.shape().end()));
  PUP_CHECK(groups > 0 && C % groups == 0, name, "groups: got ", groups, " for ", C,
            " channels, expected a divisor of the channel count");
  check_param(w, "weight", x, {C}, name);
  check_param(b, "bias", x, {C}, name);
  NormPlan plan;
  plan.groups = groups;
  plan.segs = C / groups;
  plan.seg_len = S;
  plan.rows = N * groups;
  return norm_op(x, plan, {C}, w, b, eps, name);
}

// ---- cross entropy ---------------------------------------------------------------------------

template <class T>
double row_lse(const T* x, int64_t n) {
  double m = -std::numeric_limits<double>::infinity();
  for (int64_t i = 0; i < n; ++i) m = std::max(m, double(x[i]));
  double s = 0;
  for (int64_t i = 0; i < n; ++i) s += std::exp(double(x[i]) - m);
  return m + std::log(s);
}

}  // namespace

Tensor softmax(const Tensor& x, int64_t dim) { return softmax_op(x, dim, false); }
Tensor log_softmax(const Tensor& x, int64_t dim) { return softmax_op(x, dim, true); }

Tensor layer_norm(const Tensor& x, const Shape& ns, const Tensor& weight, const Tensor& bias,
                  double eps) {
  const char* name = "layer_norm";
  check_float(x, name);
  const int64_t k = int64_t(ns.size());
  PUP_CHECK(k >= 1, name, "normalized_shape: got [], expected at least one axis");
  bool match = x.dim() >= k;
  for (int64_t i = 0; i < k && match; ++i) match = x.shape()[x.dim() - k + i] == ns[i];
  PUP_CHECK(match, name, "input shape: got ", shape_str(x.shape()), ", expected trailing axes ",
            shape_str(ns));
  check_param(weight, "weight", x, ns, name);
  check_param(bias, "bias", x, ns, name);
  NormPlan plan;
  plan.segs = shape_numel(ns);
  plan.rows = plan.segs ? x.numel() / plan.segs : 0;
  return norm_op(x, plan, ns, weight, bias, eps, name);
}

Tensor group_norm(const Tensor& x, int64_t groups, const Tensor& weight, const Tensor& bias,
                  double eps) {
  const char* name = "group_norm";
  if (x.defined() && x.dim() >= 2 && groups > 0 && x.size(1) % groups == 0) {
    // PyTorch's F.group_norm refuses a batch with a single value per group "channel".
    const int64_t vals = x.size(0) * (x.size(1) / groups) *
                         shape_numel(Shape(x.shape().begin() + 2, x.shape().end()));
    PUP_CHECK(vals != 1, name, "input shape: got ", shape_str(x.shape()), " with ", groups,
              " groups, expected more than 1 value per channel");
  }
  return group_norm_impl(x, groups, weight, bias, eps, name);
}

Tensor instance_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, double eps) {
  const char* name = "instance_norm";
  check_float(x, name);
  PUP_CHECK(x.dim() >= 2, name, "input shape: got ", shape_str(x.shape()), ", expected [N, C, *]");
  // As F.instance_norm with input statistics: one spatial element has no variance to use.
  const int64_t S = shape_numel(Shape(x.shape().begin() + 2, x.shape().end()));
  PUP_CHECK(S != 1, name, "input shape: got ", shape_str(x.shape()),
            ", expected more than 1 spatial element");
  return group_norm_impl(x, x.size(1), weight, bias, eps, name);
}

Tensor embedding(const Tensor& weight, const Tensor& indices) {
  const char* name = "embedding";
  check_float(weight, name);
  PUP_CHECK(weight.dim() == 2, name, "weight shape: got ", shape_str(weight.shape()),
            ", expected [V, D]");
  PUP_CHECK(indices.defined(), name, "undefined indices");
  PUP_CHECK(indices.dtype() == DType::I64 || indices.dtype() == DType::I32, name,
            "indices dtype: got ", dtype_name(indices.dtype()), ", expected i64 or i32");
  const int64_t V = weight.size(0), D = weight.size(1);
  Tensor idx = plain(indices.to(DType::I64));
  const int64_t* pi = idx.data<int64_t>();
  const int64_t K = idx.numel();
  for (int64_t k = 0; k < K; ++k)
    PUP_CHECK(pi[k] >= 0 && pi[k] < V, name, "index out of range: got ", pi[k], " at position ", k,
              ", expected in [0, ", V, ") for a table of V = ", V, " rows");
  Shape os = indices.shape();
  os.push_back(D);
  Tensor wc = plain(weight);
  Tensor out = empty(os, weight.dtype());
  dispatch_float(weight.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    const T* pw = wc.data<T>();
    T* po = out.data<T>();
    for_rows(K, D, [&](int64_t k) { std::copy_n(pw + pi[k] * D, D, po + k * D); });
  });
  if (needs_grad({weight})) {
    attach(out, name, {weight}, [idx, V, D, K, name](const Tensor& g) {
      Tensor gc = plain(g);
      Tensor gw = zeros({V, D}, gc.dtype());
      dispatch_float(gc.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        const int64_t* pi = idx.data<int64_t>();
        const T* pg = gc.data<T>();
        T* pw = gw.data<T>();
        // Column blocks: repeated indices add in index order whatever the thread count.
        for_col_blocks(D, K, [&](int64_t c0, int64_t c1) {
          for (int64_t k = 0; k < K; ++k) {
            T* dst = pw + pi[k] * D;
            const T* src = pg + k * D;
            for (int64_t c = c0; c < c1; ++c) dst[c] += src[c];
          }
        });
      });
      return std::vector<Tensor>{gw};
    });
  }
  return out;
}

Tensor cross_entropy(const Tensor& logits, const Tensor& target, Reduction reduction,
                     int64_t ignore_index, double label_smoothing) {
  const char* name = "cross_entropy";
  check_float(logits, name);
  PUP_CHECK(target.defined(), name, "undefined target");
  PUP_CHECK(logits.dim() >= 1, name, "logits shape: got [], expected [C], [N, C] or [N, C, d...]");
  PUP_CHECK(label_smoothing >= 0 && label_smoothing <= 1, name, "label_smoothing: got ",
            label_smoothing, ", expected in [0, 1]");
  const int64_t cdim = logits.dim() == 1 ? 0 : 1;
  const Shape shape = logits.shape();
  const int64_t C = shape[cdim];
  Shape sample = shape;
  sample.erase(sample.begin() + cdim);
  const bool soft = is_floating(target.dtype());
  if (soft) {
    PUP_CHECK(target.dtype() == logits.dtype(), name, "soft target dtype: got ",
              dtype_name(target.dtype()), ", expected the logits' ", dtype_name(logits.dtype()));
    PUP_CHECK(target.shape() == shape, name, "soft target shape: got ", shape_str(target.shape()),
              ", expected the logits' ", shape_str(shape));
  } else {
    PUP_CHECK(target.dtype() == DType::I64, name, "class target dtype: got ",
              dtype_name(target.dtype()), ", expected i64 (or float probabilities)");
    PUP_CHECK(target.shape() == sample, name, "class target shape: got ", shape_str(target.shape()),
              ", expected ", shape_str(sample), " for logits ", shape_str(shape));
  }
  const int64_t rows = shape_numel(sample);
  Tensor xl = to_last(logits, cdim);
  Tensor tl = soft ? to_last(target, cdim) : plain(target);
  int64_t valid = rows;
  if (!soft) {
    const int64_t* pt = tl.data<int64_t>();
    valid = 0;
    for (int64_t r = 0; r < rows; ++r) {
      if (pt[r] == ignore_index) continue;
      PUP_CHECK(pt[r] >= 0 && pt[r] < C, name, "target out of range: got ", pt[r], " at sample ", r,
                ", expected in [0, ", C, ") or ignore_index ", ignore_index);
      ++valid;
    }
  }
  const double ls = label_smoothing, uni = ls / double(C);
  Tensor lse = empty({rows}, DType::F64);
  std::vector<double> loss(size_t(rows), 0.0);
  dispatch_float(logits.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    const T* px = xl.data<T>();
    double* pl = lse.data<double>();
    for_rows(rows, C, [&](int64_t r) {
      const T* xr = px + r * C;
      const double l = row_lse(xr, C);
      pl[r] = l;
      if (soft) {
        const T* tr = tl.data<T>() + r * C;
        double acc = 0;
        for (int64_t c = 0; c < C; ++c)
          acc += ((1 - ls) * double(tr[c]) + uni) * (l - double(xr[c]));
        loss[r] = acc;
      } else {
        const int64_t t = tl.data<int64_t>()[r];
        if (t == ignore_index) return;
        double v = (1 - ls) * (l - double(xr[t]));
        if (ls > 0) {
          double all = 0;
          for (int64_t c = 0; c < C; ++c) all += l - double(xr[c]);
          v += uni * all;
        }
        loss[r] = v;
      }
    });
  });
  const double denom = double(valid);
  Tensor out;
  if (reduction == Reduction::None) {
    out = from_vector(loss, sample, logits.dtype());
  } else {
    double tot = 0;
    for (double v : loss) tot += v;
    out = scalar(reduction == Reduction::Mean ? tot / denom : tot, logits.dtype());
  }
  if (needs_grad({logits, target})) {
    const bool need_x = logits.requires_grad(), need_t = soft && target.requires_grad();
    attach(out, name, {logits, target},
           [xl, tl, lse, reduction, denom, soft, ls, uni, C, rows, shape, cdim, ignore_index,
            need_x, need_t, name](const Tensor& g) {
             Tensor gc = plain(g);
             const double scale = reduction == Reduction::Mean ? 1.0 / denom : 1.0;
             Tensor gx = need_x ? empty(xl.shape(), xl.dtype()) : Tensor();
             Tensor gt = need_t ? empty(xl.shape(), xl.dtype()) : Tensor();
             dispatch_float(xl.dtype(), name, [&](auto tag) {
               using T = decltype(tag);
               const T* px = xl.data<T>();
               const T* pg = gc.data<T>();
               const double* pl = lse.data<double>();
               T* pgx = need_x ? gx.data<T>() : nullptr;
               T* pgt = need_t ? gt.data<T>() : nullptr;
               for_rows(rows, C, [&](int64_t r) {
                 const T* xr = px + r * C;
                 const double l = pl[r];
                 if (soft) {
                   const T* tr = tl.data<T>() + r * C;
                   const double gr = double(pg[reduction == Reduction::None ? r : 0]) * scale;
                   // d/dx_c of sum_k t_k (lse - x_k) = p_c sum(t) - t_c (t need not sum to 1).
                   double st = 0;
                   for (int64_t c = 0; c < C; ++c) st += (1 - ls) * double(tr[c]) + uni;
                   for (int64_t c = 0; c < C; ++c) {
                     const double tp = (1 - ls) * double(tr[c]) + uni;
                     if (pgx) pgx[r * C + c] = T(gr * (std::exp(double(xr[c]) - l) * st - tp));
                     if (pgt) pgt[r * C + c] = T(gr * (1 - ls) * (l - double(xr[c])));
                   }
                   return;
                 }
                 T* gxr = pgx + r * C;
                 const int64_t t = tl.data<int64_t>()[r];
                 if (t == ignore_index) {
                   std::fill_n(gxr, C, T(0));
                   return;
                 }
                 const double gr = double(pg[reduction == Reduction::None ? r : 0]) * scale;
                 for (int64_t c = 0; c < C; ++c)
                   gxr[c] = T(gr * (std::exp(double(xr[c]) - l) - uni - (c == t ? 1 - ls : 0.0)));
               });
             });
             return std::vector<Tensor>{need_x ? from_last(gx, shape, cdim) : Tensor(),
                                        need_t ? from_last(gt, shape, cdim) : Tensor()};
           });
  }
  return out;
}

Tensor binary_cross_entropy(const Tensor& p, const Tensor& target, Reduction reduction) {
  const char* name = "binary_cross_entropy";
  check_float(p, name);
  PUP_CHECK(target.defined(), name, "undefined target");
  check_same_dtype(p, target, name);
  PUP_CHECK(target.shape() == p.shape(), name, "target shape: got ", shape_str(target.shape()),
            ", expected the input's ", shape_str(p.shape()));
  Tensor pc = plain(p), tc = plain(target);
  const int64_t n = pc.numel();
  Tensor per = dispatch_float(p.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    const T* pp = pc.data<T>();
    for (int64_t i = 0; i < n; ++i)
      PUP_CHECK(pp[i] >= 0 && pp[i] <= 1, name, "input value out of [0, 1]: got ", pp[i],
                " at element ", i, ", expected a probability");
    return map_binary<T, T, T>(pc, tc, p.dtype(), name, [](T x, T t) -> T {
      const double lp = std::max(std::log(double(x)), -100.0);
      const double lq = std::max(std::log1p(-double(x)), -100.0);
      return T((double(t) - 1) * lq - double(t) * lp);
    });
  });
  Tensor out = per;
  if (reduction != Reduction::None) {
    double tot = dispatch_float(p.dtype(), name, [&](auto tag) {
      using T = decltype(tag);
      const T* pl = per.data<T>();
      double s = 0;
      for (int64_t i = 0; i < n; ++i) s += double(pl[i]);
      return s;
    });
    out = scalar(reduction == Reduction::Mean ? tot / double(n) : tot, p.dtype());
  }
  if (needs_grad({p, target})) {
    const bool need_p = p.requires_grad(), need_t = target.requires_grad();
    const double scale = reduction == Reduction::Mean ? 1.0 / double(n) : 1.0;
    attach(out, name, {p, target}, [pc, tc, scale, need_p, need_t, name](const Tensor& g) {
      Tensor gp, gt;
      dispatch_float(pc.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        // g is per element (None) or a 0-d scalar that broadcasts.
        if (need_p)
          gp = map_ternary<T, T, T, T>(g, pc, tc, pc.dtype(), name, [scale](T gv, T x, T t) -> T {
            const double xd = double(x);
            return T(double(gv) * scale * (xd - double(t)) / std::max((1 - xd) * xd, 1e-12));
          });
        if (need_t)
          gt = map_ternary<T, T, T, T>(g, pc, tc, pc.dtype(), name, [scale](T gv, T x, T) -> T {
            const double xd = double(x);
            return T(double(gv) * scale * (std::log1p(-xd) - std::log(xd)));
          });
      });
      return std::vector<Tensor>{gp, gt};
    });
  }
  return out;
}

Tensor charbonnier(const Tensor& x, double eps) {
  const char* name = "charbonnier";
  check_float(x, name);
  PUP_CHECK(eps >= 0, name, "eps: got ", eps, ", expected >= 0");
  Tensor out = dispatch_float(x.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    return map_unary<T, T>(x, x.dtype(),
                           [eps](T v) -> T { return T(std::sqrt(double(v) * v + eps)); });
  });
  if (needs_grad({x})) {
    Tensor xd = x.detach(), y = out.detach();
    attach(out, name, {x}, [xd, y, name](const Tensor& g) {
      Tensor gx = dispatch_float(xd.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        return map_ternary<T, T, T, T>(g, xd, y, xd.dtype(), name,
                                       [](T gv, T v, T yv) -> T { return gv * v / yv; });
      });
      return std::vector<Tensor>{gx};
    });
  }
  return out;
}

Tensor charbonnier_norm(const Tensor& x, int64_t dim, double eps, bool keepdim) {
  const char* name = "charbonnier_norm";
  check_float(x, name);
  PUP_CHECK(eps >= 0, name, "eps: got ", eps, ", expected >= 0");
  dim = wrap_dim(dim, x.dim(), name);
  const Shape shape = x.shape();
  const int64_t n = x.dim() ? shape[dim] : 1;
  Shape os = shape;
  if (x.dim()) {
    if (keepdim)
      os[dim] = 1;
    else
      os.erase(os.begin() + dim);
  }
  const int64_t rows = shape_numel(os);
  Tensor xl = to_last(x, dim);
  Tensor out = empty(os, x.dtype());
  dispatch_float(x.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    const T* px = xl.data<T>();
    T* py = out.data<T>();
    for_rows(rows, n, [&](int64_t r) {
      double s = 0;
      for (int64_t i = 0; i < n; ++i) s += double(px[r * n + i]) * double(px[r * n + i]);
      py[r] = T(std::sqrt(s + eps));
    });
  });
  if (needs_grad({x})) {
    Tensor y = out.detach();
    attach(out, name, {x}, [xl, y, shape, dim, n, rows, name](const Tensor& g) {
      Tensor gc = plain(g);
      Tensor gx = empty(xl.shape(), xl.dtype());
      dispatch_float(xl.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        const T* px = xl.data<T>();
        const T* py = y.data<T>();
        const T* pg = gc.data<T>();
        T* pgx = gx.data<T>();
        for_rows(rows, n, [&](int64_t r) {
          const double k = double(pg[r]) / double(py[r]);
          for (int64_t i = 0; i < n; ++i) pgx[r * n + i] = T(k * double(px[r * n + i]));
        });
      });
      return std::vector<Tensor>{from_last(gx, shape, dim)};
    });
  }
  return out;
}

}  // namespace pup
