#pragma once
// Convolutions and pooling with PyTorch's semantics (cross-correlation, zero padding, NC[D]HW
// layout). Inputs may be batched ([N, C, ...]) or unbatched ([C, ...]) as in torch. Convolutions run
// as im2col/vol2col + kernels::gemm; every op is differentiable (first order) in f32/f64 with
// respect to input, weight and bias.
#include <utility>
#include <vector>

#include "core/tensor.h"

namespace pup {

// Per-spatial-axis arguments (stride, padding, ...). A single value applies to every axis, as
// PyTorch's int arguments do; otherwise one value per spatial axis.
using SizeArgs = std::vector<int64_t>;

// weight [Cout, Cin/groups, k...]; bias [Cout] or undefined.
Tensor conv1d(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
              const SizeArgs& stride = {1}, const SizeArgs& padding = {0},
              const SizeArgs& dilation = {1}, int64_t groups = 1);
Tensor conv2d(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
              const SizeArgs& stride = {1}, const SizeArgs& padding = {0},
              const SizeArgs& dilation = {1}, int64_t groups = 1);
Tensor conv3d(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
              const SizeArgs& stride = {1}, const SizeArgs& padding = {0},
              const SizeArgs& dilation = {1}, int64_t groups = 1);

// The adjoint of conv w.r.t. its input. weight [Cin, Cout/groups, k...] (torch's layout); output
// size per axis (in-1)*stride - 2*padding + dilation*(k-1) + output_padding + 1. Argument order as
// torch.nn.functional.conv_transpose*d.
Tensor conv_transpose1d(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
                        const SizeArgs& stride = {1}, const SizeArgs& padding = {0},
                        const SizeArgs& output_padding = {0}, int64_t groups = 1,
                        const SizeArgs& dilation = {1});
Tensor conv_transpose2d(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
                        const SizeArgs& stride = {1}, const SizeArgs& padding = {0},
                        const SizeArgs& output_padding = {0}, int64_t groups = 1,
                        const SizeArgs& dilation = {1});
Tensor conv_transpose3d(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
                        const SizeArgs& stride = {1}, const SizeArgs& padding = {0},
                        const SizeArgs& output_padding = {0}, int64_t groups = 1,
                        const SizeArgs& dilation = {1});

// Max pooling: padding counts as -inf, the first maximum in scan order wins (NaN beats every
// number), and the gradient goes to that element only. An empty stride means stride = kernel.
Tensor max_pool2d(const Tensor& x, const SizeArgs& kernel, const SizeArgs& stride = {},
                  const SizeArgs& padding = {0}, const SizeArgs& dilation = {1},
                  bool ceil_mode = false);
Tensor max_pool3d(const Tensor& x, const SizeArgs& kernel, const SizeArgs& stride = {},
                  const SizeArgs& padding = {0}, const SizeArgs& dilation = {1},
                  bool ceil_mode = false);
// Also returns the i64 argmax indices, flat over each input plane (H*W or D*H*W) like torch's
// return_indices=True.
std::pair<Tensor, Tensor> max_pool2d_with_indices(const Tensor& x, const SizeArgs& kernel,
                                                  const SizeArgs& stride = {},
                                                  const SizeArgs& padding = {0},
                                                  const SizeArgs& dilation = {1},
                                                  bool ceil_mode = false);

// Average pooling. count_include_pad counts zero padding in the divisor (torch's default) but
// never the ceil_mode overhang; divisor_override > 0 replaces the divisor.
Tensor avg_pool2d(const Tensor& x, const SizeArgs& kernel, const SizeArgs& stride = {},
                  const SizeArgs& padding = {0}, bool ceil_mode = false,
                  bool count_include_pad = true, int64_t divisor_override = 0);
Tensor avg_pool3d(const Tensor& x, const SizeArgs& kernel, const SizeArgs& stride = {},
                  const SizeArgs& padding = {0}, bool ceil_mode = false,
                  bool count_include_pad = true, int64_t divisor_override = 0);

}  // namespace pup
