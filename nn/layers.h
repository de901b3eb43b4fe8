#pragma once
// The small layers every model is composed of. Each registers its tensors under the reference's
// names ("<prefix>.weight", "<prefix>.bias") so checkpoints bind without a key map, and its forward
// is one op call. Construct a layer in its final place (they hold slots the registry points into).
#include <string>

#include "core/tensor.h"
#include "nn/module.h"

namespace pup::nn {

// y = x W^T + b, W [out, in] as stored by torch.nn.Linear.
struct Linear {
  Tensor weight, bias;
  int64_t in = 0, out = 0;
  void declare(const ParamScope& s, int64_t in_features, int64_t out_features, bool with_bias = true);
  Tensor operator()(const Tensor& x) const;
};

struct LayerNorm {
  Tensor weight, bias;
  int64_t dim = 0;
  double eps = 1e-5;
  void declare(const ParamScope& s, int64_t features, double epsilon = 1e-5, bool affine = true);
  Tensor operator()(const Tensor& x) const;
};

struct Embedding {
  Tensor weight;
  void declare(const ParamScope& s, int64_t rows, int64_t dim);
  Tensor operator()(const Tensor& ids) const;
};

}  // namespace pup::nn
