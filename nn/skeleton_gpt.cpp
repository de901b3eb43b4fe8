#include "nn/skeleton_gpt.h"

#include "core/autograd.h"
#include "core/error.h"
#include "core/ops/view.h"

namespace pup::nn {

SkeletonGPTConfig SkeletonGPTConfig::joint_token() { return {}; }

SkeletonGPTConfig SkeletonGPTConfig::bone_token() {
  SkeletonGPTConfig c;
  c.decoder = SkeletonDecoderConfig::bone_token();
  return c;
}

SkeletonGPTConfig SkeletonGPTConfig::magicarticulate() {
  SkeletonGPTConfig c;
  c.decoder = SkeletonDecoderConfig::magicarticulate();
  return c;
}

SkeletonGPTConfig SkeletonGPTConfig::from_weights(const TensorMap& w, const SkeletonGPTConfig& base) {
  SkeletonGPTConfig c;
  c.encoder = michelangelo_config_from_weights(w, "point_encoder", base.encoder);
  SkeletonDecoderConfig d = base.decoder;
  // Without indicators the prefix length is not in the decoder's shapes; the encoder knows it.
  d.cond_length = c.encoder.num_queries();
  c.decoder = SkeletonDecoderConfig::from_weights(w, d);
  c.validate();
  return c;
}

SkeletonGPTConfig SkeletonGPTConfig::from_weights(const TensorMap& w) { return from_weights(w, SkeletonGPTConfig{}); }

void SkeletonGPTConfig::validate() const {
  encoder.validate();
  decoder.validate();
  PUP_CHECK(decoder.cond_length == encoder.num_queries() && decoder.cond_dim == encoder.width, "SkeletonGPTConfig",
            "decoder prefix: got cond_length ", decoder.cond_length, ", cond_dim ", decoder.cond_dim,
            ", expected the encoder's ", encoder.num_queries(), " tokens of width ", encoder.width);
}

SkeletonGPT::SkeletonGPT(const SkeletonGPTConfig& cfg, bool shape_only) : cfg_(cfg) {
  cfg.validate();
  encoder.declare(registry.scope("point_encoder"), cfg.encoder, shape_only);
  decoder.declare(registry.scope(""), cfg.decoder, shape_only);
}

Tensor SkeletonGPT::prefix_embeds(const Tensor& pc_normal) const {
  PUP_CHECK(pc_normal.defined() && (pc_normal.dim() == 2 || pc_normal.dim() == 3), "SkeletonGPT::prefix_embeds",
            "point cloud: got ", pc_normal.defined() ? pc_normal.str() : std::string("undefined"),
            ", expected [N, 6] or [B, N, 6]");
  NoGrad ng;
  Tensor pc = pc_normal.dim() == 2 ? unsqueeze(pc_normal, 0) : pc_normal;
  MichelangeloOutput enc = encoder.encode(pc);
  Tensor p = decoder.prefix_embeds(enc.shape_embed, enc.latents);
  return pc_normal.dim() == 2 ? squeeze(p, 0) : p;
}

}  // namespace pup::nn
