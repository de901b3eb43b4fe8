#include "nn/layers.h"

#include <algorithm>
#include <cstring>

#include "core/autograd.h"
#include "core/kernels/gemm.h"
#include "core/ops/linalg.h"
#include "core/ops/nn.h"
#include "core/ops/view.h"

namespace pup::nn {

void Linear::declare(const ParamScope& s, int64_t in_features, int64_t out_features, bool with_bias) {
  in = in_features;
  out = out_features;
  s.param("weight", &weight, {out, in});
  if (with_bias) s.param("bias", &bias, {out});
  // Declared layers never move (module.h), so the hook may keep `this`.
  s.precision_hook([this](Precision p) {
    const auto& st = weight.strides();
    // Shape-only placeholders (stride 0) and re-typed (f64) weights stay as they are.
    if (!weight.defined() || weight.dtype() != DType::F32 || weight.dim() != 2 ||
        std::find(st.begin(), st.end(), 0) != st.end())
      return false;
    set_precision(p);
    return true;
  });
}

const kernels::LowpWeight* Linear::packed() const {
  if (!packed_ || !weight.defined() || weight.raw_data() != packed_src_) return nullptr;
  return packed_.get();
}

Precision Linear::precision() const { return packed() ? prec_ : Precision::F32; }

void Linear::set_precision(Precision p) {
  packed_.reset();
  packed_src_ = nullptr;
  prec_ = Precision::F32;
  if (p == Precision::F32) return;
  PUP_CHECK(weight.defined() && weight.dim() == 2 && weight.dtype() == DType::F32, "Linear::set_precision",
            "weight: got ", weight.defined() ? weight.str() : std::string("undefined"), ", expected f32 [out, in]");
  Tensor w = weight.contiguous();
  const kernels::WeightFormat f = p == Precision::BF16 ? kernels::WeightFormat::BF16 : kernels::WeightFormat::INT8;
  packed_ = std::make_shared<const kernels::LowpWeight>(f, w.data<float>(), w.size(0), w.size(1), w.size(1));
  packed_src_ = weight.raw_data();
  prec_ = p;
}

void Linear::apply(const float* x, int64_t m, float* y) const {
  const int64_t o = weight.size(0), i = weight.size(1);
  float beta = 0.f;
  if (bias.defined()) {
    Tensor b = bias.contiguous();
    for (int64_t r = 0; r < m; ++r) std::memcpy(y + r * o, b.data<float>(), size_t(o) * sizeof(float));
    beta = 1.f;
  }
  if (const kernels::LowpWeight* pw = packed()) return kernels::gemm_lowp(m, x, i, *pw, beta, y, o);
  Tensor w = weight.contiguous();
  kernels::gemm(false, true, m, o, i, 1.f, x, i, w.data<float>(), i, beta, y, o);
}

Tensor Linear::operator()(const Tensor& x) const {
  if (!packed() || !x.defined() || x.dtype() != DType::F32) return linear(x, weight, bias);
  if (needs_grad({x, weight}) || (bias.defined() && needs_grad({bias}))) return linear(x, weight, bias);
  PUP_CHECK(x.dim() >= 1 && x.shape().back() == weight.size(1), "linear", "input features: got ",
            shape_str(x.shape()), ", expected last axis ", weight.size(1));
  Shape os = x.shape();
  os.back() = weight.size(0);
  Tensor x2 = reshape(x, {-1, weight.size(1)}).contiguous();
  Tensor y = empty({x2.size(0), weight.size(0)}, DType::F32);
  apply(x2.data<float>(), x2.size(0), y.data<float>());
  return reshape(y, os);
}

int64_t set_precision(const ParamRegistry& reg, Precision p) {
  int64_t n = 0;
  for (const auto& hook : reg.precision_hooks()) n += hook(p) ? 1 : 0;
  return n;
}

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
