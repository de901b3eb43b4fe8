#pragma once
// Tiny configurations and the bundled crow asset shared by the train tests.
#include <string>

#include "nn/skeleton_gpt.h"
#include "nn/skinning_model.h"
#include "train/dataset.h"

namespace pup::test {

inline std::string crow_path() { return std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb"; }

inline train::DataOptions tiny_data_options() {
  train::DataOptions o;
  o.num_points = 512;
  o.watertight = false;
  o.seed = 7;
  return o;
}

inline nn::SkeletonGPTConfig tiny_skeleton_config() {
  nn::SkeletonGPTConfig c = nn::SkeletonGPTConfig::joint_token();
  c.encoder.num_latents = 16;
  c.encoder.embed_dim = 8;
  c.encoder.heads = 4;
  c.encoder.width = 32;
  c.encoder.num_encoder_layers = 1;
  c.encoder.num_decoder_layers = 1;
  c.encoder.projection_dim = 32;
  c.decoder.hidden_size = 64;
  c.decoder.num_heads = 4;
  c.decoder.num_layers = 2;
  c.decoder.ffn_dim = 128;
  c.decoder.max_groups = 16;
  c.decoder.cond_length = c.encoder.num_queries();
  c.decoder.cond_dim = c.encoder.width;
  c.validate();
  return c;
}

inline nn::SkinningModelConfig tiny_skin_config() {
  nn::SkinningModelConfig c;
  c.michelangelo.num_latents = 16;
  c.michelangelo.embed_dim = 8;
  c.michelangelo.heads = 4;
  c.michelangelo.width = 32;
  c.michelangelo.num_encoder_layers = 1;
  c.michelangelo.num_decoder_layers = 1;
  c.michelangelo.projection_dim = 32;
  c.partfield.pvcnn_blocks = {{16, 1, 4}, {8, 1, 2}};
  c.partfield.z_triplane_channels = 16;
  c.partfield.z_triplane_resolution = 8;
  c.partfield.unet_depth = 2;
  c.partfield.unet_start_channels = 4;
  c.partfield.tt_input_dim = 16;
  c.partfield.transformer_dim = 16;
  c.partfield.transformer_layers = 1;
  c.partfield.transformer_heads = 2;
  c.partfield.triplane_low_res = 2;
  c.partfield.triplane_dim = 80;
  c.partfield.sdf_channels = 64;
  c.partfield.sdf_decoder_in = 64;
  c.partfield.sdf_decoder_width = 8;
  c.partfield.sdf_decoder_hidden_layers = 1;
  c.net.dim = 32;
  c.net.heads = 2;
  c.net.dim_head = 16;
  c.net.ff_mult = 2;
  c.net.depth = 1;
  c.net.max_joints = 12;
  c.net.point_embed_hidden = 24;
  c.net.rel_pos_dim = 8;
  c.net.part_feature_dim = c.partfield.part_channels();
  c.net.validate();
  c.partfield.validate();
  return c;
}

}  // namespace pup::test
