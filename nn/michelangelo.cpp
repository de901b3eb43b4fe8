#include "nn/michelangelo.h"

#include <cmath>
#include <cstdlib>
#include <numbers>

#include "core/autograd.h"
#include "core/error.h"
#include "core/ops/attention.h"
#include "core/ops/elementwise.h"
#include "core/ops/index.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"
#include "nn/config_values.h"

namespace pup::nn {

namespace {

constexpr const char* kCfg = "MichelangeloConfig";

// Number of consecutive "<base>.resblocks.{i}.<probe>" entries.
int64_t count_blocks(const TensorMap& w, const std::string& base, const std::string& probe) {
  int64_t n = 0;
  while (w.count(base + ".resblocks." + std::to_string(n) + "." + probe)) ++n;
  return n;
}

const Tensor& need(const TensorMap& w, const std::string& name, int64_t rank) {
  auto it = w.find(name);
  PUP_CHECK(it != w.end() && it->second.defined(), "michelangelo_config_from_weights",
            "missing tensor '", name, "'");
  PUP_CHECK(it->second.dim() == rank, "michelangelo_config_from_weights", "'", name, "' rank: got ",
            it->second.str(), ", expected ", rank, " axes");
  return it->second;
}

// A tensor of `shape` reading one zero (all strides 0): a slot placeholder costing no memory.
Tensor placeholder(const Shape& shape) { return expand(zeros(Shape(shape.size(), 1)), shape); }

void declare_linear(Linear& l, const ParamScope& s, int64_t in, int64_t out, bool bias, bool shape_only) {
  if (shape_only) {
    l.weight = placeholder({out, in});
    if (bias) l.bias = placeholder({out});
  }
  l.declare(s, in, out, bias);
}

void declare_ln(LayerNorm& l, const ParamScope& s, int64_t dim, double eps, bool shape_only) {
  if (shape_only) {
    l.weight = placeholder({dim});
    l.bias = placeholder({dim});
  }
  l.declare(s, dim, eps);
}

}  // namespace

// ---------------------------------------------------------------- config

void MichelangeloConfig::validate() const {
  PUP_CHECK(num_latents >= 1, kCfg, "num_latents: got ", num_latents, ", expected >= 1");
  PUP_CHECK(embed_dim >= 1, kCfg, "embed_dim: got ", embed_dim, ", expected >= 1 (the KL bottleneck)");
  PUP_CHECK(point_feats >= 0, kCfg, "point_feats: got ", point_feats, ", expected >= 0");
  PUP_CHECK(num_freqs >= 0, kCfg, "num_freqs: got ", num_freqs, ", expected >= 0");
  PUP_CHECK(heads >= 1 && width >= 1 && width % heads == 0, kCfg, "width / heads: got ", width, " / ", heads,
            ", expected a width divisible by heads");
  PUP_CHECK(num_encoder_layers >= 0 && num_decoder_layers >= 0, kCfg, "layers: got ", num_encoder_layers,
            " encoder, ", num_decoder_layers, " decoder, expected >= 0");
  PUP_CHECK(projection_dim >= 1, kCfg, "projection_dim: got ", projection_dim, ", expected >= 1");
  PUP_CHECK(mlp_ratio >= 1, kCfg, "mlp_ratio: got ", mlp_ratio, ", expected >= 1");
  PUP_CHECK(layernorm_eps > 0, kCfg, "layernorm_eps: got ", layernorm_eps, ", expected > 0");
}

MichelangeloConfig michelangelo_config_from_strings(const std::map<std::string, std::string>& kv,
                                                    const MichelangeloConfig& base) {
  MichelangeloConfig c = base;
  auto get = [&](const char* key, auto apply) {
    auto it = kv.find(key);
    if (it != kv.end()) apply(it->first, it->second);
  };
  auto i64 = [&](const char* key, int64_t& dst) {
    get(key, [&](const std::string& k, const std::string& v) { dst = config_int(kCfg, k, v); });
  };
  auto flag = [&](const char* key, bool& dst) {
    get(key, [&](const std::string& k, const std::string& v) { dst = config_bool(kCfg, k, v); });
  };
  i64("num_latents", c.num_latents);
  i64("embed_dim", c.embed_dim);
  i64("point_feats", c.point_feats);
  i64("num_freqs", c.num_freqs);
  flag("include_pi", c.include_pi);
  i64("heads", c.heads);
  i64("width", c.width);
  i64("num_encoder_layers", c.num_encoder_layers);
  i64("num_decoder_layers", c.num_decoder_layers);
  flag("use_ln_post", c.use_ln_post);
  flag("qkv_bias", c.qkv_bias);
  i64("projection_dim", c.projection_dim);
  i64("mlp_ratio", c.mlp_ratio);
  get("layernorm_eps", [&](const std::string& k, const std::string& v) { c.layernorm_eps = config_double(kCfg, k, v); });
  c.validate();
  return c;
}

MichelangeloConfig michelangelo_config_from_weights(const TensorMap& w, const std::string& prefix,
                                                    const MichelangeloConfig& base) {
  const char* where = "michelangelo_config_from_weights";
  const std::string m = prefix.empty() ? "model" : prefix + ".model";
  const std::string sm = m + ".shape_model";
  MichelangeloConfig c = base;
  const Tensor& q = need(w, sm + ".encoder.query", 2);
  c.num_latents = q.size(0) - 1;
  c.width = q.size(1);
  const Tensor& ip = need(w, sm + ".encoder.input_proj.weight", 2);
  c.point_feats = ip.size(1) - c.fourier_dim();
  PUP_CHECK(c.point_feats >= 0, where, "input_proj width: got ", ip.str(), ", expected at least the ",
            c.fourier_dim(), " Fourier features of num_freqs ", c.num_freqs);
  c.embed_dim = need(w, sm + ".pre_kl.weight", 2).size(0) / 2;
  c.num_encoder_layers = count_blocks(w, sm + ".encoder.self_attn", "attn.c_qkv.weight");
  c.num_decoder_layers = count_blocks(w, sm + ".transformer", "attn.c_qkv.weight");
  c.qkv_bias = w.count(sm + ".encoder.cross_attn.attn.c_q.bias") > 0;
  c.use_ln_post = w.count(sm + ".encoder.ln_post.weight") > 0;
  c.mlp_ratio = need(w, sm + ".encoder.cross_attn.mlp.c_fc.weight", 2).size(0) / c.width;
  c.projection_dim = need(w, m + ".shape_projection", 2).size(1);
  c.validate();
  return c;
}

// ---------------------------------------------------------------- Fourier features

FourierEmbedder::FourierEmbedder(int64_t num_freqs, bool include_pi, int64_t input_dim)
    : num_freqs_(num_freqs), input_dim_(input_dim) {
  PUP_CHECK(num_freqs >= 0 && input_dim >= 1, "FourierEmbedder", "got ", num_freqs, " frequencies for ",
            input_dim, " input dims, expected >= 0 and >= 1");
  // Powers of two scale exactly, so rounding pi 2^k to the compute type equals the reference's
  // f32 (2^k) * f32 pi.
  for (int64_t k = 0; k < num_freqs; ++k)
    freqs_.push_back(std::ldexp(include_pi ? std::numbers::pi : 1.0, int(k)));
}

Tensor FourierEmbedder::operator()(const Tensor& x) const {
  PUP_CHECK(x.dim() >= 1 && x.size(-1) == input_dim_, "FourierEmbedder", "input shape: got ",
            shape_str(x.shape()), ", expected last axis ", input_dim_);
  if (num_freqs_ == 0) return x;
  Tensor f = from_vector<double>(freqs_, {num_freqs_}, x.dtype());
  Shape flat = x.shape();
  flat.back() = input_dim_ * num_freqs_;
  Tensor e = reshape(mul(unsqueeze(x, -1), f), flat);  // [..., d, F] flattened dim-major
  return concat({x, sin(e), cos(e)}, -1);
}

// ---------------------------------------------------------------- attention on packed projections

Tensor michelangelo_self_attention(const Tensor& qkv, int64_t heads) {
  const char* where = "michelangelo_self_attention";
  PUP_CHECK(qkv.dim() == 3, where, "qkv shape: got ", shape_str(qkv.shape()), ", expected [B,T,3W]");
  PUP_CHECK(heads >= 1 && qkv.size(2) % (3 * heads) == 0, where, "qkv width: got ", qkv.size(2),
            ", expected a multiple of 3 * heads = ", 3 * heads);
  const int64_t B = qkv.size(0), T = qkv.size(1), D = qkv.size(2) / (3 * heads);
  Tensor x = reshape(qkv, {B, T, heads, 3 * D});
  auto part = [&](int64_t i) { return permute(narrow(x, 3, i * D, D), {0, 2, 1, 3}); };
  Tensor o = attention(part(0), part(1), part(2), Tensor(), Tensor(), Tensor(), false,
                       1.0 / std::sqrt(double(D)));
  return reshape(permute(o, {0, 2, 1, 3}), {B, T, heads * D});
}

Tensor michelangelo_cross_attention(const Tensor& q, const Tensor& kv, int64_t heads) {
  const char* where = "michelangelo_cross_attention";
  PUP_CHECK(q.dim() == 3 && kv.dim() == 3 && q.size(0) == kv.size(0), where, "shapes: got q ",
            shape_str(q.shape()), ", kv ", shape_str(kv.shape()), ", expected [B,T,W] and [B,S,2W]");
  PUP_CHECK(heads >= 1 && q.size(2) % heads == 0 && kv.size(2) == 2 * q.size(2), where, "widths: got q ",
            q.size(2), ", kv ", kv.size(2), " for ", heads, " heads, expected kv = 2 q, q divisible by heads");
  const int64_t B = q.size(0), T = q.size(1), S = kv.size(1), D = q.size(2) / heads;
  Tensor qh = permute(reshape(q, {B, T, heads, D}), {0, 2, 1, 3});
  Tensor x = reshape(kv, {B, S, heads, 2 * D});
  Tensor k = permute(narrow(x, 3, 0, D), {0, 2, 1, 3});
  Tensor v = permute(narrow(x, 3, D, D), {0, 2, 1, 3});
  Tensor o = attention(qh, k, v, Tensor(), Tensor(), Tensor(), false, 1.0 / std::sqrt(double(D)));
  return reshape(permute(o, {0, 2, 1, 3}), {B, T, heads * D});
}

// ---------------------------------------------------------------- blocks

void MichelangeloMLP::declare(const ParamScope& s, int64_t width, int64_t hidden, bool shape_only) {
  declare_linear(c_fc, s.scope("c_fc"), width, hidden, true, shape_only);
  declare_linear(c_proj, s.scope("c_proj"), hidden, width, true, shape_only);
}

Tensor MichelangeloMLP::operator()(const Tensor& x) const { return c_proj(gelu(c_fc(x))); }

void MichelangeloCrossBlock::declare(const ParamScope& s, const MichelangeloConfig& cfg, bool shape_only) {
  const int64_t W = cfg.width;
  heads = cfg.heads;
  ParamScope a = s.scope("attn");
  declare_linear(c_q, a.scope("c_q"), W, W, cfg.qkv_bias, shape_only);
  declare_linear(c_kv, a.scope("c_kv"), W, 2 * W, cfg.qkv_bias, shape_only);
  declare_linear(c_proj, a.scope("c_proj"), W, W, true, shape_only);
  declare_ln(ln_1, s.scope("ln_1"), W, cfg.layernorm_eps, shape_only);
  declare_ln(ln_2, s.scope("ln_2"), W, cfg.layernorm_eps, shape_only);
  mlp.declare(s.scope("mlp"), W, cfg.mlp_ratio * W, shape_only);
  declare_ln(ln_3, s.scope("ln_3"), W, cfg.layernorm_eps, shape_only);
}

Tensor MichelangeloCrossBlock::operator()(const Tensor& x, const Tensor& data) const {
  Tensor h = add(x, c_proj(michelangelo_cross_attention(c_q(ln_1(x)), c_kv(ln_2(data)), heads)));
  return add(h, mlp(ln_3(h)));
}

void MichelangeloSelfBlock::declare(const ParamScope& s, const MichelangeloConfig& cfg, bool shape_only) {
  const int64_t W = cfg.width;
  heads = cfg.heads;
  ParamScope a = s.scope("attn");
  declare_linear(c_qkv, a.scope("c_qkv"), W, 3 * W, cfg.qkv_bias, shape_only);
  declare_linear(c_proj, a.scope("c_proj"), W, W, true, shape_only);
  declare_ln(ln_1, s.scope("ln_1"), W, cfg.layernorm_eps, shape_only);
  mlp.declare(s.scope("mlp"), W, cfg.mlp_ratio * W, shape_only);
  declare_ln(ln_2, s.scope("ln_2"), W, cfg.layernorm_eps, shape_only);
}

Tensor MichelangeloSelfBlock::operator()(const Tensor& x) const {
  Tensor h = add(x, c_proj(michelangelo_self_attention(c_qkv(ln_1(x)), heads)));
  return add(h, mlp(ln_2(h)));
}

void MichelangeloTransformer::declare(const ParamScope& s, const MichelangeloConfig& cfg, int64_t layers,
                                      bool shape_only) {
  PUP_CHECK(resblocks.empty(), "MichelangeloTransformer::declare", "declared twice");
  resblocks.resize(size_t(layers));
  ParamScope r = s.scope("resblocks");
  for (int64_t i = 0; i < layers; ++i) resblocks[size_t(i)].declare(r.scope(std::to_string(i)), cfg, shape_only);
}

Tensor MichelangeloTransformer::operator()(const Tensor& x) const {
  Tensor h = x;
  for (const auto& b : resblocks) h = b(h);
  return h;
}

Tensor MichelangeloOutput::context() const { return concat({unsqueeze(shape_embed, 1), latents}, 1); }

// ---------------------------------------------------------------- encoder

void MichelangeloEncoder::declare(const ParamScope& s, const MichelangeloConfig& cfg, bool shape_only) {
  cfg.validate();
  cfg_ = cfg;
  fourier = FourierEmbedder(cfg.num_freqs, cfg.include_pi, 3);
  const int64_t W = cfg.width;
  const double eps = cfg.layernorm_eps;
  ParamScope m = s.scope("model");
  if (shape_only) shape_projection = placeholder({W, cfg.projection_dim});
  m.param("shape_projection", &shape_projection, {W, cfg.projection_dim});
  ParamScope sm = m.scope("shape_model");
  ParamScope enc = sm.scope("encoder");
  enc.param("query", &query, {cfg.num_queries(), W});  // small: always real storage
  declare_linear(input_proj, enc.scope("input_proj"), cfg.input_dim(), W, true, shape_only);
  cross_attn.declare(enc.scope("cross_attn"), cfg, shape_only);
  self_attn.declare(enc.scope("self_attn"), cfg, cfg.num_encoder_layers, shape_only);
  if (cfg.use_ln_post) declare_ln(ln_post, enc.scope("ln_post"), W, eps, shape_only);
  declare_linear(pre_kl, sm.scope("pre_kl"), W, 2 * cfg.embed_dim, true, shape_only);
  declare_linear(post_kl, sm.scope("post_kl"), cfg.embed_dim, W, true, shape_only);
  transformer.declare(sm.scope("transformer"), cfg, cfg.num_decoder_layers, shape_only);
  ParamScope geo = sm.scope("geo_decoder");
  declare_linear(geo_decoder.query_proj, geo.scope("query_proj"), fourier.out_dim(), W, true, shape_only);
  geo_decoder.cross_attn_decoder.declare(geo.scope("cross_attn_decoder"), cfg, shape_only);
  if (cfg.use_ln_post) declare_ln(geo_decoder.ln_post, geo.scope("ln_post"), W, eps, shape_only);
  declare_linear(geo_decoder.output_proj, geo.scope("output_proj"), W, 1, true, shape_only);
}

void MichelangeloEncoder::check_surface(const Tensor& surface) const {
  const char* where = "MichelangeloEncoder";
  PUP_CHECK(query.defined(), where, "used before declare()");
  const int64_t feats = 3 + cfg_.point_feats;
  PUP_CHECK(surface.defined() && surface.dim() == 3 && surface.size(2) == feats && surface.size(1) >= 1,
            where, "surface shape: got ", surface.defined() ? shape_str(surface.shape()) : "undefined",
            ", expected [B, N >= 1, ", feats, "] (xyz + ", cfg_.point_feats, " point features)");
  PUP_CHECK(surface.dtype() == query.dtype(), where, "surface dtype: got ", dtype_name(surface.dtype()),
            ", expected the weights' ", dtype_name(query.dtype()));
}

Tensor MichelangeloEncoder::point_features(const Tensor& surface) const {
  check_surface(surface);
  Tensor xyz = narrow(surface, 2, 0, 3);
  if (cfg_.point_feats == 0) return fourier(xyz);
  return concat({fourier(xyz), narrow(surface, 2, 3, cfg_.point_feats)}, -1);
}

Tensor MichelangeloEncoder::embed_points(const Tensor& surface) const {
  return input_proj(point_features(surface));
}

Tensor MichelangeloEncoder::encode_tokens(const Tensor& surface) const {
  Tensor data = embed_points(surface);
  Tensor q = expand(unsqueeze(query, 0), {surface.size(0), cfg_.num_queries(), cfg_.width});
  Tensor x = self_attn(cross_attn(q, data));
  return cfg_.use_ln_post ? ln_post(x) : x;
}

Tensor MichelangeloEncoder::kl_moments(const Tensor& raw_latents) const {
  PUP_CHECK(raw_latents.defined() && raw_latents.dim() == 3 && raw_latents.size(2) == cfg_.width,
            "MichelangeloEncoder::kl_moments", "latents shape: got ",
            raw_latents.defined() ? shape_str(raw_latents.shape()) : "undefined", ", expected [B, L, ",
            cfg_.width, "]");
  return pre_kl(raw_latents);
}

Tensor MichelangeloEncoder::to_shape_latents(const Tensor& raw_latents) const {
  // The posterior's mode is its mean, the first embed_dim channels; logvar is never used.
  Tensor mode = narrow(kl_moments(raw_latents), 2, 0, cfg_.embed_dim);
  return transformer(post_kl(mode));
}

MichelangeloOutput MichelangeloEncoder::encode(const Tensor& surface) const {
  NoGrad ng;
  check_surface(surface);
  {
    std::vector<double> v = surface.to_vector<double>();
    for (size_t i = 0; i < v.size(); ++i)
      PUP_CHECK(std::isfinite(v[i]), "MichelangeloEncoder", "surface value ", i, " of ", surface.str(),
                ": got ", v[i], ", expected a finite number");
  }
  Tensor tokens = encode_tokens(surface);
  MichelangeloOutput out;
  out.shape_embed = select(tokens, 1, 0);
  out.raw_latents = narrow(tokens, 1, 1, cfg_.num_latents);
  out.latents = to_shape_latents(out.raw_latents);
  return out;
}

MichelangeloModel::MichelangeloModel(const MichelangeloConfig& cfg, const std::string& prefix, bool shape_only) {
  encoder.declare(registry.scope(prefix), cfg, shape_only);
}

}  // namespace pup::nn
