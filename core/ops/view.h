#pragma once
// Shape ops. Where the strides allow it the result shares storage with its input (a view);
// reshape copies only when the input's layout cannot be re-read in the new shape.
#include "core/tensor.h"

namespace pup {

Tensor reshape(const Tensor& x, const Shape& shape);  // one -1 allowed
Tensor flatten(const Tensor& x, int64_t start = 0, int64_t end = -1);
Tensor permute(const Tensor& x, const std::vector<int64_t>& order);
Tensor transpose(const Tensor& x, int64_t d0, int64_t d1);
Tensor t(const Tensor& x);  // 2-D transpose
// Elements [start, end) with `step` along `dim`; negative start/end count from the end, and the
// range is clipped as in Python slicing.
Tensor slice(const Tensor& x, int64_t dim, int64_t start, int64_t end, int64_t step = 1);
Tensor narrow(const Tensor& x, int64_t dim, int64_t start, int64_t length);
Tensor select(const Tensor& x, int64_t dim, int64_t index);  // drops the axis
Tensor expand(const Tensor& x, const Shape& shape);          // -1 keeps a size
Tensor unsqueeze(const Tensor& x, int64_t dim);
Tensor squeeze(const Tensor& x, int64_t dim);
Tensor squeeze(const Tensor& x);  // all size-1 axes

}  // namespace pup
