#pragma once
// Scaled dot-product attention, PyTorch's semantics with the masking rules our models need.
//
//   q [B,H,Lq,D], k [B,H,Lk,D], v [B,H,Lk,Dv] -> [B,H,Lq,Dv]
//   scores = scale * q k^T + bias          (bias broadcastable to [B,H,Lq,Lk], added after scaling)
//   key_mask   bool [B|1, Lk], true = the key may be attended
//   query_mask bool [B|1, Lq], false = the query row outputs zeros
//   causal: query i sees keys j <= i + (Lk - Lq), so the last query lines up with the last key
//           (decoding new tokens against a cache of earlier ones)
//   scale: NaN means 1/sqrt(D)
//
// B and H of q, k, v may also broadcast (size 1). A row with no allowed key (fully masked, or a
// masked query) outputs zeros and passes zero gradient, never NaN.
#include <limits>

#include "core/tensor.h"

namespace pup {

struct AttentionOptions {
  Tensor bias;
  Tensor key_mask;
  Tensor query_mask;
  bool causal = false;
  double scale = std::numeric_limits<double>::quiet_NaN();
};

// Fused: one pass per (b, h) block computing scores, a stable softmax and the weighted sum; the
// backward recomputes the probabilities from the saved row log-sum-exp and gives gradients for
// q, k, v and bias.
Tensor attention(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& bias = Tensor(),
                 const Tensor& key_mask = Tensor(), const Tensor& query_mask = Tensor(),
                 bool causal = false, double scale = std::numeric_limits<double>::quiet_NaN());
inline Tensor attention(const Tensor& q, const Tensor& k, const Tensor& v, const AttentionOptions& o) {
  return attention(q, k, v, o.bias, o.key_mask, o.query_mask, o.causal, o.scale);
}

// The same function composed from matmul, amax, exp and sum: the twin the fused op is tested
// against (values and gradients). Slower and heavier in memory; not for production paths.
Tensor attention_reference(const Tensor& q, const Tensor& k, const Tensor& v,
                           const Tensor& bias = Tensor(), const Tensor& key_mask = Tensor(),
                           const Tensor& query_mask = Tensor(), bool causal = false,
                           double scale = std::numeric_limits<double>::quiet_NaN());

}  // namespace pup
