#pragma once
// The small layers every model is composed of. Each registers its tensors under the reference's
// names ("<prefix>.weight", "<prefix>.bias") so checkpoints bind without a key map, and its forward
// is one op call. Construct a layer in its final place (they hold slots the registry points into).
#include <memory>
#include <string>

#include "core/kernels/gemm_lowp.h"
#include "core/tensor.h"
#include "nn/module.h"
#include "nn/precision.h"

namespace pup::nn {

// y = x W^T + b, W [out, in] as stored by torch.nn.Linear.
//
// Inference may keep a packed bf16/int8 copy of W (set_precision): operator() and apply() then use
// it whenever no gradient is needed, while anything differentiable still runs on the f32 weight,
// which stays the parity reference. The copy is tied to the weight's storage: after a re-bind it is
// ignored (f32 again) until set_precision is called anew; after in-place weight updates call it anew.
// With release_f32 (PrecisionOptions) the f32 weight's pages leave the process once packed: the
// tensor keeps its values, but they live in a file (the checkpoint mapping or a spill file) and are
// read back from the page cache only if something reads `weight` directly.
struct Linear {
  Tensor weight, bias;
  int64_t in = 0, out = 0;

  void declare(const ParamScope& s, int64_t in_features, int64_t out_features, bool with_bias = true);
  Tensor operator()(const Tensor& x) const;

  // Packs the current f32 weight (F32 drops the copy). Throws for int8 with non-finite weights.
  void set_precision(Precision p);
  void set_precision(Precision p, const PrecisionOptions& opts);
  // Whether the last set_precision released the f32 weight's pages (see PrecisionOptions).
  bool f32_released() const { return released_ && packed(); }
  Precision precision() const;                 // what operator() uses without grad
  const kernels::LowpWeight* packed() const;   // the copy in use, or null
  // y[i, :] = x[i, :] W^T + b for i < m, rows contiguous (x [m, in], y [m, out]): the decode paths'
  // raw entry, through the packed copy when there is one.
  void apply(const float* x, int64_t m, float* y) const;

 private:
  std::shared_ptr<const kernels::LowpWeight> packed_;
  const void* packed_src_ = nullptr;  // weight storage the copy was made from
  Precision prec_ = Precision::F32;
  bool released_ = false;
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
