#pragma once
// Keys and values of earlier positions for incremental (token by token) decoding. Storage for every
// layer is allocated once, [layers, B, H, max_len, D]; appending copies into it, so a decode step
// allocates no cache memory, and attending reads the cached prefix in place (no copy).
#include <vector>

#include "core/tensor.h"

namespace pup {

class KVCache {
 public:
  // value_dim < 0 means value_dim = head_dim.
  KVCache(int64_t layers, int64_t batch, int64_t heads, int64_t max_len, int64_t head_dim,
          DType dtype = DType::F32, int64_t value_dim = -1);

  // k_new [B,H,T,D], v_new [B,H,T,Dv] become positions length(layer) .. length(layer)+T-1.
  // Values are copied (no graph is kept); exceeding max_len is an error and leaves the cache as is.
  void append(int64_t layer, const Tensor& k_new, const Tensor& v_new);

  // Attention of q_new [B,H,T,D] (the last T positions, T <= length(layer)) against every cached
  // position of the layer, causally aligned: query t sees positions <= length - T + t.
  // key_mask: bool [B|1, length] or [B|1, max_len] (true = keep), e.g. for left padding.
  // bias: broadcastable to [B,H,T,length]. Differentiable in q_new (and bias) until the next reset.
  Tensor attend(int64_t layer, const Tensor& q_new, const Tensor& key_mask = Tensor(),
                const Tensor& bias = Tensor()) const;

  // Views of the cached prefix, [B,H,length(layer),D] (they alias the storage).
  Tensor keys(int64_t layer) const;
  Tensor values(int64_t layer) const;

  void reset();                        // forget every position; storage is kept
  int64_t length() const;              // positions held by every layer (the minimum)
  int64_t length(int64_t layer) const;
  int64_t max_len() const { return max_len_; }
  int64_t layers() const { return int64_t(len_.size()); }

 private:
  int64_t check_layer(int64_t layer, const char* where) const;

  int64_t B_, H_, max_len_, D_, Dv_;
  DType dtype_;
  Tensor k_, v_;  // [layers, B, H, max_len, D|Dv]
  std::vector<int64_t> len_;
};

}  // namespace pup
