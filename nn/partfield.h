#pragma once
// PartField part encoder as Puppeteer's skinning network uses it (frozen, inference only). The
// skin checkpoints hold it under "point_embed.model.*"; the encoder declares into a caller-given
// scope like the Michelangelo encoder does.
//
//   points [B,N,>=3] in the skinning frame (+-0.5)  ->  X = 2 xyz in [-1,1]
//   PVCNN layer 0 (PVConv): voxelize [X,2X,0,0] by round-half-even, per-voxel mean
//       -> (Conv3d, InstanceNorm3d eps 1e-4, LeakyReLU 0.1) x 2 -> trilinear devoxelize, where the
//          grid is filled [x][y][z] but read [z][y][x] (the reference's x/z transpose)
//       + point branch Conv1d k1 -> InstanceNorm1d eps 1e-5 -> ReLU               = F0 [B,C,N]
//   scatter-mean F0 to the xy / yz / xz planes at R^2 (floor binning)        -> [B,3,C,R,R]
//   UNetTriplane3dAware on the rolled tensor [B,C,3R,R]                        -> [B,3,C,R,R]
//   TriplaneTransformer: conv downsampler to r = R/4, 3 r^2 tokens + pos_embed, pre-LN blocks,
//       final LN, ConvTranspose k4 s4 back to R, plus a per-pixel MLP of the UNet output
//                                                                               -> [B,3,T,R,R]
//   channels [0, sdf) are the SDF planes (unused), [sdf, T) the part planes; bilinear border
//   sampling (align_corners) at X, summed over the three planes           -> [B,N,T - sdf]
//
// Only layer 0 of the PVCNN, the UNet, the transformer and the part planes run; the other PVCNN
// layers, the sdf_decoder and logit_scale are registered because the checkpoints hold them.
// Every stage is a composition of differentiable engine ops (gradients flow, for checking), and
// point_features runs them under NoGrad.
#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "core/tensor_map.h"
#include "nn/layers.h"
#include "nn/module.h"

namespace pup::nn {

// One entry of PVCNNEncoder.blocks: `num_blocks` PVConv layers of `out_channels` at a voxel grid
// of `voxel_resolution`^3.
struct PVCNNBlockSpec {
  int64_t out_channels = 0, num_blocks = 0, voxel_resolution = 0;
};

// Defaults are the official values (PartField configs/final/skinning.yaml + the sizes the
// reference hard-codes in PVCNNEncoder, Model and TriplaneTransformer).
struct PartFieldConfig {
  // blocks[0].out_channels is the PVCNN feature width, which must equal z_triplane_channels.
  std::vector<PVCNNBlockSpec> pvcnn_blocks{{256, 1, 32}, {128, 2, 16}, {256, 1, 8}};
  int64_t pvcnn_in_channels = 8;  // xyz feature (6) + the 2 zero channels the reference appends
  int64_t z_triplane_channels = 256;
  int64_t z_triplane_resolution = 128;  // R, the scatter / UNet / output plane resolution
  int64_t unet_depth = 3;
  int64_t unet_start_channels = 32;
  int64_t tt_input_dim = 256;  // 2 * triplane_channels_low; must equal z_triplane_channels
  int64_t transformer_dim = 1024;
  int64_t transformer_layers = 6;
  int64_t transformer_heads = 8;
  int64_t triplane_low_res = 32;   // r = R / 4 (two 2x max pools, one 4x4 stride-4 upsampler)
  int64_t triplane_dim = 512;      // triplane_channels_high: sdf + part channels
  int64_t sdf_channels = 64;       // the split encode.py hard-codes
  int64_t sdf_decoder_in = 64;     // VanillaMLP(64 -> 64 x 6 hidden -> 1), bias-free, unused
  int64_t sdf_decoder_width = 64;
  int64_t sdf_decoder_hidden_layers = 6;
  double voxel_norm_eps = 1e-4;   // InstanceNorm3d in the voxel branch
  double point_norm_eps = 1e-5;   // InstanceNorm1d in the point branch
  double group_norm_eps = 1e-6;   // UNet GroupNorm(min(C, 32))
  double layer_norm_eps = 1e-6;   // transformer LayerNorms
  double leaky_slope = 0.1;

  int64_t part_channels() const { return triplane_dim - sdf_channels; }
  int64_t layer0_resolution() const { return pvcnn_blocks.at(0).voxel_resolution; }
  int64_t layer0_channels() const { return pvcnn_blocks.at(0).out_channels; }
  // (in, out, resolution) of every PVConv layer in checkpoint order.
  std::vector<std::array<int64_t, 3>> pvcnn_layers() const;
  void validate() const;  // throws naming the first inconsistent field
};

// Keys are the leaves of skinning_tiny/config.json's "partfield" object with nested objects
// joined by dots ("z_triplane_channels", "unet.depth", "triplane_transformer.transformer_dim",
// "instance_norm_eps.voxel(3d)", ...); list values are written as JSON ("pvcnn_blocks" =
// "[[64,1,8],[8,2,4]]", "split" = "[64,32]"). The yaml names triplane_channels_low /
// triplane_channels_high / triplane_resolution are accepted too. Absent keys keep `base`'s values,
// unknown keys are ignored; mha_bias / use_3d_aware / rolled must have the reference's values.
PartFieldConfig partfield_config_from_strings(const std::map<std::string, std::string>& kv,
                                              const PartFieldConfig& base = {});
// Every size the tensor shapes determine, read from a checkpoint whose encoder sits under
// `prefix` ("point_embed"): PVCNN layer widths (the layer count must match base's blocks; voxel
// resolutions are not in the weights and stay base's), UNet depth and widths, transformer width,
// layers, r, input and output widths, the sdf_decoder. Heads, the split and the eps come from
// `base`. Throws naming the missing or inconsistent tensor.
PartFieldConfig partfield_config_from_weights(const TensorMap& weights, const std::string& prefix,
                                              const PartFieldConfig& base = {});

// ------------------------------------------------------------------ stage functions
// Stand-alone so the golden and gradient tests can reach each one. Shapes: points in [B,N,3]
// (channels last, as the reference's inputs), features in [B,C,N] (channels first, as its convs).

// Voxel coordinates the reference computes from X: clamp(((c + 1) / 2) r, 0, r - 1) with
// c = 2 ((X + 1) / 2 - 0.5) evaluated in the reference's f32 order. X [B,N,3] -> [B,3,N]. No
// gradient (the reference computes it under no_grad).
Tensor partfield_voxel_coords(const Tensor& X, int64_t resolution);
// Flat voxel index vx r^2 + vy r + vz of round-half-even coordinates: [B,3,N] -> i64 [B,N].
Tensor partfield_voxel_index(const Tensor& voxel_coords, int64_t resolution);
// Per-voxel mean of feat [B,C,N] into [B,C,r,r,r] (axes x, y, z of the index), empty voxels 0.
Tensor partfield_voxelize(const Tensor& feat, const Tensor& voxel_index, int64_t resolution);
// Trilinear border sampling (align_corners=false) of grid [B,C,r,r,r] at voxel_coords [B,3,N],
// with (x, y, z) read as (W, H, D): the x/z transpose of the reference. -> [B,C,N].
Tensor partfield_devoxelize(const Tensor& grid, const Tensor& voxel_coords);
// The reference's PVCNN point features for X [B,N,3]: [c, 2X, 0...] with c as above, padded with
// zeros to `channels`. -> [B,channels,N].
Tensor partfield_point_input(const Tensor& X, int64_t channels);

// Plane cell of every point: p = (X + 1) / 2 - 0.5, u = p / (1 + 1e-5) + 0.5 clamped to
// [0, 1 - 1e-5], cell = floor(u R); index col + R row with (col, row) = (x, y), (y, z), (x, z) for
// plane 0, 1, 2. X [B,N,3] -> i64 [B,3,N].
Tensor partfield_plane_index(const Tensor& X, int64_t resolution);
// Per-cell mean of feat [B,C,N] on each plane: -> [B,3,C,R,R], empty cells 0.
Tensor partfield_scatter_planes(const Tensor& feat, const Tensor& plane_index, int64_t resolution);

// [B,3,C,H,W] <-> the rolled [B,C,3H,W] (planes stacked along the height).
Tensor partfield_roll(const Tensor& planes);
Tensor partfield_unroll(const Tensor& rolled);

// sample_triplane_feat: planes [B,3,C,H,W], X [B,N,3] in [-1,1] -> [B,N,C]; bilinear,
// padding border, align_corners=true; plane 0 read at (x, y), plane 1 at (y, z), plane 2 at (x, z).
Tensor partfield_sample_triplane(const Tensor& planes, const Tensor& X);
// One plane of it: plane [B,C,H,W] of kind `which` (0 xy, 1 yz, 2 xz) -> [B,N,C].
Tensor partfield_sample_plane(const Tensor& plane, const Tensor& X, int64_t which);

// Stride-1 convolution with 'same' zero padding (odd cubic kernel k, padding k / 2), 2-D or 3-D,
// the shape of every k > 1 convolution here. In f32 without autograd, with at least
// `min_in_channels` input channels, it runs as one GEMM per kernel tap on the padded input (no
// column matrix; the encoder's wide 3x3 convolutions run 1.2-2x faster than through im2col
// slabs, while thin inputs make each tap's GEMM too short to pay off). Otherwise it is conv2d /
// conv3d, which is also the twin it is tested against.
Tensor partfield_conv_same(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
                           int64_t min_in_channels = 64);

// ------------------------------------------------------------------ layers

// A convolution's weight and bias under "<name>.weight" / "<name>.bias".
struct ConvParams {
  Tensor weight, bias;
  void declare(const ParamScope& s, const Shape& weight_shape, bool with_bias = true, bool transposed = false);
};

// GroupNorm(min(C, 32), C, eps, affine).
struct GroupNormLayer {
  Tensor weight, bias;
  int64_t channels = 0, groups = 0;
  double eps = 1e-6;
  void declare(const ParamScope& s, int64_t c, double epsilon);
  Tensor operator()(const Tensor& x) const;
};

// PVConv: voxel_layers.{0,3} (Conv3d k3 p1) and point_features.layers.0 (Conv1d k1).
struct PVConvLayer {
  ConvParams voxel0, voxel3, point;
  int64_t in = 0, out = 0, resolution = 0;
  void declare(const ParamScope& s, int64_t in_c, int64_t out_c, int64_t res);
};

struct PVConvOutput {
  Tensor voxel_coords;  // [B,3,N] continuous voxel coordinates
  Tensor voxel_grid;    // [B,Cin,r,r,r] per-voxel mean of the input features
  Tensor voxel_feat;    // [B,C,r,r,r] after the voxel branch
  Tensor point_branch;  // [B,C,N]
  Tensor out;           // [B,C,N] devoxelized + point branch
};

// ConvTriplane3dAware (order 'xz') with 1x1 convs "plane_convs.{0,1,2}" (3C -> C).
struct Conv3dAware {
  std::array<ConvParams, 3> plane_convs;
  void declare(const ParamScope& s, int64_t c_in, int64_t c_out);
  Tensor operator()(const Tensor& planes) const;  // [B,3,C,H,W] -> [B,3,Cout,H,W]
};

// ResnetBlock3dAware on rolled tensors.
struct ResBlock3dAware {
  GroupNormLayer norm1, norm_mid, norm2;
  ConvParams conv1, conv2, nin_shortcut;
  Conv3dAware conv_3daware;
  int64_t in = 0, out = 0;
  void declare(const ParamScope& s, int64_t c_in, int64_t c_out, double gn_eps);
  Tensor operator()(const Tensor& rolled) const;
};

struct UNetTriplane3dAware {
  struct Down {
    ResBlock3dAware block;
    bool downsample = true;
  };
  struct Up {
    GroupNormLayer norm1;
    ResBlock3dAware block;
  };
  std::vector<Down> down_convs;  // sized once in declare
  std::vector<Up> up_convs;
  GroupNormLayer norm_out;
  ConvParams conv_final;
  void declare(const ParamScope& s, int64_t channels, int64_t depth, int64_t start, double gn_eps);
  Tensor operator()(const Tensor& planes) const;  // [B,3,C,R,R] -> [B,3,C,R,R]
};

// BasicBlock: x += MHA(LN1 x) (nn.MultiheadAttention without biases), x += MLP(LN2 x).
struct TriplaneBlock {
  LayerNorm norm1, norm2;
  Tensor in_proj_weight;  // [3D, D]: rows Q | K | V
  Linear out_proj;        // no bias
  Linear mlp0, mlp3;      // D -> 4D -> D, exact GELU between
  int64_t heads = 0;
  void declare(const ParamScope& s, int64_t dim, int64_t n_heads, double eps);
  Tensor operator()(const Tensor& x) const;  // [B,L,D]
};

struct TriplaneTransformer {
  Tensor pos_embed;  // [1, 3 r^2, D]
  std::vector<TriplaneBlock> layers;
  LayerNorm norm;
  ConvParams down0, down3, upsampler;
  Linear mlp0, mlp2;
  void declare(const ParamScope& s, const PartFieldConfig& cfg);
  Tensor downsample(const Tensor& planes) const;          // [B,P,Cin,R,R] -> [B,P,D,r,r]
  Tensor tokens(const Tensor& downsampled) const;         // -> [B,3r^2,D] after the final LN
  // The two per-pixel maps, optionally restricted to output channels [c0, c1) (c1 < 0: all).
  // upsample: tokens [B,P r^2,D] -> [B,P,T,R,R]; pixel_mlp: [B,P,Cin,R,R] -> [B,P,T,R,R]
  // (P planes, 3 in the model; the maps are per pixel so any plane subset works).
  Tensor upsample(const Tensor& tokens, int64_t c0 = 0, int64_t c1 = -1) const;
  Tensor pixel_mlp(const Tensor& planes, int64_t c0 = 0, int64_t c1 = -1) const;
  Tensor operator()(const Tensor& planes) const;          // pixel_mlp + upsample(tokens(downsample))
  int64_t low_res = 0;
};

// Every intermediate of one forward, for the golden tests and debugging.
struct PartFieldTrace {
  PVConvOutput pvconv0;
  Tensor scattered_planes;  // [B,3,C,R,R]
  Tensor unet_out;          // [B,3,C,R,R]
  Tensor tt_downsampled;    // [B,3,D,r,r]
  Tensor tt_tokens;         // [B,3r^2,D]
  Tensor planes;            // [B,3,T,R,R]
  Tensor part_features;     // [B,N,T - sdf]
};

class PartField {
 public:
  // `s` holds "model.*", e.g. registry.scope("point_embed") for the skin checkpoints.
  void declare(const ParamScope& s, const PartFieldConfig& cfg);
  const PartFieldConfig& config() const { return cfg_; }

  // THE entry point for the skinning network: per-point part features [B,N,part_channels] of
  // points [B,N,>=3] whose first three channels are xyz in the skinning frame ([-0.5, 0.5]; the
  // encoder doubles them as the reference's partfield.forward does; further channels, e.g.
  // normals, are ignored). Runs under NoGrad; f32.
  Tensor point_features(const Tensor& points) const;
  // The same with every intermediate kept.
  PartFieldTrace trace(const Tensor& points) const;

  // Stages, on X = 2 xyz [B,N,3] (differentiable compositions; point_features wraps them).
  PVConvOutput pvconv0(const Tensor& X) const;
  Tensor scatter(const Tensor& X, const Tensor& point_feat) const;  // -> [B,3,C,R,R]

  // Registered slots.
  std::vector<PVConvLayer> pc_encoder;  // pvcnn.pc_encoder.encoder.{i}
  UNetTriplane3dAware unet;             // pvcnn.unet_encoder
  TriplaneTransformer triplane_transformer;
  std::vector<Tensor> sdf_decoder;      // sdf_decoder.layers.{2i}.weight (unused)
  Tensor logit_scale;                   // [1] (unused)

 private:
  void check_points(const Tensor& points) const;
  PartFieldConfig cfg_;
};

// A stand-alone encoder owning its registry (tests, benchmarks, tools). Not movable: the
// registry points into it.
class PartFieldModel {
 public:
  explicit PartFieldModel(const PartFieldConfig& cfg = {}, const std::string& prefix = "point_embed");
  PartFieldModel(const PartFieldModel&) = delete;
  PartFieldModel& operator=(const PartFieldModel&) = delete;

  ParamRegistry registry{"PartField"};
  PartField encoder;
};

}  // namespace pup::nn
