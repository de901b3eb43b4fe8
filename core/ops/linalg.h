#pragma once
// Matrix products. All of them go through kernels::gemm.
#include "core/tensor.h"

namespace pup {

// PyTorch matmul: 1-D operands are promoted and the added axis removed; batch axes broadcast.
Tensor matmul(const Tensor& a, const Tensor& b);
Tensor bmm(const Tensor& a, const Tensor& b);  // [B,M,K] x [B,K,N]
// x [..., in] W^T + b, with W stored [out, in] as in the checkpoints; bias may be undefined.
Tensor linear(const Tensor& x, const Tensor& w, const Tensor& bias = Tensor());

}  // namespace pup
