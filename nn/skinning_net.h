#pragma once
// Puppeteer's skinning-weight network (SkinningNetStacked) without its two frozen encoders: the
// layers the skin checkpoints hold under "scale", "skeleton_condition.*", "point_embed_pe.*",
// "proj.*" and "blocks.*". PartField ("point_embed.model.*") and Michelangelo
// ("point_encoder.model.*") live in their own classes; nn/skinning_model.h puts all three together.
//
//   P = proj(part_features) + point_embed_pe(query xyz | normal)          [B,Np,dim]
//   J = skeleton_condition(bone coords [parent xyz | own xyz])             [B,Nj,dim]
//   S = Michelangelo [head token, decoded latents]                         [B,Ns,dim]
//   blocks: (P, J) <- SkinningBlock(P, J, S, valid, graph_dist)
//   W = softmax_j((|alpha| + 1e-9) cos(P_i, J_j)) over every joint slot, padding included
//
// Padded joint slots follow the reference exactly, because they reach the output through the
// softmax over all slots: in the query-masked attentions (joint -> shape, joint -> point) the
// reference fills a padded query's whole score row with -FLT_MAX, which makes its attention
// uniform over every key; here such rows get the plain mean of the values (the engine's
// attention would output zeros for a masked query, so it is called without a query mask).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "core/tensor_map.h"
#include "nn/layers.h"
#include "nn/module.h"

namespace pup::nn {

// Defaults are the official full-size values (depth 1 is the default checkpoint).
struct SkinningConfig {
  int64_t dim = 768;
  int64_t heads = 8;
  int64_t dim_head = 64;
  int64_t ff_mult = 4;
  int64_t depth = 1;
  int64_t max_joints = 70;
  int64_t point_embed_hidden = 48;  // PointEmbed hidden_dim: 2 * 6 * (frequencies per input axis)
  int64_t part_feature_dim = 448;   // proj.0 in_features: PartField part channels
  bool use_taja = true;
  int64_t taja_bins = 10;      // graph distances 0..bins-1, larger and unreachable -> bins-1
  int64_t rel_pos_dim = 192;   // dim / 4 in the reference
  double layer_norm_eps = 1e-5;
  double scale_init = 1.0;       // alpha before loading
  double rel_pos_scale_init = 0.1;

  int64_t inner_dim() const { return heads * dim_head; }
  int64_t point_embed_freqs() const { return point_embed_hidden / 12; }
  void validate() const;  // throws naming the first inconsistent field
};

// Keys as in skinning_tiny/config.json: dim, heads, dim_head, ff_mult, depth, max_joints,
// use_TAJA ("true"/"false"), taja_bins, rel_pos_embedding_dim, point_embed_hidden_dim,
// proj_in_features (or part_feature_dim). Absent keys keep `base`'s values, unknown keys are
// ignored. rel_pos_embedding_dim follows dim / 4 unless given.
SkinningConfig skinning_config_from_strings(const std::map<std::string, std::string>& kv,
                                            const SkinningConfig& base = {});
// Everything the shapes of a skin checkpoint determine (dim, heads, dim_head, ff_mult, depth,
// TAJA presence, bins and width, PointEmbed width, proj input); max_joints and eps stay base's.
// Throws naming the missing or inconsistent tensor.
SkinningConfig skinning_config_from_weights(const TensorMap& weights, const SkinningConfig& base = {});

// ------------------------------------------------------------------ layers

// PointEmbed: x [..., 6] -> mlp([sin(x B), cos(x B), x]) with the block-diagonal basis B
// [6, 6F], column block i holding pi 2^k (k < F) for input axis i. B is a persistent buffer.
struct PointEmbed {
  Tensor basis;
  Linear mlp;
  void declare(const ParamScope& s, int64_t hidden, int64_t dim, bool shape_only = false);
  Tensor operator()(const Tensor& x) const;
  // The value the reference's constructor puts in the buffer.
  static Tensor reference_basis(int64_t hidden);
};

// PreNorm(Attention): registered as norm.*, norm_context.*, fn.to_q / fn.to_kv / fn.to_out.
struct SkinAttention {
  LayerNorm norm, norm_context;
  Linear to_q, to_kv, to_out;
  int64_t heads = 0, dim_head = 0;
  void declare(const ParamScope& s, const SkinningConfig& cfg, bool shape_only = false);
  // x [B,Lq,dim], context [B,Lk,dim] (both before their LayerNorms). query_mask / key_mask: bool
  // [B|1, L], true = real; bias [B,Lq,Lk,heads] (the reference's 'b i j h' layout) or undefined.
  // Returns to_out(attention), before the residual.
  Tensor operator()(const Tensor& x, const Tensor& context, const Tensor& query_mask = Tensor(),
                    const Tensor& key_mask = Tensor(), const Tensor& bias = Tensor()) const;
};

// PreNorm(FeedForward): norm.*, fn.net.0 (dim -> 2 mult dim), GEGLU a * gelu(g), fn.net.2.
struct SkinFeedForward {
  LayerNorm norm;
  Linear net0, net2;
  void declare(const ParamScope& s, const SkinningConfig& cfg, bool shape_only = false);
  Tensor operator()(const Tensor& x) const;  // before the residual
};

// Every intermediate of one block, named after the fixture's block<b>_* tensors.
struct SkinBlockTrace {
  Tensor taja_bias;                                   // [B,Nj,Nj,heads]
  Tensor self_attn_j_out, ff_j_out, joint_enhance;    // J1 = J + attn, J1' = J1 + ff
  Tensor cross_attn_ps_out, ff_ps_out, point_context;
  Tensor cross_attn_js_out, ff_js_out, joint_context;
  Tensor cross_attn_jp_out, ff_jp_out, joint_refine;  // joint_refine = the block's joint output
  Tensor cross_attn_pj_out, ff_pj_out, point_final;   // point_final = the block's point output
};

struct SkinningBlock {
  SkinAttention self_attn_j, cross_attn_ps, cross_attn_js, cross_attn_jp, cross_attn_pj;
  SkinFeedForward ff_j, ff_ps, ff_js, ff_jp, ff_pj;
  bool use_taja = true;
  int64_t taja_bins = 10;
  Embedding rel_pos_embedding;  // [bins, rel_pos_dim]
  Linear rel_pos_proj;          // rel_pos_dim -> heads
  Tensor rel_pos_scale;         // [1], lambda

  void declare(const ParamScope& s, const SkinningConfig& cfg, bool shape_only = false);
  // Topology-aware joint attention bias [B,Nj,Nj,heads]: with m_ij = valid_i & valid_j,
  // bin = clamp(m ? dist : 0, 0, bins - 1) (inf -> bins - 1), rel_pos_proj(embedding[bin]) * lambda,
  // and 0 where !m. valid bool [B,Nj], graph_dist [B,Nj,Nj] (f32, inf allowed, NaN rejected).
  Tensor taja_bias(const Tensor& valid, const Tensor& graph_dist) const;
  // (point [B,Np,dim], joint [B,Nj,dim]) -> (point_final, joint_refine).
  std::pair<Tensor, Tensor> operator()(const Tensor& point, const Tensor& joint, const Tensor& shape,
                                       const Tensor& valid, const Tensor& graph_dist,
                                       SkinBlockTrace* trace = nullptr) const;
};

// cos(P_i, J_j) with both L2-normalised (F.normalize, eps 1e-12): [B,Np,D] x [B,Nj,D] -> [B,Np,Nj].
Tensor skinning_cosine(const Tensor& point, const Tensor& joint);
// softmax over the last axis of (|alpha| + 1e-9) cos; alpha is the 0-d "scale" parameter.
Tensor skinning_softmax(const Tensor& cos, const Tensor& alpha);

struct SkinningTrace {
  Tensor proj_out, point_pe_out, joint_embed;  // [B,Np,dim], [B,Np,dim], [B,Nj,dim]
  std::vector<SkinBlockTrace> blocks;
  Tensor cos_scores, weights;                  // [B,Np,Nj]
};

class SkinningNet {
 public:
  // Registers under `s` (the checkpoint root scope): scale, skeleton_condition.*,
  // point_embed_pe.*, proj.{0,2}.*, blocks.{b}.*. With shape_only the slots are zero-stride
  // placeholders (names and shapes only, no memory), for key-manifest checks.
  void declare(const ParamScope& s, const SkinningConfig& cfg, bool shape_only = false);
  const SkinningConfig& config() const { return cfg_; }

  // proj(part_features) + point_embed_pe(query_points_normal): [B,Np,Fp], [B,Np,6] -> [B,Np,dim].
  Tensor point_tokens(const Tensor& part_features, const Tensor& query_points_normal,
                      SkinningTrace* trace = nullptr) const;
  Tensor joint_tokens(const Tensor& bone_coor) const;  // [B,Nj,6] -> [B,Nj,dim]

  // The network after the encoders: part_features [B,Np,Fp] (PartField), query_points_normal
  // [B,Np,6], bone_coor [B,Nj,6], shape_context [B,Ns,dim] (Michelangelo), valid bool (or 0/1
  // integer) [B,Nj], graph_dist [B,Nj,Nj]. Unbatched inputs (no leading B) are accepted
  // together. Returns the weights [B,Np,Nj] (unbatched if the inputs were). Differentiable;
  // callers run it under NoGrad for inference.
  Tensor forward(const Tensor& part_features, const Tensor& query_points_normal, const Tensor& bone_coor,
                 const Tensor& shape_context, const Tensor& valid, const Tensor& graph_dist,
                 SkinningTrace* trace = nullptr) const;

  Tensor scale;  // 0-d alpha
  PointEmbed skeleton_condition, point_embed_pe;
  Linear proj0, proj2;  // proj.0 -> SiLU -> proj.2
  std::vector<SkinningBlock> blocks;  // sized once in declare

 private:
  SkinningConfig cfg_;
};

// Valid-joint masks as the network wants them: bool from bool or any 0/1 integer / float tensor.
Tensor as_joint_mask(const Tensor& valid);

}  // namespace pup::nn
