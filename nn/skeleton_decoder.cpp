#include "nn/skeleton_decoder.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>

#include "core/autograd.h"
#include "core/error.h"
#include "core/kernels/gemm.h"
#include "core/ops/attention.h"
#include "core/ops/elementwise.h"
#include "core/ops/index.h"
#include "core/ops/linalg.h"
#include "core/ops/nn.h"
#include "core/ops/view.h"
#include "nn/config_values.h"

namespace pup::nn {

namespace {

constexpr const char* kCfg = "SkeletonDecoderConfig";
constexpr const char* kDecoder = "transformer.model.decoder";

const Tensor& need(const TensorMap& w, const std::string& name, int64_t rank) {
  auto it = w.find(name);
  PUP_CHECK(it != w.end() && it->second.defined(), "SkeletonDecoderConfig::from_weights",
            "missing tensor '", name, "'");
  PUP_CHECK(it->second.dim() == rank, "SkeletonDecoderConfig::from_weights", "'", name, "' shape: got ",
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

// Python's floor modulo, which the reference's slot formula relies on for t = 1.
int64_t py_mod(int64_t a, int64_t m) {
  int64_t r = a % m;
  return r < 0 ? r + m : r;
}

Tensor batched3(const Tensor& x, int64_t rank2_means_unbatched, const char* where, const char* what) {
  PUP_CHECK(x.defined() && (x.dim() == 3 || x.dim() == rank2_means_unbatched), where, what, ": got ",
            x.defined() ? x.str() : std::string("undefined"), ", expected ", rank2_means_unbatched, " or 3 axes");
  return x.dim() == 3 ? x : unsqueeze(x, 0);
}

// LayerNorm over one row, the same arithmetic as core layer_norm (statistics in double).
void layer_norm_row(const float* x, const float* w, const float* b, float* y, int64_t n, double eps) {
  double s = 0;
  for (int64_t i = 0; i < n; ++i) s += double(x[i]);
  const double mean = s / double(n);
  double v = 0;
  for (int64_t i = 0; i < n; ++i) {
    const double d = double(x[i]) - mean;
    v += d * d;
  }
  const double rstd = 1.0 / std::sqrt(v / double(n) + eps);
  for (int64_t i = 0; i < n; ++i) y[i] = float((double(x[i]) - mean) * rstd * double(w[i]) + double(b[i]));
}

// y[out] = W[out, in] x + b, as core linear() computes it (bias first, then beta = 1).
void gemv(const float* w, const float* b, const float* x, float* y, int64_t out, int64_t in) {
  float beta = 0.f;
  if (b) {
    std::memcpy(y, b, size_t(out) * sizeof(float));
    beta = 1.f;
  }
  kernels::gemm(false, true, 1, out, in, 1.f, x, in, w, in, beta, y, out);
}

// The layer's packed bf16/int8 copy when set_precision gave it one (checked per call, so a
// precision change after the session was made takes effect), else the session's f32 rows.
void project(const Linear& l, const float* w, const float* b, const float* x, float* y, int64_t out, int64_t in) {
  if (l.packed()) return l.apply(x, 1, y);
  gemv(w, b, x, y, out, in);
}

}  // namespace

// ---------------------------------------------------------------- config

SkeletonDecoderConfig SkeletonDecoderConfig::joint_token() { return {}; }

SkeletonDecoderConfig SkeletonDecoderConfig::bone_token() {
  SkeletonDecoderConfig c;
  c.tokens_per_group = 6;
  c.max_groups = 100;
  return c;
}

SkeletonDecoderConfig SkeletonDecoderConfig::magicarticulate() {
  SkeletonDecoderConfig c = bone_token();
  c.indicators = false;
  return c;
}

void SkeletonDecoderConfig::validate() const {
  auto positive = [](const char* name, int64_t v) {
    PUP_CHECK(v > 0, kCfg, name, ": got ", v, ", expected > 0");
  };
  positive("hidden_size", hidden_size);
  positive("num_heads", num_heads);
  positive("num_layers", num_layers);
  positive("ffn_dim", ffn_dim);
  positive("n_discrete", n_discrete);
  positive("cond_length", cond_length);
  positive("cond_dim", cond_dim);
  positive("max_groups", max_groups);
  PUP_CHECK(hidden_size % num_heads == 0, kCfg, "hidden_size: got ", hidden_size, " with ", num_heads,
            " heads, expected a multiple of num_heads");
  PUP_CHECK(tokens_per_group == 4 || tokens_per_group == 6, kCfg, "tokens_per_group: got ", tokens_per_group,
            ", expected 4 (joint tokens) or 6 (bone tokens)");
  PUP_CHECK(bos_id == 0 && eos_id == 1 && pad_id == 2, kCfg, "special ids: got bos ", bos_id, ", eos ", eos_id,
            ", pad ", pad_id, ", expected 0, 1, 2 (the slot table rows of the special tokens)");
  PUP_CHECK(layer_norm_eps > 0, kCfg, "layer_norm_eps: got ", layer_norm_eps, ", expected > 0");
}

SkeletonDecoderConfig SkeletonDecoderConfig::from_strings(const std::map<std::string, std::string>& kv,
                                                          const SkeletonDecoderConfig& base) {
  SkeletonDecoderConfig c = base;
  auto get = [&](const char* key) -> const std::string* {
    auto it = kv.find(key);
    return it == kv.end() ? nullptr : &it->second;
  };
  auto i64 = [&](const char* key, int64_t& dst) {
    if (const std::string* v = get(key)) dst = config_int(kCfg, key, *v);
  };
  i64("hidden_size", c.hidden_size);
  i64("num_attention_heads", c.num_heads);
  i64("num_hidden_layers", c.num_layers);
  i64("ffn_dim", c.ffn_dim);
  i64("n_discrete_size", c.n_discrete);
  i64("cond_length", c.cond_length);
  i64("cond_dim", c.cond_dim);
  if (const std::string* v = get("joint_token")) {
    bool joint = config_bool(kCfg, "joint_token", *v);
    c.tokens_per_group = joint ? 4 : 6;
    c.max_groups = joint ? 101 : 100;
  }
  i64("bone_per_token", c.tokens_per_group);
  // The reference CLI's n_max_bones counts bones; the joint-token model adds one joint to it.
  if (const std::string* v = get("n_max_bones"))
    c.max_groups = config_int(kCfg, "n_max_bones", *v) + (c.tokens_per_group == 4 ? 1 : 0);
  i64("n_max_joints", c.max_groups);
  i64("max_groups", c.max_groups);
  if (const std::string* v = get("seq_shuffle")) c.indicators = config_bool(kCfg, "seq_shuffle", *v);
  if (const std::string* v = get("layer_norm_eps")) c.layer_norm_eps = config_double(kCfg, "layer_norm_eps", *v);
  c.validate();
  if (const std::string* v = get("vocab_size")) {
    int64_t vs = config_int(kCfg, "vocab_size", *v);
    PUP_CHECK(vs == c.vocab_size(), kCfg, "vocab_size: got ", vs, ", expected n_discrete_size + 3 = ", c.vocab_size());
  }
  if (const std::string* v = get("max_position_embeddings")) {
    int64_t mp = config_int(kCfg, "max_position_embeddings", *v);
    PUP_CHECK(mp == c.max_length(), kCfg, "max_position_embeddings: got ", mp,
              ", expected max_groups * tokens_per_group + 2 + cond_length = ", c.max_length());
  }
  return c;
}

SkeletonDecoderConfig SkeletonDecoderConfig::from_strings(const std::map<std::string, std::string>& kv) {
  return from_strings(kv, SkeletonDecoderConfig{});
}

SkeletonDecoderConfig SkeletonDecoderConfig::from_weights(const TensorMap& w) {
  return from_weights(w, SkeletonDecoderConfig{});
}

SkeletonDecoderConfig SkeletonDecoderConfig::from_weights(const TensorMap& w, const SkeletonDecoderConfig& base) {
  const char* where = "SkeletonDecoderConfig::from_weights";
  const std::string d = kDecoder;
  SkeletonDecoderConfig c = base;
  const Tensor& emb = need(w, d + ".embed_tokens.weight", 2);
  c.hidden_size = emb.size(1);
  c.n_discrete = emb.size(0) - 3;
  int64_t layers = 0;
  while (w.count(d + ".layers." + std::to_string(layers) + ".fc1.weight")) ++layers;
  PUP_CHECK(layers > 0, where, "missing tensor '", d, ".layers.0.fc1.weight'");
  c.num_layers = layers;
  c.ffn_dim = need(w, d + ".layers.0.fc1.weight", 2).size(0);
  c.cond_dim = need(w, "cond_proj.weight", 2).size(1);
  c.tokens_per_group = need(w, d + ".token_embed_positions.weight", 2).size(0) - 3;
  const int64_t pos_rows = need(w, d + ".embed_positions.weight", 2).size(0);
  auto tape = w.find("target_aware_pos_embed");
  c.indicators = tape != w.end();
  if (c.indicators) {
    const Tensor& t = need(w, "target_aware_pos_embed", 3);
    c.max_groups = t.size(1);
    c.cond_length = pos_rows - 4 - c.max_groups * c.tokens_per_group;
  } else {
    const int64_t groups_tokens = pos_rows - 4 - c.cond_length;
    PUP_CHECK(c.tokens_per_group > 0 && groups_tokens > 0 && groups_tokens % c.tokens_per_group == 0, where,
              "embed_positions rows: got ", pos_rows, " with cond_length ", c.cond_length, " and ",
              c.tokens_per_group, " tokens per group, expected 4 + cond_length + a multiple of the group size");
    c.max_groups = groups_tokens / c.tokens_per_group;
  }
  c.validate();
  PUP_CHECK(pos_rows == c.position_rows(), where, "embed_positions rows: got ", pos_rows, ", expected ",
            c.position_rows());
  return c;
}

// ---------------------------------------------------------------- modules

void OPTDecoderLayer::declare(const ParamScope& s, const SkeletonDecoderConfig& cfg, bool shape_only) {
  const int64_t H = cfg.hidden_size, F = cfg.ffn_dim;
  ParamScope a = s.scope("self_attn");
  declare_linear(k_proj, a.scope("k_proj"), H, H, true, shape_only);
  declare_linear(v_proj, a.scope("v_proj"), H, H, true, shape_only);
  declare_linear(q_proj, a.scope("q_proj"), H, H, true, shape_only);
  declare_linear(out_proj, a.scope("out_proj"), H, H, true, shape_only);
  self_attn_layer_norm.declare(s.scope("self_attn_layer_norm"), H, cfg.layer_norm_eps);
  declare_linear(fc1, s.scope("fc1"), H, F, true, shape_only);
  declare_linear(fc2, s.scope("fc2"), F, H, true, shape_only);
  final_layer_norm.declare(s.scope("final_layer_norm"), H, cfg.layer_norm_eps);
}

void SkeletonDecoder::declare(const ParamScope& root, const SkeletonDecoderConfig& cfg, bool shape_only) {
  PUP_CHECK(!declared_, "SkeletonDecoder::declare", "declared twice");
  cfg.validate();
  cfg_ = cfg;
  const int64_t H = cfg.hidden_size;
  if (cfg.indicators) root.param("target_aware_pos_embed", &target_aware_pos_embed, {1, cfg.max_groups, H});
  declare_linear(cond_head_proj, root.scope("cond_head_proj"), cfg.cond_dim, H, true, shape_only);
  declare_linear(cond_proj, root.scope("cond_proj"), cfg.cond_dim, H, true, shape_only);
  ParamScope d = root.scope(kDecoder);
  // The embedding tables are small next to the layers: always real storage.
  embed_tokens.declare(d.scope("embed_tokens"), cfg.vocab_size(), H);
  embed_positions.declare(d.scope("embed_positions"), cfg.position_rows(), H);
  token_embed_positions.declare(d.scope("token_embed_positions"), cfg.slot_rows(), H);
  cond_embed.declare(d.scope("cond_embed"), 2, H);
  layers.clear();
  layers.resize(size_t(cfg.num_layers));
  for (int64_t i = 0; i < cfg.num_layers; ++i)
    layers[size_t(i)].declare(d.scope("layers." + std::to_string(i)), cfg, shape_only);
  root.param("transformer.lm_head.weight", &embed_tokens.weight, {cfg.vocab_size(), H});
  declared_ = true;
}

void SkeletonDecoder::check_declared(const char* where) const {
  PUP_CHECK(declared_, where, "used before declare()");
}

int64_t SkeletonDecoder::slot_of(int64_t token, int64_t t) const {
  if (token == cfg_.bos_id || token == cfg_.eos_id || token == cfg_.pad_id) return token;
  return py_mod(t - 2, cfg_.tokens_per_group) + 3;
}

int64_t SkeletonDecoder::tape_row_of(int64_t t) const {
  if (!cfg_.indicators) return -1;
  const int64_t k = t - 2;
  if (k < 0 || k >= cfg_.tape_tokens()) return -1;
  return 1 + k / cfg_.tokens_per_group;
}

Tensor SkeletonDecoder::encode_feature(const Tensor& shape_embed, const Tensor& latents) const {
  const char* where = "SkeletonDecoder::encode_feature";
  check_declared(where);
  PUP_CHECK(shape_embed.defined() && latents.defined() && shape_embed.dim() + 1 == latents.dim() &&
                (latents.dim() == 2 || latents.dim() == 3) && shape_embed.size(-1) == cfg_.cond_dim &&
                latents.size(-1) == cfg_.cond_dim && latents.size(-2) + 1 == cfg_.cond_length,
            where, "inputs: got shape_embed ", shape_embed.defined() ? shape_embed.str() : "undefined",
            " and latents ", latents.defined() ? latents.str() : "undefined", ", expected [B?, ", cfg_.cond_dim,
            "] and [B?, ", cfg_.cond_length - 1, ", ", cfg_.cond_dim, "]");
  if (latents.dim() == 3)
    PUP_CHECK(shape_embed.size(0) == latents.size(0), where, "batch: got ", shape_embed.size(0), " and ",
              latents.size(0), ", expected equal");
  return concat({unsqueeze(cond_head_proj(shape_embed), -2), cond_proj(latents)}, -2);
}

Tensor SkeletonDecoder::prefix_embeds(const Tensor& shape_embed, const Tensor& latents) const {
  Tensor f = encode_feature(shape_embed, latents);
  if (!cfg_.indicators) return f;
  return add(f, select(select(target_aware_pos_embed, 0, 0), 0, 0));
}

Tensor SkeletonDecoder::prefix_inputs(const Tensor& prefix) const {
  const char* where = "SkeletonDecoder::prefix_inputs";
  check_declared(where);
  Tensor p = batched3(prefix, 2, where, "prefix");
  PUP_CHECK(p.size(1) == cfg_.cond_length && p.size(2) == cfg_.hidden_size, where, "prefix shape: got ",
            prefix.str(), ", expected [B?, ", cfg_.cond_length, ", ", cfg_.hidden_size, "]");
  PUP_CHECK(p.dtype() == embed_tokens.weight.dtype(), where, "prefix dtype: got ", dtype_name(p.dtype()),
            ", expected the weights' ", dtype_name(embed_tokens.weight.dtype()));
  Tensor h = add(add(p, select(cond_embed.weight, 0, 0)), narrow(embed_positions.weight, 0, 2, cfg_.cond_length));
  return prefix.dim() == 2 ? squeeze(h, 0) : h;
}

Tensor SkeletonDecoder::token_inputs(const Tensor& tokens, int64_t first_t, bool token_indicators) const {
  const char* where = "SkeletonDecoder::token_inputs";
  check_declared(where);
  PUP_CHECK(tokens.defined() && (tokens.dim() == 1 || tokens.dim() == 2) && tokens.dtype() == DType::I64, where,
            "tokens: got ", tokens.defined() ? tokens.str() : std::string("undefined"), ", expected i64 [T] or [B, T]");
  Tensor tk = tokens.dim() == 2 ? tokens : unsqueeze(tokens, 0);
  const int64_t B = tk.size(0), T = tk.size(1), H = cfg_.hidden_size;
  PUP_CHECK(first_t >= 1 && first_t + T - 1 <= cfg_.generate_length(), where, "token numbers: got ", first_t,
            "..", first_t + T - 1, ", expected within 1..", cfg_.generate_length());
  std::vector<int64_t> ids = tk.contiguous().to_vector<int64_t>();
  std::vector<int64_t> slots(ids.size());
  std::vector<int64_t> tape_idx(static_cast<size_t>(T));
  for (int64_t b = 0; b < B; ++b)
    for (int64_t i = 0; i < T; ++i) {
      int64_t v = ids[size_t(b * T + i)];
      PUP_CHECK(v >= 0 && v < cfg_.vocab_size(), where, "token ", i, " of sequence ", b, ": got ", v,
                ", expected in [0, ", cfg_.vocab_size(), ")");
      slots[size_t(b * T + i)] = slot_of(v, first_t + i);
    }
  const bool use_tape = cfg_.indicators && token_indicators;
  for (int64_t i = 0; i < T; ++i) {
    int64_t r = use_tape ? tape_row_of(first_t + i) : -1;
    tape_idx[size_t(i)] = r < 0 ? cfg_.max_groups : r;  // the appended zero row means "none"
  }
  // Summation order of the reference: ((tokens + tape) + slots) + cond_embed[1] + positions.
  Tensor h = embedding(embed_tokens.weight, tk);
  if (use_tape) {
    Tensor table = concat({select(target_aware_pos_embed, 0, 0), zeros({1, H}, h.dtype())}, 0);
    h = add(h, embedding(table, from_vector<int64_t>(tape_idx, {T})));
  }
  h = add(h, embedding(token_embed_positions.weight, from_vector<int64_t>(slots, {B, T})));
  h = add(h, select(cond_embed.weight, 0, 1));
  h = add(h, narrow(embed_positions.weight, 0, cfg_.cond_length + first_t + 1, T));
  return tokens.dim() == 1 ? squeeze(h, 0) : h;
}

Tensor SkeletonDecoder::layer_forward(const OPTDecoderLayer& l, const Tensor& h, KVCache* cache,
                                      int64_t index) const {
  const int64_t B = h.size(0), S = h.size(1), nh = cfg_.num_heads, D = cfg_.head_dim(), H = cfg_.hidden_size;
  auto heads = [&](const Tensor& x) { return permute(reshape(x, {B, S, nh, D}), {0, 2, 1, 3}); };
  Tensor q = heads(l.q_proj(h)), k = heads(l.k_proj(h)), v = heads(l.v_proj(h));
  Tensor a;
  if (cache) {
    cache->append(index, k, v);
    a = cache->attend(index, q);
  } else {
    a = attention(q, k, v, Tensor(), Tensor(), Tensor(), true);
  }
  a = l.out_proj(reshape(permute(a, {0, 2, 1, 3}), {B, S, H}));
  Tensor x = l.self_attn_layer_norm(add(h, a));
  Tensor f = l.fc2(relu(l.fc1(x)));
  return l.final_layer_norm(add(x, f));
}

Tensor SkeletonDecoder::run_layers(const Tensor& h0) const {
  const char* where = "SkeletonDecoder::run_layers";
  check_declared(where);
  Tensor h = batched3(h0, 2, where, "inputs");
  PUP_CHECK(h.size(2) == cfg_.hidden_size, where, "inputs: got ", h0.str(), ", expected width ", cfg_.hidden_size);
  for (const auto& l : layers) h = layer_forward(l, h, nullptr, 0);
  return h0.dim() == 2 ? squeeze(h, 0) : h;
}

Tensor SkeletonDecoder::logits(const Tensor& hidden) const {
  check_declared("SkeletonDecoder::logits");
  return linear(hidden, embed_tokens.weight);
}

Tensor SkeletonDecoder::forward(const Tensor& prefix, const Tensor& tokens, bool token_indicators) const {
  const char* where = "SkeletonDecoder::forward";
  check_declared(where);
  PUP_CHECK(prefix.defined() && tokens.defined() && prefix.dim() == tokens.dim() + 1, where, "inputs: got prefix ",
            prefix.defined() ? prefix.str() : "undefined", " and tokens ", tokens.defined() ? tokens.str() : "undefined",
            ", expected [P, H] with [T] or [B, P, H] with [B, T]");
  if (tokens.dim() == 2)
    PUP_CHECK(prefix.size(0) == tokens.size(0), where, "batch: got ", prefix.size(0), " and ", tokens.size(0),
              ", expected equal");
  Tensor h0 = prefix_inputs(prefix);
  if (tokens.size(-1) > 0) h0 = concat({h0, token_inputs(tokens, 1, token_indicators)}, -2);
  return logits(run_layers(h0));
}

// ---------------------------------------------------------------- session

namespace {
// Checked before the session sizes its cache from the configuration.
const SkeletonDecoder* declared(const SkeletonDecoder& d) {
  PUP_CHECK(d.layers.size() > 0, "SkeletonDecoderSession", "decoder used before declare()");
  return &d;
}
}  // namespace

SkeletonDecoderSession::SkeletonDecoderSession(const SkeletonDecoder& decoder, bool token_indicators)
    : dec_(declared(decoder)),
      cfg_(decoder.config()),
      indicators_(token_indicators && decoder.config().indicators),
      cache_(decoder.config().num_layers, 1, decoder.config().num_heads, decoder.config().max_length(),
             decoder.config().head_dim()) {
  const char* where = "SkeletonDecoderSession";
  const int64_t H = cfg_.hidden_size, nh = cfg_.num_heads, D = cfg_.head_dim();
  auto ptr = [&](const Tensor& t, const char* name) -> const float* {
    PUP_CHECK(t.defined() && t.dtype() == DType::F32, where, name, ": got ", t.defined() ? t.str() : "undefined",
              ", expected f32 weights (bind with convert_float)");
    Tensor c = t.contiguous();
    keep_.push_back(c);
    return c.data<float>();
  };
  emb_ = ptr(decoder.embed_tokens.weight, "embed_tokens");
  pos_ = ptr(decoder.embed_positions.weight, "embed_positions");
  slot_ = ptr(decoder.token_embed_positions.weight, "token_embed_positions");
  cond_ = ptr(decoder.cond_embed.weight, "cond_embed");
  if (cfg_.indicators) tape_ = ptr(decoder.target_aware_pos_embed, "target_aware_pos_embed");
  for (const auto& l : decoder.layers) {
    LayerWeights w{};
    w.wq = ptr(l.q_proj.weight, "q_proj");
    w.bq = ptr(l.q_proj.bias, "q_proj");
    w.wk = ptr(l.k_proj.weight, "k_proj");
    w.bk = ptr(l.k_proj.bias, "k_proj");
    w.wv = ptr(l.v_proj.weight, "v_proj");
    w.bv = ptr(l.v_proj.bias, "v_proj");
    w.wo = ptr(l.out_proj.weight, "out_proj");
    w.bo = ptr(l.out_proj.bias, "out_proj");
    w.ln1w = ptr(l.self_attn_layer_norm.weight, "self_attn_layer_norm");
    w.ln1b = ptr(l.self_attn_layer_norm.bias, "self_attn_layer_norm");
    w.w1 = ptr(l.fc1.weight, "fc1");
    w.b1 = ptr(l.fc1.bias, "fc1");
    w.w2 = ptr(l.fc2.weight, "fc2");
    w.b2 = ptr(l.fc2.bias, "fc2");
    w.ln2w = ptr(l.final_layer_norm.weight, "final_layer_norm");
    w.ln2b = ptr(l.final_layer_norm.bias, "final_layer_norm");
    w.q = &l.q_proj;
    w.k = &l.k_proj;
    w.v = &l.v_proj;
    w.o = &l.out_proj;
    w.f1 = &l.fc1;
    w.f2 = &l.fc2;
    lw_.push_back(w);
  }
  // The cache storage never moves (allocated once for every layer), so its per-layer base
  // pointers are fixed for the session's life.
  for (int64_t l = 0; l < cfg_.num_layers; ++l) {
    Tensor kl = cache_.keys(l), vl = cache_.values(l);
    PUP_CHECK(kl.strides()[3] == 1 && kl.strides()[2] == D && kl.strides()[1] == cache_.max_len() * D, where,
              "KV cache layout: got strides ", shape_str(kl.strides()), ", expected [*, max_len*D, D, 1]");
    kbase_.push_back(static_cast<float*>(kl.raw_data()));
    vbase_.push_back(static_cast<float*>(vl.raw_data()));
  }
  h_.assign(size_t(H), 0.f);
  x_.assign(size_t(H), 0.f);
  q_.assign(size_t(H), 0.f);
  k_.assign(size_t(H), 0.f);
  v_.assign(size_t(H), 0.f);
  att_.assign(size_t(H), 0.f);
  ffn_.assign(size_t(cfg_.ffn_dim), 0.f);
  scores_.assign(size_t(nh * cache_.max_len()), 0.f);
  logits_.assign(size_t(cfg_.vocab_size()), 0.f);
  k_view_ = from_blob(k_.data(), {1, nh, 1, D}, DType::F32);
  v_view_ = from_blob(v_.data(), {1, nh, 1, D}, DType::F32);
}

int64_t SkeletonDecoderSession::capacity() const {
  return prefilled_ ? cfg_.generate_length() - fed_ : 0;
}

void SkeletonDecoderSession::check_step(int64_t token, const char* where) const {
  PUP_CHECK(prefilled_, where, "step before prefill()");
  PUP_CHECK(token >= 0 && token < cfg_.vocab_size(), where, "token: got ", token, ", expected in [0, ",
            cfg_.vocab_size(), ")");
  PUP_CHECK(capacity() > 0, where, "sequence full: ", fed_, " generated tokens fed, expected at most ",
            cfg_.generate_length());
}

void SkeletonDecoderSession::finish_logits(const Tensor& hidden_row) {
  Tensor hr = hidden_row.contiguous();
  std::copy(hr.data<float>(), hr.data<float>() + cfg_.hidden_size, h_.begin());
  Tensor lg = dec_->logits(hr).contiguous();
  std::copy(lg.data<float>(), lg.data<float>() + cfg_.vocab_size(), logits_.begin());
}

std::span<const float> SkeletonDecoderSession::prefill(const Tensor& prefix) {
  NoGrad ng;
  cache_.reset();
  fed_ = 0;
  prefilled_ = false;
  Tensor h = dec_->prefix_inputs(prefix.dim() == 2 ? unsqueeze(prefix, 0) : prefix);
  PUP_CHECK(h.size(0) == 1, "SkeletonDecoderSession::prefill", "batch: got ", h.size(0), ", expected 1");
  for (int64_t l = 0; l < cfg_.num_layers; ++l) h = dec_->layer_forward(dec_->layers[size_t(l)], h, &cache_, l);
  finish_logits(select(select(h, 0, 0), 0, cfg_.cond_length - 1));
  prefilled_ = true;
  return last_logits();
}

std::span<const float> SkeletonDecoderSession::step_reference(int64_t token) {
  check_step(token, "SkeletonDecoderSession::step_reference");
  NoGrad ng;
  const int64_t t = fed_ + 1;
  Tensor h = dec_->token_inputs(from_vector<int64_t>({token}, {1, 1}), t, indicators_);
  for (int64_t l = 0; l < cfg_.num_layers; ++l) h = dec_->layer_forward(dec_->layers[size_t(l)], h, &cache_, l);
  finish_logits(select(select(h, 0, 0), 0, 0));
  fed_ = t;
  return last_logits();
}

void SkeletonDecoderSession::token_input_row(int64_t token, int64_t t, float* out) const {
  const int64_t H = cfg_.hidden_size;
  const float* e = emb_ + token * H;
  const float* s = slot_ + dec_->slot_of(token, t) * H;
  const float* c = cond_ + H;  // cond_embed[1]
  const float* p = pos_ + (cfg_.cond_length + t + 1) * H;
  const int64_t r = indicators_ ? dec_->tape_row_of(t) : -1;
  if (r >= 0) {
    const float* tp = tape_ + r * H;
    for (int64_t i = 0; i < H; ++i) out[i] = (((e[i] + tp[i]) + s[i]) + c[i]) + p[i];
  } else {
    for (int64_t i = 0; i < H; ++i) out[i] = ((e[i] + s[i]) + c[i]) + p[i];
  }
}

std::span<const float> SkeletonDecoderSession::step(int64_t token) {
  check_step(token, "SkeletonDecoderSession::step");
  const int64_t t = fed_ + 1;
  const int64_t H = cfg_.hidden_size, F = cfg_.ffn_dim, nh = cfg_.num_heads, D = cfg_.head_dim();
  const int64_t maxlen = cache_.max_len();
  const double eps = cfg_.layer_norm_eps;
  const float scale = float(1.0 / std::sqrt(double(D)));
  float* h = h_.data();
  token_input_row(token, t, h);
  for (int64_t l = 0; l < cfg_.num_layers; ++l) {
    const LayerWeights& w = lw_[size_t(l)];
    project(*w.q, w.wq, w.bq, h, q_.data(), H, H);
    project(*w.k, w.wk, w.bk, h, k_.data(), H, H);
    project(*w.v, w.wv, w.bv, h, v_.data(), H, H);
    cache_.append(l, k_view_, v_view_);
    const int64_t L = cache_.length(l);
    const float* kb = kbase_[size_t(l)];
    const float* vb = vbase_[size_t(l)];
    // One query against every cached position (all visible: the query is the newest position).
#pragma omp parallel for schedule(static) if (L * H > (1 << 15))
    for (int64_t hd = 0; hd < nh; ++hd) {
      const float* q = q_.data() + hd * D;
      const float* kh = kb + hd * maxlen * D;
      const float* vh = vb + hd * maxlen * D;
      float* sc = scores_.data() + hd * maxlen;
      // Nested inside the head loop these GEMMs run single-threaded.
      kernels::gemm(false, true, 1, L, D, scale, q, D, kh, D, 0.f, sc, L);
      float m = -INFINITY;
      for (int64_t j = 0; j < L; ++j) m = std::max(m, sc[j]);
      float z = 0.f;
      for (int64_t j = 0; j < L; ++j) {
        sc[j] = std::exp(sc[j] - m);
        z += sc[j];
      }
      const float inv = 1.f / z;
      for (int64_t j = 0; j < L; ++j) sc[j] *= inv;
      kernels::gemm(false, false, 1, D, L, 1.f, sc, L, vh, D, 0.f, att_.data() + hd * D, D);
    }
    project(*w.o, w.wo, w.bo, att_.data(), x_.data(), H, H);
    for (int64_t i = 0; i < H; ++i) x_[size_t(i)] += h[i];
    layer_norm_row(x_.data(), w.ln1w, w.ln1b, h, H, eps);
    project(*w.f1, w.w1, w.b1, h, ffn_.data(), F, H);
    for (int64_t i = 0; i < F; ++i) ffn_[size_t(i)] = std::max(ffn_[size_t(i)], 0.f);
    project(*w.f2, w.w2, w.b2, ffn_.data(), x_.data(), H, F);
    for (int64_t i = 0; i < H; ++i) x_[size_t(i)] += h[i];
    layer_norm_row(x_.data(), w.ln2w, w.ln2b, h, H, eps);
  }
  gemv(emb_, nullptr, h, logits_.data(), cfg_.vocab_size(), H);
  fed_ = t;
  return last_logits();
}

}  // namespace pup::nn
