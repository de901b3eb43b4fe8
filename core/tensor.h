#pragma once
// Tensor: a strided view of a shared, reference-counted storage, plus the autograd fields.
// Row-major with PyTorch's axis conventions, so reference shapes read the same here.
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <string>
#include <vector>

#include "core/dtype.h"
#include "core/error.h"

namespace pup {

using Shape = std::vector<int64_t>;

int64_t shape_numel(const Shape& s);
Shape contiguous_strides(const Shape& s);
std::string shape_str(const Shape& s);  // "[2, 3]"
// Wraps a possibly negative axis into [0, ndim); the error names `where`.
int64_t wrap_dim(int64_t d, int64_t ndim, const char* where);
// NumPy/PyTorch broadcasting of two shapes; throws naming `where` on a mismatch.
Shape broadcast_shapes(const Shape& a, const Shape& b, const char* where);

// Bytes owned elsewhere (heap, mmap) kept alive by `owner`.
struct Storage {
  void* data = nullptr;
  size_t nbytes = 0;
  std::shared_ptr<void> owner;
  static std::shared_ptr<Storage> allocate(size_t nbytes);  // 64-byte aligned, zero-filled
};

struct Node;

struct TensorImpl {
  std::shared_ptr<Storage> storage;
  DType dtype = DType::F32;
  Shape shape;
  Shape strides;       // in elements
  int64_t offset = 0;  // in elements
  bool requires_grad = false;
  std::shared_ptr<TensorImpl> grad;  // accumulated on leaves by backward()
  std::shared_ptr<Node> grad_fn;     // set on results of differentiable ops
};

class Tensor {
 public:
  Tensor() = default;
  explicit Tensor(std::shared_ptr<TensorImpl> impl) : impl_(std::move(impl)) {}

  bool defined() const { return impl_ != nullptr; }
  TensorImpl* impl() const { return impl_.get(); }
  const std::shared_ptr<TensorImpl>& impl_ptr() const { return impl_; }

  DType dtype() const { return impl_->dtype; }
  const Shape& shape() const { return impl_->shape; }
  const Shape& strides() const { return impl_->strides; }
  int64_t offset() const { return impl_->offset; }
  int64_t dim() const { return int64_t(impl_->shape.size()); }
  int64_t size(int64_t d) const;  // negative axes allowed
  int64_t numel() const { return shape_numel(impl_->shape); }
  bool is_contiguous() const;
  const std::shared_ptr<Storage>& storage() const { return impl_->storage; }

  // Pointer to the first element; checks that T matches the dtype (bf16/f16: uint16_t).
  template <class T> T* data() const;
  void* raw_data() const;

  // Autograd.
  bool requires_grad() const { return impl_->requires_grad; }
  Tensor& requires_grad_(bool on = true);
  Tensor grad() const { return impl_->grad ? Tensor(impl_->grad) : Tensor(); }
  void zero_grad() const { impl_->grad.reset(); }
  // Reverse-mode sweep from this tensor; `cotangent` may be omitted for scalars (then 1).
  void backward(const Tensor& cotangent = Tensor(), bool retain_graph = false) const;
  bool is_leaf() const { return impl_->grad_fn == nullptr; }
  Tensor detach() const;  // same storage, no graph

  // Copies and conversions (differentiable where the types allow).
  Tensor contiguous() const;
  Tensor clone() const;
  Tensor to(DType t) const;

  double item() const;  // one-element tensor to double
  template <class T> std::vector<T> to_vector() const;  // row-major copy, converting
  double at(std::initializer_list<int64_t> idx) const;  // element as double (tests, debugging)
  std::string str() const;                              // "f32[2, 3]"

 private:
  std::shared_ptr<TensorImpl> impl_;
};

// Creation. Every tensor starts contiguous.
Tensor empty(const Shape& shape, DType t = DType::F32);
Tensor zeros(const Shape& shape, DType t = DType::F32);
Tensor ones(const Shape& shape, DType t = DType::F32);
Tensor full(const Shape& shape, double value, DType t = DType::F32);
Tensor scalar(double value, DType t = DType::F32);  // 0-d
Tensor arange(int64_t n, DType t = DType::I64);
Tensor arange(double start, double end, double step, DType t);
Tensor zeros_like(const Tensor& x);
Tensor ones_like(const Tensor& x);
// Copies `values` (converted to `t`) into a new tensor of `shape`.
template <class T>
Tensor from_vector(const std::vector<T>& values, const Shape& shape, DType t = dtype_of<T>::value);
// Wraps external memory without copying; `owner` keeps it alive (may be null for static data).
Tensor from_blob(void* data, const Shape& shape, DType t, std::shared_ptr<void> owner = nullptr,
                 Shape strides = {});
// A new tensor sharing x's storage with another shape/stride/offset (no checks beyond bounds).
Tensor make_view(const Tensor& x, Shape shape, Shape strides, int64_t offset);

// Raw copy of src's elements into dst (same shape, same dtype, any strides). Not differentiable:
// the building block for contiguous() and the backward of slicing.
void copy_into(const Tensor& dst, const Tensor& src);

}  // namespace pup
