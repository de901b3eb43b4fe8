#include "core/ops/index.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/ops/elementwise.h"
#include "core/ops/map.h"
#include "core/ops/view.h"
#include "core/strided.h"

namespace pup {

namespace {

constexpr int64_t kParallelWork = 1 << 15;
// Column block for kernels that walk a whole axis per output column: parallel over blocks keeps
// each output element's sum in one thread and in index order, so results ignore the thread count.
constexpr int64_t kBlock = 256;

// A contiguous tensor read as [outer, n, inner] around axis `dim`.
struct Around {
  int64_t outer = 1, n = 1, inner = 1;
};
Around around(const Shape& s, int64_t dim) {
  Around a;
  for (int64_t d = 0; d < int64_t(s.size()); ++d) {
    if (d < dim) a.outer *= s[d];
    else if (d == dim) a.n = s[d];
    else a.inner *= s[d];
  }
  return a;
}

Tensor as_index(const Tensor& idx, const char* where, bool allow_i32) {
  PUP_CHECK(idx.defined(), where, "index: got an undefined tensor");
  bool ok = idx.dtype() == DType::I64 || (allow_i32 && idx.dtype() == DType::I32);
  PUP_CHECK(ok, where, "index dtype: got ", dtype_name(idx.dtype()),
            allow_i32 ? ", expected i64 or i32" : ", expected i64");
  return idx.dtype() == DType::I64 ? idx : idx.to(DType::I64);
}

// Runs before any kernel, so no worker thread ever has to throw.
void check_range(const Tensor& idx, int64_t n, int64_t axis, const char* where) {
  Tensor c = idx.contiguous();
  const int64_t* p = c.data<int64_t>();
  for (int64_t i = 0; i < c.numel(); ++i)
    PUP_CHECK(p[i] >= 0 && p[i] < n, where, "index: got ", p[i], ", expected in [0, ", n,
              ") for axis ", axis, " of size ", n);
}

void check_rank(const Tensor& x, const char* what, const char* where) {
  PUP_CHECK(x.defined(), where, what, ": got an undefined tensor");
  PUP_CHECK(x.dim() > 0, where, what, " rank: got a 0-d tensor, expected at least 1-D");
}

// A fresh contiguous copy with no graph: the output buffer of the out-of-place scatters.
Tensor copy_of(const Tensor& x) {
  Tensor out = empty(x.shape(), x.dtype());
  copy_into(out, x);
  return out;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Combining and splitting.

Tensor concat(const std::vector<Tensor>& xs, int64_t dim) {
  const char* where = "concat";
  PUP_CHECK(!xs.empty(), where, "inputs: got an empty list, expected at least one tensor");
  for (size_t i = 0; i < xs.size(); ++i)
    PUP_CHECK(xs[i].defined(), where, "input ", i, ": got an undefined tensor");
  auto legacy = [](const Tensor& t) { return t.dim() == 1 && t.numel() == 0; };
  size_t ref = 0;
  while (ref < xs.size() && legacy(xs[ref])) ++ref;
  if (ref == xs.size()) ref = 0;  // all are [0]: the result is [0]
  const Tensor& r = xs[ref];
  PUP_CHECK(r.dim() > 0, where, "rank of input ", ref, ": got a 0-d tensor, expected at least 1-D");
  dim = wrap_dim(dim, r.dim(), where);

  Shape out_shape = r.shape();
  out_shape[dim] = 0;
  std::vector<int64_t> starts(xs.size(), -1);
  for (size_t i = 0; i < xs.size(); ++i) {
    const Tensor& x = xs[i];
    PUP_CHECK(x.dtype() == r.dtype(), where, "dtype of input ", i, ": got ", dtype_name(x.dtype()),
              ", expected ", dtype_name(r.dtype()), " (no implicit promotion)");
    if (i != ref && legacy(x)) continue;
    PUP_CHECK(x.dim() == r.dim(), where, "rank of input ", i, ": got ", x.dim(), ", expected ", r.dim());
    for (int64_t d = 0; d < r.dim(); ++d)
      PUP_CHECK(d == dim || x.shape()[d] == r.shape()[d], where, "shape of input ", i, ": got ",
                shape_str(x.shape()), ", expected ", shape_str(r.shape()), " except along axis ", dim);
    starts[i] = out_shape[dim];
    out_shape[dim] += x.shape()[dim];
  }

  Tensor out = empty(out_shape, r.dtype());
  std::vector<Shape> shapes(xs.size());
  for (size_t i = 0; i < xs.size(); ++i) {
    shapes[i] = xs[i].shape();
    if (starts[i] >= 0 && xs[i].numel() > 0)
      copy_into(narrow(out, dim, starts[i], xs[i].shape()[dim]), xs[i]);
  }
  if (needs_grad(xs)) {
    attach(out, where, xs, [starts, shapes, dim](const Tensor& g) {
      std::vector<Tensor> gs(starts.size());
      for (size_t i = 0; i < starts.size(); ++i)
        gs[i] = starts[i] >= 0 ? narrow(g, dim, starts[i], shapes[i][dim]) : zeros(shapes[i], g.dtype());
      return gs;
    });
  }
  return out;
}

Tensor stack(const std::vector<Tensor>& xs, int64_t dim) {
  const char* where = "stack";
  PUP_CHECK(!xs.empty(), where, "inputs: got an empty list, expected at least one tensor");
  for (size_t i = 0; i < xs.size(); ++i) {
    PUP_CHECK(xs[i].defined(), where, "input ", i, ": got an undefined tensor");
    PUP_CHECK(xs[i].shape() == xs[0].shape(), where, "shape of input ", i, ": got ",
              shape_str(xs[i].shape()), ", expected ", shape_str(xs[0].shape()));
  }
  dim = wrap_dim(dim, xs[0].dim() + 1, where);
  std::vector<Tensor> us;
  us.reserve(xs.size());
  for (const Tensor& x : xs) us.push_back(unsqueeze(x, dim));
  return concat(us, dim);
}

std::vector<Tensor> split(const Tensor& x, int64_t split_size, int64_t dim) {
  const char* where = "split";
  check_rank(x, "input", where);
  dim = wrap_dim(dim, x.dim(), where);
  int64_t n = x.shape()[dim];
  PUP_CHECK(split_size > 0 || (split_size == 0 && n == 0), where, "split_size: got ", split_size,
            ", expected > 0");
  if (n == 0) return {narrow(x, dim, 0, 0)};
  std::vector<Tensor> r;
  for (int64_t s = 0; s < n; s += split_size) r.push_back(narrow(x, dim, s, std::min(split_size, n - s)));
  return r;
}

std::vector<Tensor> split(const Tensor& x, const std::vector<int64_t>& sizes, int64_t dim) {
  const char* where = "split";
  check_rank(x, "input", where);
  dim = wrap_dim(dim, x.dim(), where);
  int64_t total = 0;
  for (int64_t s : sizes) {
    PUP_CHECK(s >= 0, where, "split size: got ", s, ", expected >= 0");
    total += s;
  }
  PUP_CHECK(total == x.shape()[dim], where, "sum of split sizes: got ", total, ", expected ",
            x.shape()[dim], " (size of axis ", dim, ")");
  std::vector<Tensor> r;
  int64_t start = 0;
  for (int64_t s : sizes) {
    r.push_back(narrow(x, dim, start, s));
    start += s;
  }
  return r;
}

std::vector<Tensor> chunk(const Tensor& x, int64_t chunks, int64_t dim) {
  const char* where = "chunk";
  check_rank(x, "input", where);
  PUP_CHECK(chunks > 0, where, "chunks: got ", chunks, ", expected > 0");
  dim = wrap_dim(dim, x.dim(), where);
  int64_t n = x.shape()[dim];
  if (n == 0) return split(x, std::vector<int64_t>(size_t(chunks), 0), dim);
  return split(x, (n + chunks - 1) / chunks, dim);
}

std::vector<Tensor> unbind(const Tensor& x, int64_t dim) {
  check_rank(x, "input", "unbind");
  dim = wrap_dim(dim, x.dim(), "unbind");
  std::vector<Tensor> r;
  for (int64_t i = 0; i < x.shape()[dim]; ++i) r.push_back(select(x, dim, i));
  return r;
}

// ---------------------------------------------------------------------------------------------
// Padding.

namespace {

Tensor pad_constant(const Tensor& x, const std::vector<int64_t>& pads, const Shape& out_shape,
                    double value) {
  Tensor out = full(out_shape, value, x.dtype());
  Tensor src = x.detach(), dst = out;
  bool overlap = x.numel() > 0;
  for (size_t j = 0; j < pads.size() / 2 && overlap; ++j) {
    int64_t d = x.dim() - 1 - int64_t(j), l = pads[2 * j], r = pads[2 * j + 1];
    int64_t s0 = std::max<int64_t>(0, -l), s1 = x.shape()[d] - std::max<int64_t>(0, -r);
    if (s1 <= s0) {
      overlap = false;
      break;
    }
    int64_t d0 = std::max<int64_t>(0, l);
    src = slice(src, d, s0, s1);
    dst = slice(dst, d, d0, d0 + (s1 - s0));
  }
  if (overlap) copy_into(dst, src);
  if (needs_grad({x})) {
    // Padding's adjoint is the opposite padding: crop what was added, zero-fill what was cropped.
    std::vector<int64_t> back(pads.size());
    for (size_t i = 0; i < pads.size(); ++i) back[i] = -pads[i];
    attach(out, "pad", {x}, [back](const Tensor& g) {
      return std::vector<Tensor>{pad(g, back, PadMode::Constant, 0.0)};
    });
  }
  return out;
}

const char* mode_name(PadMode m) {
  switch (m) {
    case PadMode::Constant: return "constant";
    case PadMode::Reflect: return "reflect";
    case PadMode::Replicate: return "replicate";
    case PadMode::Circular: return "circular";
  }
  return "?";
}

}  // namespace

Tensor pad(const Tensor& x, const std::vector<int64_t>& pads, PadMode mode, double value) {
  const char* where = "pad";
  PUP_CHECK(x.defined(), where, "input: got an undefined tensor");
  PUP_CHECK(pads.size() % 2 == 0, where, "pads length: got ", pads.size(), ", expected an even number");
  PUP_CHECK(int64_t(pads.size()) <= 2 * x.dim(), where, "pads length: got ", pads.size(),
            ", expected at most ", 2 * x.dim(), " for input ", shape_str(x.shape()));
  Shape out_shape = x.shape();
  for (size_t j = 0; j < pads.size() / 2; ++j) {
    int64_t d = x.dim() - 1 - int64_t(j), l = pads[2 * j], r = pads[2 * j + 1];
    int64_t n = x.shape()[d];
    out_shape[d] = n + l + r;
    PUP_CHECK(out_shape[d] >= 0, where, "padded size of axis ", d, ": got ", out_shape[d], " (size ", n,
              ", pads ", l, " and ", r, "), expected >= 0");
  }
  if (mode == PadMode::Constant) return pad_constant(x, pads, out_shape, value);

  // The other modes read each output position from one source position per axis, so they are
  // index_select chains and inherit its gradient.
  Tensor y = x;
  for (size_t j = 0; j < pads.size() / 2; ++j) {
    int64_t d = x.dim() - 1 - int64_t(j), l = pads[2 * j], r = pads[2 * j + 1];
    if (l == 0 && r == 0) continue;
    int64_t n = x.shape()[d];
    bool ok = mode == PadMode::Reflect ? (l < n && r < n) : mode == PadMode::Circular ? (n > 0 && l <= n && r <= n) : n > 0;
    PUP_CHECK(ok, where, mode_name(mode), " pads of axis ", d, ": got ", l, " and ", r, " for size ", n,
              mode == PadMode::Reflect ? ", expected each < size"
              : mode == PadMode::Circular ? ", expected each <= size"
                                          : ", expected a non-empty axis");
    std::vector<int64_t> src(static_cast<size_t>(out_shape[d]));
    for (int64_t i = 0; i < out_shape[d]; ++i) {
      int64_t s = i - l;
      if (mode == PadMode::Replicate) s = std::clamp<int64_t>(s, 0, n - 1);
      else if (mode == PadMode::Reflect) s = s < 0 ? -s : (s >= n ? 2 * (n - 1) - s : s);
      else s = ((s % n) + n) % n;
      src[size_t(i)] = s;
    }
    y = index_select(y, d, from_vector(src, {out_shape[d]}, DType::I64));
  }
  return y.impl() == x.impl() ? y.clone() : y;  // always a new tensor, as the constant mode
}

Tensor pad(const Tensor& x, const std::vector<int64_t>& pads, double value) {
  return pad(x, pads, PadMode::Constant, value);
}

// ---------------------------------------------------------------------------------------------
// Gather and scatter.

Tensor gather(const Tensor& x, int64_t dim, const Tensor& index_in) {
  const char* where = "gather";
  check_rank(x, "input", where);
  dim = wrap_dim(dim, x.dim(), where);
  Tensor index = as_index(index_in, where, false);
  PUP_CHECK(index.dim() == x.dim(), where, "index rank: got ", index.dim(), ", expected ", x.dim());
  for (int64_t d = 0; d < x.dim(); ++d)
    PUP_CHECK(d == dim || index.shape()[d] <= x.shape()[d], where, "index shape: got ",
              shape_str(index.shape()), ", expected at most ", shape_str(x.shape()), " off axis ", dim);
  check_range(index, x.shape()[dim], dim, where);

  Tensor out = empty(index.shape(), x.dtype());
  if (out.numel() > 0) {
    // x walks with the index's coordinates except along `dim`, where the index value decides.
    Shape xs = x.strides();
    const int64_t sd = xs[dim];
    xs[dim] = 0;
    dispatch_bytes(x.dtype(), [&](auto tag) {
      using T = decltype(tag);
      T* po = static_cast<T*>(out.raw_data());
      const T* px = static_cast<const T*>(x.raw_data());
      const int64_t* pi = index.data<int64_t>();
      for_each_row<3>(index.shape(), {out.strides(), index.strides(), xs},
                      [&](int64_t n, std::array<int64_t, 3> off, std::array<int64_t, 3> in) {
                        for (int64_t i = 0; i < n; ++i)
                          po[off[0] + i * in[0]] = px[off[2] + i * in[2] + pi[off[1] + i * in[1]] * sd];
                      });
    });
  }
  if (needs_grad({x})) {
    Shape in_shape = x.shape();
    attach(out, where, {x}, [in_shape, dim, index](const Tensor& g) {
      return std::vector<Tensor>{scatter_add(zeros(in_shape, g.dtype()), dim, index, g)};
    });
  }
  return out;
}

Tensor scatter_add(const Tensor& base, int64_t dim, const Tensor& index_in, const Tensor& src) {
  const char* where = "scatter_add";
  check_rank(base, "base", where);
  PUP_CHECK(src.defined(), where, "src: got an undefined tensor");
  check_same_dtype(base, src, where);
  dim = wrap_dim(dim, base.dim(), where);
  Tensor index = as_index(index_in, where, false);
  PUP_CHECK(index.dim() == base.dim() && src.dim() == base.dim(), where, "ranks: got index ",
            index.dim(), " and src ", src.dim(), ", expected ", base.dim(), " like base");
  for (int64_t d = 0; d < base.dim(); ++d) {
    PUP_CHECK(index.shape()[d] <= src.shape()[d] && (d == dim || index.shape()[d] <= base.shape()[d]),
              where, "index shape: got ", shape_str(index.shape()), ", expected at most src ",
              shape_str(src.shape()), " and at most base ", shape_str(base.shape()), " off axis ", dim);
  }
  check_range(index, base.shape()[dim], dim, where);

  Tensor out = copy_of(base);
  if (index.numel() > 0) {
    Shape os = out.strides();
    const int64_t sd = os[dim];
    os[dim] = 0;
    dispatch_arith(base.dtype(), where, [&](auto tag) {
      using T = decltype(tag);
      T* po = out.data<T>();
      const T* ps = src.data<T>();
      const int64_t* pi = index.data<int64_t>();
      // Serial: several index elements may hit one output, and a fixed order keeps sums exact
      // across runs.
      StridedRows<3> p(index.shape(), {index.strides(), src.strides(), os});
      auto in = p.inner();
      for (int64_t r = 0; r < p.rows; ++r) {
        auto off = p.row_offsets(r);
        for (int64_t i = 0; i < p.row_len; ++i)
          po[off[2] + i * in[2] + pi[off[0] + i * in[0]] * sd] += ps[off[1] + i * in[1]];
      }
    });
  }
  if (needs_grad({base, src})) {
    Shape src_shape = src.shape();
    bool gs = src.requires_grad();
    attach(out, where, {base, src}, [dim, index, src_shape, gs](const Tensor& g) {
      Tensor g_src;
      if (gs) {
        g_src = gather(g, dim, index);
        if (g_src.shape() != src_shape) {  // src elements outside the index get no gradient
          Tensor full_g = zeros(src_shape, g.dtype());
          Tensor region = full_g;
          for (int64_t d = 0; d < int64_t(src_shape.size()); ++d)
            region = narrow(region, d, 0, index.shape()[d]);
          copy_into(region, g_src);
          g_src = full_g;
        }
      }
      return std::vector<Tensor>{g, g_src};
    });
  }
  return out;
}

Tensor index_select(const Tensor& x, int64_t dim, const Tensor& index_in) {
  const char* where = "index_select";
  check_rank(x, "input", where);
  dim = wrap_dim(dim, x.dim(), where);
  Tensor index = as_index(index_in, where, true).contiguous();
  PUP_CHECK(index.dim() <= 1, where, "index rank: got ", index.dim(), ", expected 1");
  Around a = around(x.shape(), dim);
  check_range(index, a.n, dim, where);
  const int64_t m = index.numel();
  Shape os = x.shape();
  os[dim] = m;
  Tensor out = empty(os, x.dtype());
  Tensor xc = x.detach().contiguous();
  dispatch_bytes(x.dtype(), [&](auto tag) {
    using T = decltype(tag);
    T* po = static_cast<T*>(out.raw_data());
    const T* px = static_cast<const T*>(xc.raw_data());
    const int64_t* pi = index.data<int64_t>();
    const int64_t total = a.outer * m;
#pragma omp parallel for schedule(static) if (total * a.inner > kParallelWork)
    for (int64_t t = 0; t < total; ++t) {
      int64_t o = t / m, k = t % m;
      std::memcpy(po + t * a.inner, px + (o * a.n + pi[k]) * a.inner, size_t(a.inner) * sizeof(T));
    }
  });
  if (needs_grad({x})) {
    Shape in_shape = x.shape();
    Tensor idx = reshape(index, {m});
    attach(out, where, {x}, [in_shape, dim, idx](const Tensor& g) {
      return std::vector<Tensor>{index_add(zeros(in_shape, g.dtype()), dim, idx, g)};
    });
  }
  return out;
}

Tensor index_add(const Tensor& base, int64_t dim, const Tensor& index_in, const Tensor& src) {
  const char* where = "index_add";
  check_rank(base, "base", where);
  PUP_CHECK(src.defined(), where, "src: got an undefined tensor");
  check_same_dtype(base, src, where);
  dim = wrap_dim(dim, base.dim(), where);
  Tensor index = as_index(index_in, where, true).contiguous();
  PUP_CHECK(index.dim() <= 1, where, "index rank: got ", index.dim(), ", expected 1");
  const int64_t m = index.numel();
  Shape want = base.shape();
  want[dim] = m;
  PUP_CHECK(src.shape() == want, where, "src shape: got ", shape_str(src.shape()), ", expected ",
            shape_str(want));
  Around a = around(base.shape(), dim);
  check_range(index, a.n, dim, where);

  Tensor out = copy_of(base);
  Tensor sc = src.detach().contiguous();
  dispatch_arith(base.dtype(), where, [&](auto tag) {
    using T = decltype(tag);
    T* po = out.data<T>();
    const T* ps = sc.data<T>();
    const int64_t* pi = index.data<int64_t>();
    const int64_t nb = (a.inner + kBlock - 1) / kBlock, tasks = a.outer * nb;
#pragma omp parallel for schedule(static) if (a.outer * m * a.inner > kParallelWork)
    for (int64_t t = 0; t < tasks; ++t) {
      int64_t o = t / nb, c0 = (t % nb) * kBlock, c1 = std::min(a.inner, c0 + kBlock);
      for (int64_t k = 0; k < m; ++k) {
        T* d = po + (o * a.n + pi[k]) * a.inner;
        const T* s = ps + (o * m + k) * a.inner;
        for (int64_t c = c0; c < c1; ++c) d[c] += s[c];
      }
    }
  });
  if (needs_grad({base, src})) {
    Tensor idx = reshape(index, {m});
    bool gs = src.requires_grad();
    attach(out, where, {base, src}, [dim, idx, gs](const Tensor& g) {
      return std::vector<Tensor>{g, gs ? index_select(g, dim, idx) : Tensor()};
    });
  }
  return out;
}

Tensor scatter_mean(const Tensor& src, const Tensor& index_in, int64_t dim_size) {
  const char* where = "scatter_mean";
  check_rank(src, "src", where);
  PUP_CHECK(is_compute_float(src.dtype()), where, "dtype: got ", dtype_name(src.dtype()),
            ", expected f32 or f64");
  Tensor index = as_index(index_in, where, false).contiguous();
  const int64_t N = src.shape()[0];
  PUP_CHECK(index.dim() == 1 && index.numel() == N, where, "index shape: got ",
            shape_str(index.shape()), ", expected [", N, "] (one slot per row of src)");
  const int64_t* pi = index.data<int64_t>();
  if (dim_size < 0) {
    dim_size = 0;
    for (int64_t i = 0; i < N; ++i) dim_size = std::max(dim_size, pi[i] + 1);
  }
  check_range(index, dim_size, 0, where);

  Shape os = src.shape();
  os[0] = dim_size;
  Tensor out = zeros(os, src.dtype());
  const int64_t M = shape_numel(Shape(os.begin() + 1, os.end()));
  std::vector<int64_t> count(size_t(dim_size), 0);
  for (int64_t i = 0; i < N; ++i) ++count[size_t(pi[i])];
  Tensor sc = src.detach().contiguous();
  Shape cnt_shape(os.size(), 1);
  cnt_shape[0] = dim_size;
  Tensor cnt = empty(cnt_shape, src.dtype());
  dispatch_float(src.dtype(), where, [&](auto tag) {
    using T = decltype(tag);
    T* po = out.data<T>();
    const T* ps = sc.data<T>();
    const int64_t nb = (M + kBlock - 1) / kBlock;
#pragma omp parallel for schedule(static) if (N * M > kParallelWork)
    for (int64_t b = 0; b < nb; ++b) {
      int64_t c0 = b * kBlock, c1 = std::min(M, c0 + kBlock);
      for (int64_t i = 0; i < N; ++i) {
        T* d = po + pi[i] * M;
        const T* s = ps + i * M;
        for (int64_t c = c0; c < c1; ++c) d[c] += s[c];
      }
    }
    // torch_scatter divides the sum by the count clamped to 1, so empty slots stay 0.
    T* pc = cnt.data<T>();
    for (int64_t r = 0; r < dim_size; ++r) {
      pc[r] = T(std::max<int64_t>(count[size_t(r)], 1));
      for (int64_t c = 0; c < M; ++c) po[r * M + c] /= pc[r];
    }
  });
  if (needs_grad({src})) {
    attach(out, where, {src}, [cnt, index](const Tensor& g) {
      return std::vector<Tensor>{index_select(div(g, cnt), 0, index)};
    });
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Sorting.

namespace {

// Strict orders with NaN above every number (PyTorch's sort and topk).
template <class T>
bool less_nan_last(T a, T b) {
  if constexpr (std::is_floating_point_v<T>) return a < b || (std::isnan(b) && !std::isnan(a));
  else return a < b;
}

// i64 positions along `dim` of the first k elements of each line in order: all of them stably
// sorted (partial = false), or the k best with ties to the lower position.
Tensor order_along(const Tensor& x, int64_t dim, bool descending, int64_t k, bool partial,
                   bool keep_sorted, const char* where) {
  const int64_t nd = x.dim();
  std::vector<int64_t> perm;
  for (int64_t d = 0; d < nd; ++d)
    if (d != dim) perm.push_back(d);
  perm.push_back(dim);
  std::vector<int64_t> inv(static_cast<size_t>(nd));
  for (int64_t i = 0; i < nd; ++i) inv[size_t(perm[size_t(i)])] = i;

  Tensor keys = x.detach();
  bool arith = keys.dtype() == DType::F32 || keys.dtype() == DType::F64 || keys.dtype() == DType::I32 ||
               keys.dtype() == DType::I64 || keys.dtype() == DType::U8;
  if (!arith) keys = keys.to(DType::F32);  // bf16, f16 and bool order exactly as their f32 values
  Tensor xt = permute(keys, perm).contiguous();
  const int64_t n = x.shape()[dim];
  int64_t rows = 1;
  for (int64_t d = 0; d < nd; ++d)
    if (d != dim) rows *= x.shape()[d];
  Shape ts = xt.shape();
  ts.back() = k;
  Tensor it = empty(ts, DType::I64);
  dispatch_arith(xt.dtype(), where, [&](auto tag) {
    using T = decltype(tag);
    const T* p = xt.data<T>();
    int64_t* o = it.data<int64_t>();
#pragma omp parallel if (rows * n > kParallelWork && rows > 1)
    {
      std::vector<int64_t> ord(static_cast<size_t>(n));
      const bool desc = descending;  // a copy: clang's OpenMP outlining cannot capture the parameter
#pragma omp for schedule(static)
      for (int64_t r = 0; r < rows; ++r) {
        const T* row = p + r * n;
        std::iota(ord.begin(), ord.end(), int64_t(0));
        auto before = [&](int64_t a, int64_t b) {
          return desc ? less_nan_last(row[b], row[a]) : less_nan_last(row[a], row[b]);
        };
        if (!partial) {
          std::stable_sort(ord.begin(), ord.end(), before);
        } else {
          auto with_ties = [&](int64_t a, int64_t b) {
            if (before(a, b)) return true;
            if (before(b, a)) return false;
            return a < b;
          };
          std::partial_sort(ord.begin(), ord.begin() + k, ord.end(), with_ties);
          if (!keep_sorted) std::sort(ord.begin(), ord.begin() + k);
        }
        std::copy(ord.begin(), ord.begin() + k, o + r * k);
      }
    }
  });
  NoGrad ng;
  return permute(it, inv).contiguous();
}

}  // namespace

std::pair<Tensor, Tensor> sort(const Tensor& x, int64_t dim, bool descending) {
  PUP_CHECK(x.defined(), "sort", "input: got an undefined tensor");
  if (x.dim() == 0) {
    wrap_dim(dim, 0, "sort");
    return {x.clone(), zeros({}, DType::I64)};
  }
  dim = wrap_dim(dim, x.dim(), "sort");
  Tensor idx = order_along(x, dim, descending, x.shape()[dim], false, true, "sort");
  // Values through gather, so their gradient is routed back through the indices.
  return {gather(x, dim, idx), idx};
}

Tensor argsort(const Tensor& x, int64_t dim, bool descending) {
  NoGrad ng;
  return sort(x, dim, descending).second;
}

std::pair<Tensor, Tensor> topk(const Tensor& x, int64_t k, int64_t dim, bool largest, bool sorted) {
  const char* where = "topk";
  check_rank(x, "input", where);
  dim = wrap_dim(dim, x.dim(), where);
  const int64_t n = x.shape()[dim];
  PUP_CHECK(k >= 0 && k <= n, where, "k: got ", k, ", expected in [0, ", n, "] for axis ", dim);
  Tensor idx = order_along(x, dim, largest, k, true, sorted, where);
  return {gather(x, dim, idx), idx};
}

// ---------------------------------------------------------------------------------------------
// Repeat, flip, cumsum.

Tensor repeat(const Tensor& x, const std::vector<int64_t>& reps) {
  const char* where = "repeat";
  PUP_CHECK(x.defined(), where, "input: got an undefined tensor");
  PUP_CHECK(int64_t(reps.size()) >= x.dim(), where, "reps length: got ", reps.size(),
            ", expected at least ", x.dim(), " (the input's rank)");
  const size_t lead = reps.size() - size_t(x.dim());
  Shape inter, wide, final_shape;
  for (size_t i = 0; i < reps.size(); ++i) {
    PUP_CHECK(reps[i] >= 0, where, "reps: got ", reps[i], " at position ", i, ", expected >= 0");
    int64_t s = i < lead ? 1 : x.shape()[i - lead];
    inter.insert(inter.end(), {1, s});
    wide.insert(wide.end(), {reps[i], s});
    final_shape.push_back(reps[i] * s);
  }
  // [1, s0, 1, s1, ...] broadcast to [r0, s0, r1, s1, ...] is the repeat read before merging.
  Tensor r = reshape(expand(reshape(x, inter), wide), final_shape);
  if (r.storage() == x.storage()) r = r.clone();  // torch's repeat always copies
  return r;
}

Tensor tile(const Tensor& x, const std::vector<int64_t>& reps) {
  PUP_CHECK(x.defined(), "tile", "input: got an undefined tensor");
  std::vector<int64_t> full_reps = reps;
  if (int64_t(full_reps.size()) < x.dim()) full_reps.insert(full_reps.begin(), size_t(x.dim()) - reps.size(), 1);
  return repeat(x, full_reps);
}

Tensor flip(const Tensor& x, const std::vector<int64_t>& dims) {
  const char* where = "flip";
  PUP_CHECK(x.defined(), where, "input: got an undefined tensor");
  const int64_t nd = x.dim();
  std::vector<bool> flipped(size_t(std::max<int64_t>(nd, 1)), false);
  for (int64_t d : dims) {
    int64_t w = wrap_dim(d, nd, where);
    PUP_CHECK(!flipped[size_t(w)], where, "axis ", w, " repeated in dims");
    flipped[size_t(w)] = true;
  }
  Shape st = x.strides();
  int64_t off = x.offset();
  for (int64_t d = 0; d < nd; ++d)
    if (flipped[size_t(d)] && x.shape()[d] > 0) {
      off += (x.shape()[d] - 1) * st[d];
      st[d] = -st[d];
    }
  Tensor out = empty(x.shape(), x.dtype());
  if (x.numel() > 0) copy_into(out, make_view(x.detach(), x.shape(), st, off));
  if (needs_grad({x}))
    attach(out, where, {x}, [dims](const Tensor& g) { return std::vector<Tensor>{flip(g, dims)}; });
  return out;
}

Tensor cumsum(const Tensor& x, int64_t dim) {
  const char* where = "cumsum";
  PUP_CHECK(x.defined(), where, "input: got an undefined tensor");
  dim = wrap_dim(dim, x.dim(), where);
  const DType t = x.dtype();
  if (t == DType::BF16 || t == DType::F16) return cumsum(x.to(DType::F32), dim).to(t);
  const bool fl = is_compute_float(t);
  Tensor src = fl ? x.detach().contiguous() : x.detach().to(DType::I64).contiguous();
  Tensor out = empty(x.shape(), src.dtype());
  Around a = x.dim() ? around(x.shape(), dim) : Around{};
  auto run = [&](auto tag, auto acc_tag) {
    using T = decltype(tag);
    using A = decltype(acc_tag);
    const T* ps = src.data<T>();
    T* po = out.data<T>();
    const int64_t nb = (a.inner + kBlock - 1) / kBlock, tasks = a.outer * nb;
#pragma omp parallel for schedule(static) if (x.numel() > kParallelWork)
    for (int64_t task = 0; task < tasks; ++task) {
      int64_t o = task / nb, c0 = (task % nb) * kBlock, c1 = std::min(a.inner, c0 + kBlock);
      A acc[kBlock] = {};
      for (int64_t k = 0; k < a.n; ++k) {
        const int64_t base = (o * a.n + k) * a.inner;
        for (int64_t c = c0; c < c1; ++c) {
          acc[c - c0] += A(ps[base + c]);
          po[base + c] = T(acc[c - c0]);
        }
      }
    }
  };
  if (t == DType::F32) run(float{}, double{});
  else if (t == DType::F64) run(double{}, double{});
  else run(int64_t{}, int64_t{});
  if (needs_grad({x})) {
    // Each input feeds every later output: the adjoint is a reversed cumulative sum.
    attach(out, where, {x}, [dim](const Tensor& g) {
      return std::vector<Tensor>{flip(cumsum(flip(g, {dim}), dim), {dim})};
    });
  }
  return out;
}

}  // namespace pup
