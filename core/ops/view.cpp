#include "core/ops/view.h"

#include <algorithm>
#include <numeric>
#include <optional>

#include "core/autograd.h"

namespace pup {

namespace {

// Strides that read x's elements in the new shape without a copy, if they exist: PyTorch's
// rule of matching contiguous chunks of the old layout to runs of new axes.
std::optional<Shape> view_strides(const Tensor& x, const Shape& shape) {
  if (x.numel() == 0 || x.dim() == 0) return contiguous_strides(shape);
  const Shape& os = x.shape();
  const Shape& ost = x.strides();
  Shape out(shape.size());
  int64_t view_d = int64_t(shape.size()) - 1;
  int64_t base = ost.back(), tensor_numel = 1, view_numel = 1;
  for (int64_t d = int64_t(os.size()) - 1; d >= 0; --d) {
    tensor_numel *= os[d];
    if (d == 0 || (os[d - 1] != 1 && ost[d - 1] != tensor_numel * base)) {
      while (view_d >= 0 && (view_numel < tensor_numel || shape[view_d] == 1)) {
        out[view_d] = view_numel * base;
        view_numel *= shape[view_d];
        --view_d;
      }
      if (view_numel != tensor_numel) return std::nullopt;
      if (d > 0) {
        base = ost[d - 1];
        tensor_numel = 1;
        view_numel = 1;
      }
    }
  }
  if (view_d != -1) return std::nullopt;
  return out;
}

Tensor view_node(Tensor v, const Tensor& x, const char* name, BackwardFn fn) {
  if (needs_grad({x})) attach(v, name, {x}, std::move(fn));
  return v;
}

}  // namespace

Tensor reshape(const Tensor& x, const Shape& shape_in) {
  Shape shape = shape_in;
  int64_t infer = -1, known = 1;
  for (size_t i = 0; i < shape.size(); ++i) {
    if (shape[i] == -1) {
      PUP_CHECK(infer < 0, "reshape", "more than one -1 in ", shape_str(shape_in));
      infer = int64_t(i);
    } else {
      PUP_CHECK(shape[i] >= 0, "reshape", "negative size in ", shape_str(shape_in));
      known *= shape[i];
    }
  }
  if (infer >= 0) {
    PUP_CHECK(known > 0 && x.numel() % known == 0, "reshape", "cannot infer -1 in ",
              shape_str(shape_in), " for ", x.numel(), " elements");
    shape[infer] = x.numel() / known;
  }
  PUP_CHECK(shape_numel(shape) == x.numel(), "reshape", "element count: got shape ",
            shape_str(shape_in), " for a tensor of shape ", shape_str(x.shape()));
  if (shape == x.shape()) return x;
  Tensor v;
  if (auto st = view_strides(x, shape)) {
    v = make_view(x, shape, *st, x.offset());
  } else {
    Tensor c = x.detach().contiguous();
    v = make_view(c, shape, contiguous_strides(shape), c.offset());
  }
  Shape in_shape = x.shape();
  return view_node(v, x, "reshape",
                   [in_shape](const Tensor& g) { return std::vector<Tensor>{reshape(g, in_shape)}; });
}

Tensor flatten(const Tensor& x, int64_t start, int64_t end) {
  if (x.dim() == 0) return reshape(x, {1});
  start = wrap_dim(start, x.dim(), "flatten");
  end = wrap_dim(end, x.dim(), "flatten");
  Shape s(x.shape().begin(), x.shape().begin() + start);
  int64_t n = 1;
  for (int64_t d = start; d <= end; ++d) n *= x.shape()[d];
  s.push_back(n);
  s.insert(s.end(), x.shape().begin() + end + 1, x.shape().end());
  return reshape(x, s);
}

Tensor permute(const Tensor& x, const std::vector<int64_t>& order) {
  PUP_CHECK(int64_t(order.size()) == x.dim(), "permute", "order length: got ", order.size(),
            ", expected ", x.dim());
  Shape s(order.size()), st(order.size());
  std::vector<int64_t> inv(order.size(), -1);
  for (size_t i = 0; i < order.size(); ++i) {
    int64_t d = wrap_dim(order[i], x.dim(), "permute");
    PUP_CHECK(inv[d] < 0, "permute", "axis ", d, " repeated in the order");
    inv[d] = int64_t(i);
    s[i] = x.shape()[d];
    st[i] = x.strides()[d];
  }
  Tensor v = make_view(x, s, st, x.offset());
  return view_node(v, x, "permute", [inv](const Tensor& g) { return std::vector<Tensor>{permute(g, inv)}; });
}

Tensor transpose(const Tensor& x, int64_t d0, int64_t d1) {
  std::vector<int64_t> order(x.dim());
  std::iota(order.begin(), order.end(), 0);
  std::swap(order[wrap_dim(d0, x.dim(), "transpose")], order[wrap_dim(d1, x.dim(), "transpose")]);
  return permute(x, order);
}

Tensor t(const Tensor& x) {
  PUP_CHECK(x.dim() == 2, "t", "rank: got ", x.dim(), ", expected 2");
  return transpose(x, 0, 1);
}

Tensor slice(const Tensor& x, int64_t dim, int64_t start, int64_t end, int64_t step) {
  dim = wrap_dim(dim, x.dim(), "slice");
  PUP_CHECK(step > 0, "slice", "step: got ", step, ", expected > 0");
  int64_t n = x.shape()[dim];
  if (start < 0) start += n;
  if (end < 0) end += n;
  start = std::clamp<int64_t>(start, 0, n);
  end = std::clamp<int64_t>(end, start, n);
  Shape s = x.shape(), st = x.strides();
  s[dim] = (end - start + step - 1) / step;
  st[dim] *= step;
  Tensor v = make_view(x, s, st, x.offset() + start * x.strides()[dim]);
  Shape in_shape = x.shape();
  return view_node(v, x, "slice", [in_shape, dim, start, end, step](const Tensor& g) {
    Tensor full_g = zeros(in_shape, g.dtype());
    copy_into(slice(full_g, dim, start, end, step), g.contiguous());
    return std::vector<Tensor>{full_g};
  });
}

Tensor narrow(const Tensor& x, int64_t dim, int64_t start, int64_t length) {
  int64_t n = x.shape()[wrap_dim(dim, x.dim(), "narrow")];
  PUP_CHECK(start >= 0 && length >= 0 && start + length <= n, "narrow", "range [", start, ", ",
            start + length, ") out of bounds for size ", n);
  return slice(x, dim, start, start + length);
}

Tensor select(const Tensor& x, int64_t dim, int64_t index) {
  dim = wrap_dim(dim, x.dim(), "select");
  int64_t n = x.shape()[dim];
  PUP_CHECK(index >= -n && index < n, "select", "index: got ", index, ", expected in [", -n, ", ", n,
            ") for axis ", dim);
  if (index < 0) index += n;
  return squeeze(slice(x, dim, index, index + 1), dim);
}

Tensor expand(const Tensor& x, const Shape& shape) {
  PUP_CHECK(shape.size() >= size_t(x.dim()), "expand", "rank: got ", shape_str(shape),
            " for a tensor of shape ", shape_str(x.shape()));
  size_t lead = shape.size() - x.shape().size();
  Shape s(shape.size()), st(shape.size(), 0);
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i < lead) {
      PUP_CHECK(shape[i] >= 0, "expand", "size -1 not allowed for a new leading axis");
      s[i] = shape[i];
      continue;
    }
    int64_t have = x.shape()[i - lead];
    int64_t want = shape[i] == -1 ? have : shape[i];
    PUP_CHECK(have == want || have == 1, "expand", "cannot expand ", shape_str(x.shape()), " to ",
              shape_str(shape));
    s[i] = want;
    st[i] = have == want ? x.strides()[i - lead] : 0;
  }
  if (s == x.shape()) return x;
  Tensor v = make_view(x, s, st, x.offset());
  // The engine's sum_to folds the broadcast gradient back to x's shape.
  return view_node(v, x, "expand", [](const Tensor& g) { return std::vector<Tensor>{g}; });
}

Tensor unsqueeze(const Tensor& x, int64_t dim) {
  dim = wrap_dim(dim, x.dim() + 1, "unsqueeze");
  Shape s = x.shape(), st = x.strides();
  int64_t stride = dim < x.dim() ? x.strides()[dim] * x.shape()[dim] : 1;
  s.insert(s.begin() + dim, 1);
  st.insert(st.begin() + dim, stride);
  Tensor v = make_view(x, s, st, x.offset());
  Shape in_shape = x.shape();
  return view_node(v, x, "unsqueeze",
                   [in_shape](const Tensor& g) { return std::vector<Tensor>{reshape(g, in_shape)}; });
}

Tensor squeeze(const Tensor& x, int64_t dim) {
  if (x.dim() == 0) return x;
  dim = wrap_dim(dim, x.dim(), "squeeze");
  if (x.shape()[dim] != 1) return x;
  Shape s = x.shape(), st = x.strides();
  s.erase(s.begin() + dim);
  st.erase(st.begin() + dim);
  Tensor v = make_view(x, s, st, x.offset());
  Shape in_shape = x.shape();
  return view_node(v, x, "squeeze",
                   [in_shape](const Tensor& g) { return std::vector<Tensor>{reshape(g, in_shape)}; });
}

Tensor squeeze(const Tensor& x) {
  Shape s;
  for (int64_t d : x.shape())
    if (d != 1) s.push_back(d);
  return reshape(x, s);
}

}  // namespace pup
