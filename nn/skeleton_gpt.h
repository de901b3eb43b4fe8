#pragma once
// SkeletonGPT as the official skeleton checkpoints hold it: the Michelangelo shape encoder under
// "point_encoder.*" and the skeleton decoder (cond projections, indicators, OPT decoder) in one
// registry, so one bind() checks a whole `pkg["model"]` state_dict. Inference only: the encoder
// turns the normalised point cloud into the decoder's prefix (spec 2.3).
#include "core/tensor_map.h"
#include "nn/michelangelo.h"
#include "nn/module.h"
#include "nn/skeleton_decoder.h"

namespace pup::nn {

struct SkeletonGPTConfig {
  MichelangeloConfig encoder;     // official shapevae-256 by default
  SkeletonDecoderConfig decoder;  // official joint-token decoder by default

  static SkeletonGPTConfig joint_token();      // puppeteer_skeleton_w_diverse_pose.pth
  static SkeletonGPTConfig bone_token();       // puppeteer_skeleton_w_diverse_pose_bone_token.pth
  static SkeletonGPTConfig magicarticulate();  // MagicArticulate's hierarchical checkpoint
  // Both halves from a checkpoint's shapes (see the two from_weights); heads and flags the shapes
  // cannot tell come from `base`.
  static SkeletonGPTConfig from_weights(const TensorMap& weights, const SkeletonGPTConfig& base);
  static SkeletonGPTConfig from_weights(const TensorMap& weights);
  // The decoder's prefix must be the encoder's tokens: cond_length = queries, cond_dim = width.
  void validate() const;
};

class SkeletonGPT {
 public:
  explicit SkeletonGPT(const SkeletonGPTConfig& cfg = {}, bool shape_only = false);
  SkeletonGPT(const SkeletonGPT&) = delete;
  SkeletonGPT& operator=(const SkeletonGPT&) = delete;

  const SkeletonGPTConfig& config() const { return cfg_; }
  // pc_normal [N, 6] or [B, N, 6]: the demo Dataset's cloud (xyz in +-0.9995, unit normals) ->
  // prefix_embeds [B?, cond_length, hidden], under NoGrad.
  Tensor prefix_embeds(const Tensor& pc_normal) const;

  ParamRegistry registry{"SkeletonGPT"};
  MichelangeloEncoder encoder;
  SkeletonDecoder decoder;

 private:
  SkeletonGPTConfig cfg_;
};

}  // namespace pup::nn
