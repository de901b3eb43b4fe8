#pragma once
// Michelangelo shape encoder ("shapevae-256", AlignedShapeLatentPerceiver) as Puppeteer uses it:
// the skeleton generator takes its head token and decoded latents as the decoder prefix, the
// skinning network uses the same 257 vectors as attention context. Both checkpoints carry a full
// copy under "point_encoder.model.*", so the encoder declares into a caller-given scope.
//
//   surface [B,N,6] = xyz | normal
//   fourier(xyz) (51) | normal (3) -> input_proj -> data [B,N,W]
//   257 learned queries -> cross block (queries attend to data) -> encoder self blocks -> ln_post
//   token 0 = shape_embed; tokens 1.. -> pre_kl, KL mode (first embed_dim channels), post_kl,
//   decoder self blocks (no final LayerNorm) = latents
//
// Attention layouts follow the reference exactly: c_qkv output viewed per head as [q|k|v] and
// c_kv as [k|v] (interleaved per head, not [Q_all|K_all|V_all]). The reference scales q and k by
// d^-1/4 each; one scale of d^-1/2 on q k^T is the same product.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "core/tensor_map.h"
#include "nn/layers.h"
#include "nn/module.h"

namespace pup::nn {

// Defaults are the official shapevae-256 values.
struct MichelangeloConfig {
  int64_t num_latents = 256;  // the queries are num_latents + 1 (head token first)
  int64_t embed_dim = 64;     // KL latent channels
  int64_t point_feats = 3;    // normals appended after the Fourier features
  int64_t num_freqs = 8;
  bool include_pi = false;
  int64_t heads = 12;
  int64_t width = 768;
  int64_t num_encoder_layers = 8;
  int64_t num_decoder_layers = 16;
  bool use_ln_post = true;
  bool qkv_bias = false;
  double layernorm_eps = 1e-5;
  int64_t projection_dim = 768;  // shape_projection [width, projection_dim]: stored, never applied
  int64_t mlp_ratio = 4;         // c_fc width = mlp_ratio * width

  int64_t num_queries() const { return num_latents + 1; }
  int64_t head_dim() const { return width / heads; }
  int64_t fourier_dim() const { return 3 * (2 * num_freqs + 1); }
  int64_t input_dim() const { return fourier_dim() + point_feats; }
  void validate() const;  // throws naming the first inconsistent field
};

// Fields named as in the fixtures' config.json / safetensors metadata ("width", "heads",
// "include_pi" = "true"/"false", ...); absent keys keep `base`'s values, unknown keys are ignored.
MichelangeloConfig michelangelo_config_from_strings(const std::map<std::string, std::string>& kv,
                                                    const MichelangeloConfig& base = {});
// Everything the tensor shapes determine (width, latents, embed_dim, input features, layer counts,
// qkv_bias, ln_post, mlp_ratio, projection_dim) read from a checkpoint whose encoder sits under
// `prefix` ("point_encoder"); heads, num_freqs and eps come from `base`, and the input width
// must leave room for base's Fourier features. Throws naming the missing or inconsistent tensor.
MichelangeloConfig michelangelo_config_from_weights(const TensorMap& weights, const std::string& prefix,
                                                    const MichelangeloConfig& base = {});

// Michelangelo's FourierEmbedder with include_input: [x, sin(x_d f_k), cos(x_d f_k)] with the
// sin/cos blocks dim-major (x f_0..x f_{F-1}, y f_0, ...), f_k = 2^k (times pi if include_pi).
// The frequencies are a non-persistent buffer in the reference, so nothing is registered.
class FourierEmbedder {
 public:
  explicit FourierEmbedder(int64_t num_freqs = 8, bool include_pi = false, int64_t input_dim = 3);
  int64_t out_dim() const { return input_dim_ * (2 * num_freqs_ + 1); }
  Tensor operator()(const Tensor& x) const;  // [..., input_dim] -> [..., out_dim]; f32/f64, differentiable
  const std::vector<double>& frequencies() const { return freqs_; }

 private:
  int64_t num_freqs_, input_dim_;
  std::vector<double> freqs_;
};

// Multi-head attention on the reference's packed projections.
// qkv [B,T,H*3D] (per head q|k|v) -> [B,T,H*D].
Tensor michelangelo_self_attention(const Tensor& qkv, int64_t heads);
// q [B,T,H*D], kv [B,S,H*2D] (per head k|v) -> [B,T,H*D].
Tensor michelangelo_cross_attention(const Tensor& q, const Tensor& kv, int64_t heads);

// Every declare() takes `shape_only`: the slots then start as zero-stride views of one zero instead
// of zero-filled storage, so a full-size model can list its names and shapes (key-manifest checks)
// without touching 740 MB. The values are still zeros, and bind() replaces them as usual.

// c_fc -> exact GELU -> c_proj.
struct MichelangeloMLP {
  Linear c_fc, c_proj;
  void declare(const ParamScope& s, int64_t width, int64_t hidden, bool shape_only = false);
  Tensor operator()(const Tensor& x) const;
};

// ResidualCrossAttentionBlock: x += c_proj(MHA(c_q(ln_1 x), c_kv(ln_2 data))); x += mlp(ln_3 x).
struct MichelangeloCrossBlock {
  LayerNorm ln_1, ln_2, ln_3;
  Linear c_q, c_kv, c_proj;  // registered as attn.c_q / attn.c_kv / attn.c_proj
  MichelangeloMLP mlp;
  int64_t heads = 0;
  void declare(const ParamScope& s, const MichelangeloConfig& cfg, bool shape_only = false);
  Tensor operator()(const Tensor& x, const Tensor& data) const;
};

// ResidualAttentionBlock: x += c_proj(Attn(c_qkv(ln_1 x))); x += mlp(ln_2 x).
struct MichelangeloSelfBlock {
  LayerNorm ln_1, ln_2;
  Linear c_qkv, c_proj;  // registered as attn.c_qkv / attn.c_proj
  MichelangeloMLP mlp;
  int64_t heads = 0;
  void declare(const ParamScope& s, const MichelangeloConfig& cfg, bool shape_only = false);
  Tensor operator()(const Tensor& x) const;
};

// "resblocks.{i}.*" under the given scope.
struct MichelangeloTransformer {
  std::vector<MichelangeloSelfBlock> resblocks;  // sized once in declare, never resized after
  void declare(const ParamScope& s, const MichelangeloConfig& cfg, int64_t layers, bool shape_only = false);
  Tensor operator()(const Tensor& x) const;
};

struct MichelangeloOutput {
  Tensor shape_embed;  // [B, W]   head token after ln_post (shape_projection not applied)
  Tensor latents;      // [B, L, W] to_shape_latents(raw_latents): the decoded latents
  Tensor raw_latents;  // [B, L, W] encoder tokens 1..L after ln_post
  // [B, L+1, W] = [shape_embed, latents]: the context the skeleton prefix and skinning blocks use.
  Tensor context() const;
};

class MichelangeloEncoder {
 public:
  // `s` is the scope holding "model.shape_model.*" and "model.shape_projection", e.g.
  // registry.scope("point_encoder"). The occupancy head (geo_decoder) and shape_projection are
  // registered because the checkpoints hold them, but no forward here uses them.
  void declare(const ParamScope& s, const MichelangeloConfig& cfg, bool shape_only = false);
  const MichelangeloConfig& config() const { return cfg_; }

  // The steps of encode(), public for the golden tests and for callers that need one stage.
  Tensor point_features(const Tensor& surface) const;  // [B,N,6] -> [fourier, normal] [B,N,54]
  Tensor embed_points(const Tensor& surface) const;    // input_proj output [B,N,W]
  Tensor encode_tokens(const Tensor& surface) const;   // encode_latents: [B,L+1,W] after ln_post
  Tensor kl_moments(const Tensor& raw_latents) const;  // pre_kl: [B,L,2E] = [mean | logvar]
  Tensor to_shape_latents(const Tensor& raw_latents) const;  // mode -> post_kl -> transformer

  // The whole encoder under NoGrad (it is frozen in every Puppeteer use).
  MichelangeloOutput encode(const Tensor& surface) const;

  FourierEmbedder fourier{8, false, 3};
  Tensor query;  // [L+1, W]
  Linear input_proj;
  MichelangeloCrossBlock cross_attn;
  MichelangeloTransformer self_attn;  // encoder.self_attn
  LayerNorm ln_post;
  Linear pre_kl, post_kl;
  MichelangeloTransformer transformer;  // shape_model.transformer (latent decoder)

  // Stored in the checkpoints, unused by the encoder.
  Tensor shape_projection;
  struct GeoDecoder {
    Linear query_proj;
    MichelangeloCrossBlock cross_attn_decoder;
    LayerNorm ln_post;
    Linear output_proj;
  } geo_decoder;

 private:
  void check_surface(const Tensor& surface) const;
  MichelangeloConfig cfg_;
};

// A stand-alone encoder owning its registry (tests, benchmarks, tools). Not movable: the
// registry points into it.
class MichelangeloModel {
 public:
  explicit MichelangeloModel(const MichelangeloConfig& cfg = {}, const std::string& prefix = "point_encoder",
                             bool shape_only = false);
  MichelangeloModel(const MichelangeloModel&) = delete;
  MichelangeloModel& operator=(const MichelangeloModel&) = delete;

  ParamRegistry registry{"MichelangeloEncoder"};
  MichelangeloEncoder encoder;
};

}  // namespace pup::nn
