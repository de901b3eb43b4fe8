#include "core/tensor.h"

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <sstream>

#include "core/allocator.h"
#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/strided.h"

namespace pup {

int64_t shape_numel(const Shape& s) {
  int64_t n = 1;
  for (int64_t d : s) n *= d;
  return n;
}

Shape contiguous_strides(const Shape& s) {
  Shape st(s.size());
  int64_t acc = 1;
  for (int64_t d = int64_t(s.size()) - 1; d >= 0; --d) {
    st[d] = acc;
    acc *= std::max<int64_t>(s[d], 1);
  }
  return st;
}

std::string shape_str(const Shape& s) {
  std::string r = "[";
  for (size_t i = 0; i < s.size(); ++i) r += (i ? ", " : "") + std::to_string(s[i]);
  return r + "]";
}

int64_t wrap_dim(int64_t d, int64_t ndim, const char* where) {
  int64_t n = std::max<int64_t>(ndim, 1);
  PUP_CHECK(d >= -n && d < n, where, "axis: got ", d, ", expected in [", -n, ", ", n, ")");
  return d < 0 ? d + n : d;
}

Shape broadcast_shapes(const Shape& a, const Shape& b, const char* where) {
  size_t n = std::max(a.size(), b.size());
  Shape r(n);
  for (size_t i = 0; i < n; ++i) {
    int64_t da = i < n - a.size() ? 1 : a[i - (n - a.size())];
    int64_t db = i < n - b.size() ? 1 : b[i - (n - b.size())];
    PUP_CHECK(da == db || da == 1 || db == 1, where, "shapes do not broadcast: got ", shape_str(a),
              " and ", shape_str(b));
    r[i] = da == 1 ? db : da;
  }
  return r;
}

Shape broadcast_strides(const Tensor& x, const Shape& out) {
  Shape st(out.size(), 0);
  size_t lead = out.size() - x.shape().size();
  for (size_t i = 0; i < x.shape().size(); ++i)
    st[lead + i] = x.shape()[i] == 1 ? 0 : x.strides()[i];
  return st;
}

std::shared_ptr<Storage> Storage::allocate(size_t nbytes) {
  auto s = std::make_shared<Storage>();
  Block b = alloc_block(nbytes);
  if (!b.zeroed) std::memset(b.ptr, 0, nbytes);
  s->data = b.ptr;
  s->nbytes = nbytes;
  s->owner = std::shared_ptr<void>(b.ptr, [b](void*) { free_block(b); });
  return s;
}

int64_t Tensor::size(int64_t d) const { return shape()[wrap_dim(d, dim(), "Tensor::size")]; }

bool Tensor::is_contiguous() const {
  int64_t acc = 1;
  for (int64_t d = dim() - 1; d >= 0; --d) {
    if (shape()[d] != 1 && strides()[d] != acc) return false;
    acc *= shape()[d];
  }
  return true;
}

void* Tensor::raw_data() const {
  return static_cast<char*>(impl_->storage->data) + impl_->offset * int64_t(dtype_size(dtype()));
}

namespace {
template <class T>
bool element_type_matches(DType t) {
  if constexpr (std::is_same_v<T, uint16_t>) return t == DType::BF16 || t == DType::F16;
  else if constexpr (std::is_same_v<T, uint8_t>) return t == DType::U8 || t == DType::Bool;
  else if constexpr (std::is_same_v<T, uint32_t> || std::is_same_v<T, uint64_t>)
    return dtype_size(t) == sizeof(T);  // raw element moves
  else return t == dtype_of<T>::value;
}
}  // namespace

template <class T>
T* Tensor::data() const {
  PUP_CHECK(defined(), "Tensor::data", "undefined tensor");
  PUP_CHECK(element_type_matches<T>(dtype()), "Tensor::data", "element type does not match dtype ",
            dtype_name(dtype()));
  return static_cast<T*>(raw_data());
}
template float* Tensor::data<float>() const;
template double* Tensor::data<double>() const;
template int32_t* Tensor::data<int32_t>() const;
template int64_t* Tensor::data<int64_t>() const;
template uint8_t* Tensor::data<uint8_t>() const;
template uint16_t* Tensor::data<uint16_t>() const;
template uint32_t* Tensor::data<uint32_t>() const;
template uint64_t* Tensor::data<uint64_t>() const;
template <>
bool* Tensor::data<bool>() const {
  PUP_CHECK(dtype() == DType::Bool, "Tensor::data", "element type does not match dtype ",
            dtype_name(dtype()));
  return static_cast<bool*>(raw_data());
}

Tensor& Tensor::requires_grad_(bool on) {
  PUP_CHECK(!on || is_compute_float(dtype()), "Tensor::requires_grad_",
            "only f32/f64 tensors can require grad: got ", dtype_name(dtype()));
  impl_->requires_grad = on;
  return *this;
}

void Tensor::backward(const Tensor& cotangent, bool retain_graph) const {
  run_backward(*this, cotangent, retain_graph);
}

Tensor Tensor::detach() const {
  auto impl = std::make_shared<TensorImpl>();
  impl->storage = impl_->storage;
  impl->dtype = dtype();
  impl->shape = shape();
  impl->strides = strides();
  impl->offset = offset();
  return Tensor(impl);
}

Tensor make_view(const Tensor& x, Shape shape, Shape strides, int64_t offset) {
  auto impl = std::make_shared<TensorImpl>();
  impl->storage = x.storage();
  impl->dtype = x.dtype();
  impl->shape = std::move(shape);
  impl->strides = std::move(strides);
  impl->offset = offset;
  return Tensor(impl);
}

void copy_into(const Tensor& dst, const Tensor& src) {
  PUP_CHECK(dst.shape() == src.shape(), "copy_into", "shape: got ", shape_str(src.shape()),
            ", expected ", shape_str(dst.shape()));
  PUP_CHECK(dst.dtype() == src.dtype(), "copy_into", "dtype: got ", dtype_name(src.dtype()),
            ", expected ", dtype_name(dst.dtype()));
  dispatch_bytes(dst.dtype(), [&](auto tag) {
    using T = decltype(tag);
    T* d = static_cast<T*>(dst.raw_data());
    const T* s = static_cast<const T*>(src.raw_data());
    for_each_row<2>(dst.shape(), {dst.strides(), src.strides()},
                    [&](int64_t n, std::array<int64_t, 2> o, std::array<int64_t, 2> in) {
                      T* dp = d + o[0];
                      const T* sp = s + o[1];
                      if (in[0] == 1 && in[1] == 1) {
                        std::memcpy(dp, sp, size_t(n) * sizeof(T));
                      } else {
                        for (int64_t i = 0; i < n; ++i) dp[i * in[0]] = sp[i * in[1]];
                      }
                    });
  });
}

Tensor empty(const Shape& shape, DType t) {
  for (int64_t d : shape)
    PUP_CHECK(d >= 0, "empty", "negative dimension in shape ", shape_str(shape));
  auto impl = std::make_shared<TensorImpl>();
  impl->storage = Storage::allocate(size_t(shape_numel(shape)) * dtype_size(t));
  impl->dtype = t;
  impl->shape = shape;
  impl->strides = contiguous_strides(shape);
  return Tensor(impl);
}

namespace {
// Writes `v` converted to dtype t at element i of contiguous storage p.
void store_as(void* p, int64_t i, DType t, double v) {
  switch (t) {
    case DType::F32: static_cast<float*>(p)[i] = float(v); break;
    case DType::F64: static_cast<double*>(p)[i] = v; break;
    case DType::BF16: static_cast<uint16_t*>(p)[i] = f32_to_bf16(float(v)); break;
    case DType::F16: static_cast<uint16_t*>(p)[i] = f32_to_f16(float(v)); break;
    case DType::I32: static_cast<int32_t*>(p)[i] = int32_t(v); break;
    case DType::I64: static_cast<int64_t*>(p)[i] = int64_t(v); break;
    case DType::U8: static_cast<uint8_t*>(p)[i] = uint8_t(v); break;
    case DType::Bool: static_cast<uint8_t*>(p)[i] = v != 0; break;
  }
}
double load_as(const void* p, int64_t i, DType t) {
  switch (t) {
    case DType::F32: return static_cast<const float*>(p)[i];
    case DType::F64: return static_cast<const double*>(p)[i];
    case DType::BF16: return bf16_to_f32(static_cast<const uint16_t*>(p)[i]);
    case DType::F16: return f16_to_f32(static_cast<const uint16_t*>(p)[i]);
    case DType::I32: return static_cast<const int32_t*>(p)[i];
    case DType::I64: return double(static_cast<const int64_t*>(p)[i]);
    case DType::U8: return static_cast<const uint8_t*>(p)[i];
    case DType::Bool: return static_cast<const uint8_t*>(p)[i] != 0;
  }
  return 0;
}
}  // namespace

Tensor full(const Shape& shape, double value, DType t) {
  Tensor r = empty(shape, t);
  if (value != 0) {
    int64_t n = r.numel();
    void* p = r.raw_data();
    for (int64_t i = 0; i < n; ++i) store_as(p, i, t, value);
  }
  return r;
}
Tensor zeros(const Shape& shape, DType t) { return empty(shape, t); }  // storage is zero-filled
Tensor ones(const Shape& shape, DType t) { return full(shape, 1.0, t); }
Tensor scalar(double value, DType t) { return full({}, value, t); }
Tensor zeros_like(const Tensor& x) { return zeros(x.shape(), x.dtype()); }
Tensor ones_like(const Tensor& x) { return ones(x.shape(), x.dtype()); }
Tensor arange(int64_t n, DType t) { return arange(0, double(n), 1, t); }
Tensor arange(double start, double end, double step, DType t) {
  PUP_CHECK(step != 0, "arange", "step: got 0, expected non-zero");
  int64_t n = std::max<int64_t>(0, int64_t(std::ceil((end - start) / step)));
  Tensor r = empty({n}, t);
  for (int64_t i = 0; i < n; ++i) store_as(r.raw_data(), i, t, start + double(i) * step);
  return r;
}

template <class T>
Tensor from_vector(const std::vector<T>& values, const Shape& shape, DType t) {
  PUP_CHECK(int64_t(values.size()) == shape_numel(shape), "from_vector", "element count: got ",
            values.size(), ", expected ", shape_numel(shape), " for shape ", shape_str(shape));
  Tensor r = empty(shape, t);
  for (size_t i = 0; i < values.size(); ++i) store_as(r.raw_data(), int64_t(i), t, double(values[i]));
  return r;
}
template Tensor from_vector<float>(const std::vector<float>&, const Shape&, DType);
template Tensor from_vector<double>(const std::vector<double>&, const Shape&, DType);
template Tensor from_vector<int32_t>(const std::vector<int32_t>&, const Shape&, DType);
template Tensor from_vector<int64_t>(const std::vector<int64_t>&, const Shape&, DType);
template Tensor from_vector<uint8_t>(const std::vector<uint8_t>&, const Shape&, DType);

Tensor from_blob(void* data, const Shape& shape, DType t, std::shared_ptr<void> owner, Shape strides) {
  auto st = std::make_shared<Storage>();
  st->data = data;
  st->nbytes = size_t(shape_numel(shape)) * dtype_size(t);
  st->owner = std::move(owner);
  auto impl = std::make_shared<TensorImpl>();
  impl->storage = st;
  impl->dtype = t;
  impl->shape = shape;
  impl->strides = strides.empty() ? contiguous_strides(shape) : std::move(strides);
  return Tensor(impl);
}

double Tensor::item() const {
  PUP_CHECK(numel() == 1, "Tensor::item", "element count: got ", numel(), ", expected 1");
  return load_as(raw_data(), 0, dtype());
}

double Tensor::at(std::initializer_list<int64_t> idx) const {
  PUP_CHECK(int64_t(idx.size()) == dim(), "Tensor::at", "index rank: got ", idx.size(),
            ", expected ", dim());
  int64_t off = 0, d = 0;
  for (int64_t i : idx) {
    int64_t n = shape()[d];
    PUP_CHECK(i >= -n && i < n, "Tensor::at", "index ", i, " out of range for axis ", d, " of size ", n);
    off += (i < 0 ? i + n : i) * strides()[d];
    ++d;
  }
  return load_as(raw_data(), off, dtype());
}

template <class T>
std::vector<T> Tensor::to_vector() const {
  Tensor c = contiguous();
  std::vector<T> v(size_t(c.numel()));
  for (size_t i = 0; i < v.size(); ++i) v[i] = T(load_as(c.raw_data(), int64_t(i), c.dtype()));
  return v;
}
template std::vector<float> Tensor::to_vector<float>() const;
template std::vector<double> Tensor::to_vector<double>() const;
template std::vector<int32_t> Tensor::to_vector<int32_t>() const;
template std::vector<int64_t> Tensor::to_vector<int64_t>() const;
template std::vector<uint8_t> Tensor::to_vector<uint8_t>() const;

std::string Tensor::str() const {
  if (!defined()) return "undefined";
  return std::string(dtype_name(dtype())) + shape_str(shape());
}

Tensor Tensor::contiguous() const {
  if (is_contiguous()) return *this;
  return clone();
}

Tensor Tensor::clone() const {
  Tensor r = empty(shape(), dtype());
  copy_into(r, *this);
  if (needs_grad({*this}))
    attach(r, "clone", {*this}, [](const Tensor& g) { return std::vector<Tensor>{g}; });
  return r;
}

Tensor Tensor::to(DType t) const {
  if (t == dtype()) return *this;
  Tensor src = contiguous();
  Tensor r = empty(shape(), t);
  int64_t n = numel();
  const void* s = src.raw_data();
  void* d = r.raw_data();
  if (dtype() == DType::F32 && t == DType::F64) {
    for (int64_t i = 0; i < n; ++i) static_cast<double*>(d)[i] = static_cast<const float*>(s)[i];
  } else {
    for (int64_t i = 0; i < n; ++i) store_as(d, i, t, load_as(s, i, dtype()));
  }
  if (is_compute_float(t) && is_compute_float(dtype()) && needs_grad({*this})) {
    DType back = dtype();
    attach(r, "to", {*this}, [back](const Tensor& g) { return std::vector<Tensor>{g.to(back)}; });
  }
  return r;
}

}  // namespace pup
