#pragma once
// The skeleton decoder of Puppeteer's SkeletonGPT: an OPT-350M-configured causal transformer with
// the reference's custom input embeddings (spec 2.3-2.5).
//
//   post-LN layers:  h = LN(h + out_proj(attn(q_proj h, k_proj h, v_proj h)));  h = LN(h + fc2 relu fc1 h)
//   no project_in/out, no final decoder LayerNorm, logits = h . embed_tokens^T (tied lm_head)
//   causal attention everywhere, including inside the prefix of shape tokens
//
// Inputs of layer 0 (P = cond_length prefix rows, positions 0-based, embed_positions row = pos + 2):
//   prefix row i:     prefix_embeds[i] + cond_embed[0] + embed_positions[i + 2]
//                     (prefix_embeds = [cond_head_proj(shape_embed); cond_proj(latents)] + tape[0])
//   generated token t (t = 1 is the model's own first prediction, normally <bos>) with id v, fed at
//   position P + t - 1:
//                     embed_tokens[v] + tape_t + token_embed_positions[s_t] + cond_embed[1]
//                     + embed_positions[P + t + 1]
//     s_t = v for the special ids 0/1/2, else ((t - 2) mod G) + 3 (Python modulo: t = 1 -> G + 2)
//     tape_t = tape[1 + (t - 2) / G] while 0 <= t - 2 < (max_groups - 1) G, else nothing
// with G tokens per group (4 joint-token, 6 bone-token) and tape = target_aware_pos_embed[0].
//
// Two forwards share the weights: forward() runs a whole teacher-forced sequence through the tensor
// ops (differentiable, batched; for training and for checking the incremental path), and
// SkeletonDecoderSession runs the prefix once and then one token at a time against a KV cache, with
// every buffer allocated when the session is made.
#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <vector>

#include "core/kv_cache.h"
#include "core/tensor.h"
#include "core/tensor_map.h"
#include "nn/layers.h"
#include "nn/module.h"

namespace pup::nn {

// Defaults are the official Puppeteer joint-token checkpoint (puppeteer_skeleton_w_diverse_pose.pth).
struct SkeletonDecoderConfig {
  int64_t hidden_size = 1024;
  int64_t num_heads = 16;
  int64_t num_layers = 24;
  int64_t ffn_dim = 4096;
  int64_t n_discrete = 128;   // coordinate bins; vocabulary = n_discrete + 3 (bos, eos, pad)
  int64_t cond_length = 257;  // prefix rows: the shape head token + 256 latents
  int64_t cond_dim = 768;     // width of the shape encoder's tokens
  int64_t tokens_per_group = 4;  // 4: joint tokens (x, y, z, parent); 6: bone tokens (xyz, xyz)
  int64_t max_groups = 101;      // joints (joint-token: n_max_bones + 1) or bones
  bool indicators = true;        // target-aware indicators (seq_shuffle): target_aware_pos_embed
  double layer_norm_eps = 1e-5;
  int64_t bos_id = 0, eos_id = 1, pad_id = 2;

  // Official variants.
  static SkeletonDecoderConfig joint_token();      // Puppeteer, joint tokens, indicators
  static SkeletonDecoderConfig bone_token();       // Puppeteer bone-token sibling
  static SkeletonDecoderConfig magicarticulate();  // MagicArticulate: bone tokens, no indicators

  bool joint_token_layout() const { return tokens_per_group == 4; }
  int64_t vocab_size() const { return n_discrete + 3; }
  int64_t head_dim() const { return hidden_size / num_heads; }
  int64_t max_length() const { return max_groups * tokens_per_group + 2 + cond_length; }  // 663 / 859
  int64_t generate_length() const { return max_length() - cond_length; }                // 406 / 602
  int64_t position_rows() const { return max_length() + 2; }                             // OPT offset
  int64_t slot_rows() const { return tokens_per_group + 3; }
  // Generated tokens that receive an indicator (t - 2 in [0, tape_tokens())).
  int64_t tape_tokens() const { return (max_groups - 1) * tokens_per_group; }
  void validate() const;  // throws naming the first inconsistent field

  // Keys as in the fixtures' config.json ("hidden_size", "num_attention_heads", "num_hidden_layers",
  // "ffn_dim", "n_discrete_size", "cond_length", "cond_dim", "bone_per_token", "n_max_joints" or
  // "n_max_bones" (the group count as the model sees it), "seq_shuffle", "layer_norm_eps");
  // absent keys keep `base`'s values, unknown keys are ignored. "vocab_size" is checked, not set.
  static SkeletonDecoderConfig from_strings(const std::map<std::string, std::string>& kv,
                                            const SkeletonDecoderConfig& base);
  static SkeletonDecoderConfig from_strings(const std::map<std::string, std::string>& kv);
  // Everything the checkpoint's shapes determine: width, layers, ffn, vocabulary, cond_dim, the
  // group size (slot table rows - 3), indicators (target_aware_pos_embed present), max_groups and
  // cond_length (from the tape and position table; without a tape cond_length comes from `base`).
  // num_heads and the epsilon come from `base`. Throws naming the missing or inconsistent tensor.
  static SkeletonDecoderConfig from_weights(const TensorMap& weights, const SkeletonDecoderConfig& base);
  static SkeletonDecoderConfig from_weights(const TensorMap& weights);
};

// HF OPTDecoderLayer, post-LayerNorm branch (do_layer_norm_before = False).
struct OPTDecoderLayer {
  Linear q_proj, k_proj, v_proj, out_proj;  // registered under self_attn.*
  LayerNorm self_attn_layer_norm;
  Linear fc1, fc2;
  LayerNorm final_layer_norm;
  void declare(const ParamScope& s, const SkeletonDecoderConfig& cfg, bool shape_only);
};

// Registry slots point into the decoder: construct it in its final place (not copyable).
class SkeletonDecoder {
 public:
  SkeletonDecoder() = default;
  SkeletonDecoder(const SkeletonDecoder&) = delete;
  SkeletonDecoder& operator=(const SkeletonDecoder&) = delete;

  // Registers the decoder's part of the SkeletonGPT state_dict under `root` (normally the
  // registry's top level): target_aware_pos_embed, cond_head_proj.*, cond_proj.*,
  // transformer.model.decoder.*, and transformer.lm_head.weight tied to embed_tokens.
  // shape_only: large slots hold stride-0 placeholders (registry/manifest checks without memory).
  void declare(const ParamScope& root, const SkeletonDecoderConfig& cfg, bool shape_only = false);
  const SkeletonDecoderConfig& config() const { return cfg_; }

  // Shape tokens -> decoder width: [cond_head_proj(shape_embed); cond_proj(latents)].
  // shape_embed [Wc] or [B, Wc], latents [L, Wc] or [B, L, Wc] -> [L+1, H] or [B, L+1, H].
  Tensor encode_feature(const Tensor& shape_embed, const Tensor& latents) const;
  // encode_feature + tape[0] on every row (when the config has indicators): the inputs_embeds the
  // reference hands to generate().
  Tensor prefix_embeds(const Tensor& shape_embed, const Tensor& latents) const;

  // Layer-0 inputs. prefix [P, H] or [B, P, H] with P = cond_length.
  Tensor prefix_inputs(const Tensor& prefix) const;
  // tokens i64 [T] or [B, T], the generated tokens number first_t .. first_t + T - 1 (1-based).
  // token_indicators = false reproduces generate() without target_pos_embed forwarding.
  Tensor token_inputs(const Tensor& tokens, int64_t first_t = 1, bool token_indicators = true) const;
  // Causal stack of all layers over layer-0 inputs [S, H] or [B, S, H] -> last hidden states.
  Tensor run_layers(const Tensor& h0) const;
  Tensor logits(const Tensor& hidden) const;  // tied lm_head

  // Teacher-forced sequence: prefix [B?, P, H] and the fed tokens [B?, T] -> logits [B?, P+T, V];
  // row P-1+k predicts generated token k+1. Differentiable in every weight and in the prefix.
  Tensor forward(const Tensor& prefix, const Tensor& tokens, bool token_indicators = true) const;

  // Per-token table lookups of the input formula, shared by both forwards.
  int64_t slot_of(int64_t token, int64_t t) const;
  int64_t tape_row_of(int64_t t) const;  // row of target_aware_pos_embed[0], or -1 for none

  Tensor target_aware_pos_embed;  // [1, max_groups, H] when indicators
  Linear cond_head_proj, cond_proj;
  Embedding embed_tokens, embed_positions, token_embed_positions, cond_embed;
  std::vector<OPTDecoderLayer> layers;  // sized once in declare, never resized after

 private:
  friend class SkeletonDecoderSession;
  // One layer on [B, S, H]; with a cache the new keys/values are appended and the queries attend
  // to everything cached (batch 1).
  Tensor layer_forward(const OPTDecoderLayer& l, const Tensor& h, KVCache* cache, int64_t index) const;
  void check_declared(const char* where) const;

  SkeletonDecoderConfig cfg_;
  bool declared_ = false;
};

// Incremental decoding of one sequence. Every buffer (KV cache, activations, logits) is allocated
// here; step() allocates no tensor storage afterwards. The decoder must outlive the session, and
// step() reads the weights bound when the session was made (make a new session after a re-bind).
class SkeletonDecoderSession {
 public:
  explicit SkeletonDecoderSession(const SkeletonDecoder& decoder, bool token_indicators = true);

  // Forgets everything, runs the prefix [P, H] (or [1, P, H]) and returns the logits predicting
  // generated token 1 (valid until the next call).
  std::span<const float> prefill(const Tensor& prefix);
  // Feeds generated token number tokens_fed() + 1 and returns the logits predicting the next one.
  std::span<const float> step(int64_t token);
  // The same step composed from tensor ops (KVCache::attend, linear, layer_norm): the naive twin
  // step() is tested against. Interchangeable with step() within one sequence.
  std::span<const float> step_reference(int64_t token);

  std::span<const float> last_logits() const { return {logits_.data(), logits_.size()}; }
  std::span<const float> last_hidden() const { return {h_.data(), h_.size()}; }
  const SkeletonDecoderConfig& config() const { return cfg_; }
  bool token_indicators() const { return indicators_; }
  int64_t tokens_fed() const { return fed_; }
  int64_t positions() const { return cache_.length(); }
  // Generated tokens that can still be fed before the position table or the cache runs out.
  int64_t capacity() const;
  const KVCache& cache() const { return cache_; }

 private:
  struct LayerWeights {
    const float *wq, *bq, *wk, *bk, *wv, *bv, *wo, *bo, *ln1w, *ln1b, *w1, *b1, *w2, *b2, *ln2w, *ln2b;
    const Linear *q, *k, *v, *o, *f1, *f2;  // for their packed bf16/int8 copies (nn::set_precision)
  };
  void check_step(int64_t token, const char* where) const;
  void token_input_row(int64_t token, int64_t t, float* out) const;
  void finish_logits(const Tensor& hidden_row);

  const SkeletonDecoder* dec_;
  SkeletonDecoderConfig cfg_;
  bool indicators_;
  KVCache cache_;
  int64_t fed_ = 0;
  bool prefilled_ = false;
  std::vector<Tensor> keep_;  // contiguous f32 weights the raw pointers read
  std::vector<LayerWeights> lw_;
  const float *emb_ = nullptr, *pos_ = nullptr, *slot_ = nullptr, *cond_ = nullptr, *tape_ = nullptr;
  std::vector<float *> kbase_, vbase_;  // cache storage of each layer, [H, max_len, D]
  std::vector<float> h_, x_, q_, k_, v_, att_, ffn_, scores_, logits_;
  Tensor k_view_, v_view_;  // [1, H, 1, D] over k_ / v_, what KVCache::append reads
};

}  // namespace pup::nn
