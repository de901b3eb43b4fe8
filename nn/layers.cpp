#include "nn/layers.h"

#include "core/ops/linalg.h"
#include "core/ops/nn.h"

namespace pup::nn {

void Linear::declare(const ParamScope& s, int64_t in_features, int64_t out_features, bool with_bias) {
  in = in_features;
  out = out_features;
  s.param("weight", &weight, {out, in});
  if (with_bias) s.param("bias", &bias, {out});
}

Tensor Linear::operator()(const Tensor& x) const { return linear(x, weight, bias); }

void LayerNorm::declare(const ParamScope& s, int64_t features, double epsilon, bool affine) {
  dim = features;
  eps = epsilon;
  if (affine) {
    s.param("weight", &weight, {dim});
    s.param("bias", &bias, {dim});
    weight = ones({dim});
  }
}

Tensor LayerNorm::operator()(const Tensor& x) const { return layer_norm(x, {dim}, weight, bias, eps); }

void Embedding::declare(const ParamScope& s, int64_t rows, int64_t dim) {
  s.param("weight", &weight, {rows, dim});
}

Tensor Embedding::operator()(const Tensor& ids) const { return embedding(weight, ids); }

}  // namespace pup::nn
