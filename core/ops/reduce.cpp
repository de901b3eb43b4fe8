#include "core/ops/reduce.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/ops/elementwise.h"
#include "core/ops/view.h"

namespace pup {

namespace {

// x laid out as [outer, inner] rows with the reduced axes last and contiguous.
struct Rows {
  Tensor data;     // contiguous, numel = outer * inner
  int64_t outer = 1, inner = 1;
  Shape out_shape;   // without reduced axes
  Shape keep_shape;  // reduced axes as size 1
};

Rows plan(const Tensor& x, const Axes& axes_in, const char* where) {
  int64_t nd = x.dim();
  std::vector<bool> red(size_t(std::max<int64_t>(nd, 0)), axes_in.empty());
  for (int64_t a : axes_in) {
    int64_t d = wrap_dim(a, nd, where);
    if (nd > 0) red[size_t(d)] = true;
  }
  Rows r;
  std::vector<int64_t> order;
  for (int64_t d = 0; d < nd; ++d)
    if (!red[d]) {
      order.push_back(d);
      r.outer *= x.shape()[d];
      r.out_shape.push_back(x.shape()[d]);
      r.keep_shape.push_back(x.shape()[d]);
    } else {
      r.keep_shape.push_back(1);
    }
  for (int64_t d = 0; d < nd; ++d)
    if (red[d]) {
      order.push_back(d);
      r.inner *= x.shape()[d];
    }
  NoGrad ng;
  r.data = permute(x, order).contiguous();
  return r;
}

Tensor shaped(const Tensor& flat, const Rows& r, bool keepdim) {
  return reshape(flat, keepdim ? r.keep_shape : r.out_shape);
}

// g of the reduced shape, broadcast back to x's shape.
Tensor expand_back(const Tensor& g, const Shape& keep_shape, const Shape& in_shape) {
  return expand(reshape(g, keep_shape), in_shape);
}

template <class F>
Tensor reduce_rows(const Rows& r, DType out_t, const char* where, F f) {
  return dispatch_arith(r.data.dtype(), where, [&](auto tag) {
    using T = decltype(tag);
    Tensor out = empty({r.outer}, out_t);
    const T* p = r.data.data<T>();
    if (out_t == r.data.dtype()) {
      T* o = out.data<T>();
#pragma omp parallel for schedule(static) if (r.outer * r.inner > (1 << 15))
      for (int64_t i = 0; i < r.outer; ++i) o[i] = T(f(p + i * r.inner, r.inner));
    } else {
      int64_t* o = out.data<int64_t>();
#pragma omp parallel for schedule(static) if (r.outer * r.inner > (1 << 15))
      for (int64_t i = 0; i < r.outer; ++i) o[i] = int64_t(f(p + i * r.inner, r.inner));
    }
    return out;
  });
}

template <class T>
double sum_row(const T* p, int64_t n) {
  double s = 0;
  for (int64_t i = 0; i < n; ++i) s += double(p[i]);
  return s;
}

}  // namespace

Tensor sum(const Tensor& x, const Axes& axes, bool keepdim) {
  Rows r = plan(x, axes, "sum");
  Tensor out = reduce_rows(r, x.dtype(), "sum", [](auto p, int64_t n) { return sum_row(p, n); });
  out = shaped(out, r, keepdim);
  if (needs_grad({x})) {
    Shape ks = r.keep_shape, in = x.shape();
    attach(out, "sum", {x}, [ks, in](const Tensor& g) {
      return std::vector<Tensor>{expand_back(g, ks, in)};
    });
  }
  return out;
}

Tensor mean(const Tensor& x, const Axes& axes, bool keepdim) {
  Rows r = plan(x, axes, "mean");
  PUP_CHECK(is_compute_float(x.dtype()), "mean", "dtype: got ", dtype_name(x.dtype()),
            ", expected f32 or f64");
  int64_t n = r.inner;
  Tensor out = reduce_rows(r, x.dtype(), "mean",
                                   [n](auto p, int64_t k) { return sum_row(p, k) / double(n); });
  out = shaped(out, r, keepdim);
  if (needs_grad({x})) {
    Shape ks = r.keep_shape, in = x.shape();
    attach(out, "mean", {x}, [ks, in, n](const Tensor& g) {
      return std::vector<Tensor>{expand_back(div(g, double(n)), ks, in)};
    });
  }
  return out;
}

Tensor var(const Tensor& x, const Axes& axes, int64_t correction, bool keepdim) {
  Rows r = plan(x, axes, "var");
  PUP_CHECK(is_compute_float(x.dtype()), "var", "dtype: got ", dtype_name(x.dtype()),
            ", expected f32 or f64");
  int64_t n = r.inner;
  double denom = double(std::max<int64_t>(n - correction, 0));
  Tensor out = reduce_rows(r, x.dtype(), "var", [denom](auto p, int64_t k) {
    double m = sum_row(p, k) / double(k), s = 0;
    for (int64_t i = 0; i < k; ++i) s += (double(p[i]) - m) * (double(p[i]) - m);
    return s / denom;  // 0/0 gives NaN like PyTorch
  });
  out = shaped(out, r, keepdim);
  if (needs_grad({x})) {
    Shape ks = r.keep_shape, in = x.shape();
    Axes ax = axes;
    attach(out, "var", {x}, [x, ks, in, ax, denom](const Tensor& g) {
      Tensor m = mean(x, ax, true);
      return std::vector<Tensor>{mul(expand_back(g, ks, in), mul(sub(x, m), 2.0 / denom))};
    });
  }
  return out;
}

namespace {

// Extreme over rows: returns value and index of the first extreme (NaN wins, as in PyTorch).
template <class T>
std::pair<T, int64_t> extreme(const T* p, int64_t n, bool is_max) {
  T best = p[0];
  int64_t bi = 0;
  for (int64_t i = 1; i < n; ++i) {
    if constexpr (std::is_floating_point_v<T>)
      if (std::isnan(best)) break;
    T v = p[i];
    bool better = is_max ? v > best : v < best;
    if constexpr (std::is_floating_point_v<T>) better = better || std::isnan(v);
    if (better) {
      best = v;
      bi = i;
    }
  }
  return {best, bi};
}

std::pair<Tensor, Tensor> extreme_dim(const Tensor& x, int64_t dim, bool keepdim, bool is_max) {
  const char* where = is_max ? "max" : "min";
  dim = wrap_dim(dim, x.dim(), where);
  Rows r = plan(x, x.dim() ? Axes{dim} : Axes{}, where);
  PUP_CHECK(r.inner > 0, where, "reduction over an empty axis of ", shape_str(x.shape()));
  Tensor idx = reduce_rows(r, DType::I64, where, [is_max](auto p, int64_t n) {
    return double(extreme(p, n, is_max).second);
  });
  Tensor val = reduce_rows(r, x.dtype(), where, [is_max](auto p, int64_t n) {
    return double(extreme(p, n, is_max).first);
  });
  val = shaped(val, r, keepdim);
  idx = shaped(idx, r, keepdim);
  if (needs_grad({x})) {
    Shape in = x.shape(), ks = r.keep_shape;
    Tensor idx_keep = reshape(idx, ks);
    attach(val, where, {x}, [in, ks, idx_keep, dim](const Tensor& g) {
      // One-hot along `dim` at the selected index.
      Shape pos_shape(in.size(), 1);
      pos_shape[dim] = in[dim];
      Tensor pos = reshape(arange(in[dim], DType::I64), pos_shape);
      Tensor hit = eq(pos, idx_keep);
      Tensor gz = zeros({}, g.dtype());
      return std::vector<Tensor>{pup::where(hit, expand(reshape(g, ks), in), gz)};
    });
  }
  return {val, idx};
}

Tensor extreme_all(const Tensor& x, const Axes& axes, bool keepdim, bool is_max) {
  const char* where = is_max ? "amax" : "amin";
  Rows r = plan(x, axes, where);
  PUP_CHECK(r.inner > 0, where, "reduction over an empty axis of ", shape_str(x.shape()));
  Tensor out = reduce_rows(r, x.dtype(), where, [is_max](auto p, int64_t n) {
    return double(extreme(p, n, is_max).first);
  });
  out = shaped(out, r, keepdim);
  if (needs_grad({x})) {
    Shape ks = r.keep_shape, in = x.shape();
    Tensor val = reshape(out.detach(), ks);
    attach(out, where, {x}, [x, ks, in, val](const Tensor& g) {
      // PyTorch amax: the gradient is shared evenly among tied maxima.
      Tensor hit = eq(x, val);
      Tensor w = pup::where(hit, ones({}, x.dtype()), zeros({}, x.dtype()));
      Axes all;
      for (int64_t d = 0; d < int64_t(in.size()); ++d)
        if (ks[d] == 1 && in[d] != 1) all.push_back(d);
      Tensor c = all.empty() ? w : sum(w, all, true);
      return std::vector<Tensor>{div(mul(expand_back(g, ks, in), w), c)};
    });
  }
  return out;
}

}  // namespace

std::pair<Tensor, Tensor> max(const Tensor& x, int64_t dim, bool keepdim) {
  return extreme_dim(x, dim, keepdim, true);
}
std::pair<Tensor, Tensor> min(const Tensor& x, int64_t dim, bool keepdim) {
  return extreme_dim(x, dim, keepdim, false);
}
Tensor amax(const Tensor& x, const Axes& axes, bool keepdim) { return extreme_all(x, axes, keepdim, true); }
Tensor amin(const Tensor& x, const Axes& axes, bool keepdim) { return extreme_all(x, axes, keepdim, false); }
Tensor argmax(const Tensor& x, int64_t dim, bool keepdim) {
  NoGrad ng;
  return max(x, dim, keepdim).second;
}
Tensor argmin(const Tensor& x, int64_t dim, bool keepdim) {
  NoGrad ng;
  return min(x, dim, keepdim).second;
}

Tensor norm(const Tensor& x, double p, const Axes& axes, bool keepdim) {
  PUP_CHECK(p > 0, "norm", "order: got ", p, ", expected > 0");
  if (p == 2) return sqrt(sum(square(x), axes, keepdim));
  if (p == 1) return sum(abs(x), axes, keepdim);
  return pow(sum(pow(abs(x), p), axes, keepdim), 1.0 / p);
}

Tensor logsumexp(const Tensor& x, int64_t dim, bool keepdim) {
  dim = wrap_dim(dim, x.dim(), "logsumexp");
  Rows r = plan(x, {dim}, "logsumexp");
  PUP_CHECK(is_compute_float(x.dtype()), "logsumexp", "dtype: got ", dtype_name(x.dtype()),
            ", expected f32 or f64");
  Tensor out = reduce_rows(r, x.dtype(), "logsumexp", [](auto p, int64_t n) {
    double m = -std::numeric_limits<double>::infinity();
    for (int64_t i = 0; i < n; ++i) m = std::max(m, double(p[i]));
    if (!std::isfinite(m)) return m;
    double s = 0;
    for (int64_t i = 0; i < n; ++i) s += std::exp(double(p[i]) - m);
    return m + std::log(s);
  });
  out = shaped(out, r, keepdim);
  if (needs_grad({x})) {
    Shape ks = r.keep_shape, in = x.shape();
    Tensor lse = reshape(out.detach(), ks);
    attach(out, "logsumexp", {x}, [x, ks, in, lse](const Tensor& g) {
      return std::vector<Tensor>{mul(expand_back(g, ks, in), exp(sub(x, lse)))};
    });
  }
  return out;
}

}  // namespace pup
