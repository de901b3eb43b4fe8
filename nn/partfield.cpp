#include "nn/partfield.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/error.h"
#include "core/kernels/gemm.h"
#include "core/ops/attention.h"
#include "core/ops/conv.h"
#include "core/ops/elementwise.h"
#include "core/ops/index.h"
#include "core/ops/linalg.h"
#include "core/ops/nn.h"
#include "core/ops/reduce.h"
#include "core/ops/sample.h"
#include "core/ops/view.h"
#include "nn/config_values.h"

namespace pup::nn {

namespace {

constexpr const char* kCfg = "PartFieldConfig";

// Every integer of a JSON-ish list such as "[[64,1,8],[8,2,4]]", in order.
std::vector<int64_t> parse_int_list(const std::string& key, const std::string& v) {
  std::vector<int64_t> r;
  size_t i = 0;
  while (i < v.size()) {
    char c = v[i];
    if (std::isdigit(static_cast<unsigned char>(c)) || c == '-') {
      size_t j = i + 1;
      while (j < v.size() && std::isdigit(static_cast<unsigned char>(v[j]))) ++j;
      r.push_back(config_int(kCfg, key, v.substr(i, j - i)));
      i = j;
    } else {
      PUP_CHECK(c == '[' || c == ']' || c == ',' || c == ' ' || c == '(' || c == ')', kCfg, "'", key,
                "': got \"", v, "\", expected a list of integers");
      ++i;
    }
  }
  return r;
}

const Tensor& need(const TensorMap& w, const std::string& name, int64_t rank) {
  auto it = w.find(name);
  PUP_CHECK(it != w.end() && it->second.defined(), "partfield_config_from_weights", "missing tensor '",
            name, "'");
  PUP_CHECK(it->second.dim() == rank, "partfield_config_from_weights", "'", name, "' rank: got ",
            it->second.str(), ", expected ", rank, " axes");
  return it->second;
}

int64_t count_prefixed(const TensorMap& w, const std::string& base, const std::string& probe, int64_t step = 1) {
  int64_t n = 0;
  while (w.count(base + "." + std::to_string(n * step) + "." + probe)) ++n;
  return n;
}

void check_float(const Tensor& x, const char* where, const char* what) {
  PUP_CHECK(x.defined() && is_compute_float(x.dtype()), where, what, " dtype: got ",
            x.defined() ? dtype_name(x.dtype()) : "undefined", ", expected f32 or f64");
}

void check_xyz(const Tensor& X, const char* where) {
  check_float(X, where, "X");
  PUP_CHECK(X.dim() == 3 && X.size(2) == 3, where, "X shape: got ", shape_str(X.shape()), ", expected [B,N,3]");
}

// x * sigmoid(x), the UNet's "nonlinearity".
Tensor swish(const Tensor& x) { return silu(x); }

}  // namespace

// ---------------------------------------------------------------- config

std::vector<std::array<int64_t, 3>> PartFieldConfig::pvcnn_layers() const {
  std::vector<std::array<int64_t, 3>> r;
  int64_t in = pvcnn_in_channels;
  for (const auto& b : pvcnn_blocks)
    for (int64_t i = 0; i < b.num_blocks; ++i) {
      r.push_back({in, b.out_channels, b.voxel_resolution});
      in = b.out_channels;
    }
  return r;
}

void PartFieldConfig::validate() const {
  PUP_CHECK(!pvcnn_blocks.empty() && pvcnn_blocks[0].num_blocks >= 1, kCfg,
            "pvcnn_blocks: got none for layer 0, expected at least one block with num_blocks >= 1");
  for (size_t i = 0; i < pvcnn_blocks.size(); ++i) {
    const auto& b = pvcnn_blocks[i];
    PUP_CHECK(b.out_channels >= 1 && b.num_blocks >= 0 && b.voxel_resolution >= 1, kCfg, "pvcnn_blocks[", i,
              "]: got (", b.out_channels, ", ", b.num_blocks, ", ", b.voxel_resolution,
              "), expected channels >= 1, blocks >= 0, resolution >= 1");
  }
  PUP_CHECK(pvcnn_in_channels >= 6, kCfg, "pvcnn_in_channels: got ", pvcnn_in_channels,
            ", expected >= 6 (xyz and its feature copy, then zero padding)");
  PUP_CHECK(layer0_channels() == z_triplane_channels, kCfg, "pvcnn_blocks[0] channels: got ",
            layer0_channels(), ", expected z_triplane_channels = ", z_triplane_channels);
  PUP_CHECK(tt_input_dim == z_triplane_channels, kCfg, "tt_input_dim: got ", tt_input_dim,
            ", expected z_triplane_channels = ", z_triplane_channels, " (the UNet output feeds it)");
  PUP_CHECK(unet_depth >= 1 && unet_start_channels >= 1, kCfg, "unet depth / start channels: got ", unet_depth,
            " / ", unet_start_channels, ", expected >= 1");
  PUP_CHECK(z_triplane_resolution >= 1 && z_triplane_resolution % (int64_t(1) << (unet_depth - 1)) == 0, kCfg,
            "z_triplane_resolution: got ", z_triplane_resolution, ", expected a multiple of 2^(depth-1) = ",
            int64_t(1) << (unet_depth - 1), " (UNet pooling)");
  PUP_CHECK(triplane_low_res >= 1 && z_triplane_resolution == 4 * triplane_low_res, kCfg,
            "triplane_low_res: got ", triplane_low_res, " for resolution ", z_triplane_resolution,
            ", expected resolution / 4 (two 2x pools down, one 4x upsampler)");
  PUP_CHECK(transformer_heads >= 1 && transformer_dim % transformer_heads == 0, kCfg,
            "transformer_dim / heads: got ", transformer_dim, " / ", transformer_heads,
            ", expected a width divisible by heads");
  PUP_CHECK(transformer_layers >= 0, kCfg, "transformer_layers: got ", transformer_layers, ", expected >= 0");
  PUP_CHECK(sdf_channels >= 0 && sdf_channels < triplane_dim, kCfg, "sdf_channels: got ", sdf_channels,
            " of triplane_dim ", triplane_dim, ", expected a split leaving part channels");
  PUP_CHECK(sdf_decoder_in >= 1 && sdf_decoder_width >= 1 && sdf_decoder_hidden_layers >= 1, kCfg,
            "sdf_decoder: got in ", sdf_decoder_in, ", width ", sdf_decoder_width, ", ", sdf_decoder_hidden_layers,
            " hidden layers, expected >= 1 each");
  PUP_CHECK(voxel_norm_eps > 0 && point_norm_eps > 0 && group_norm_eps > 0 && layer_norm_eps > 0, kCfg,
            "eps: got ", voxel_norm_eps, ", ", point_norm_eps, ", ", group_norm_eps, ", ", layer_norm_eps,
            ", expected > 0");
}

PartFieldConfig partfield_config_from_strings(const std::map<std::string, std::string>& kv,
                                              const PartFieldConfig& base) {
  PartFieldConfig c = base;
  auto get = [&](const char* key, auto apply) {
    auto it = kv.find(key);
    if (it != kv.end()) apply(it->first, it->second);
  };
  auto i64 = [&](const char* key, int64_t& dst) {
    get(key, [&](const std::string& k, const std::string& v) { dst = config_int(kCfg, k, v); });
  };
  auto f64 = [&](const char* key, double& dst) {
    get(key, [&](const std::string& k, const std::string& v) { dst = config_double(kCfg, k, v); });
  };
  auto must = [&](const char* key, bool want) {
    get(key, [&](const std::string& k, const std::string& v) {
      PUP_CHECK(config_bool(kCfg, k, v) == want, kCfg, "'", k, "': got ", v, ", expected ", want ? "true" : "false",
                " (the only variant the reference's skinning path builds)");
    });
  };
  get("pvcnn_blocks", [&](const std::string& k, const std::string& v) {
    auto n = parse_int_list(k, v);
    PUP_CHECK(!n.empty() && n.size() % 3 == 0, kCfg, "'", k, "': got \"", v,
              "\", expected (out_channels, num_blocks, voxel_resolution) triples");
    c.pvcnn_blocks.clear();
    for (size_t i = 0; i < n.size(); i += 3) c.pvcnn_blocks.push_back({n[i], n[i + 1], n[i + 2]});
  });
  get("pvcnn_layer0_voxel_res", [&](const std::string& k, const std::string& v) {
    PUP_CHECK(!c.pvcnn_blocks.empty(), kCfg, "'", k, "' given without pvcnn blocks");
    c.pvcnn_blocks[0].voxel_resolution = config_int(kCfg, k, v);
  });
  i64("pvcnn_in_channels", c.pvcnn_in_channels);
  i64("z_triplane_channels", c.z_triplane_channels);
  i64("z_triplane_resolution", c.z_triplane_resolution);
  i64("triplane_resolution", c.z_triplane_resolution);
  i64("unet.depth", c.unet_depth);
  i64("unet.start_hidden_channels", c.unet_start_channels);
  must("unet.rolled", true);
  must("unet.use_3d_aware", true);
  get("triplane_channels_low", [&](const std::string& k, const std::string& v) { c.tt_input_dim = 2 * config_int(kCfg, k, v); });
  i64("triplane_transformer.input_dim", c.tt_input_dim);
  i64("triplane_channels_high", c.triplane_dim);
  i64("triplane_transformer.triplane_dim", c.triplane_dim);
  i64("triplane_transformer.transformer_dim", c.transformer_dim);
  i64("triplane_transformer.transformer_layers", c.transformer_layers);
  i64("triplane_transformer.transformer_heads", c.transformer_heads);
  i64("triplane_transformer.triplane_low_res", c.triplane_low_res);
  get("triplane_transformer.triplane_high_res", [&](const std::string& k, const std::string& v) {
    int64_t hr = config_int(kCfg, k, v);
    PUP_CHECK(hr == c.z_triplane_resolution, kCfg, "'", k, "': got ", hr, ", expected z_triplane_resolution = ",
              c.z_triplane_resolution, " (the transformer returns planes at the UNet's resolution)");
  });
  f64("triplane_transformer.ln_eps", c.layer_norm_eps);
  must("triplane_transformer.mha_bias", false);
  get("split", [&](const std::string& k, const std::string& v) {
    auto n = parse_int_list(k, v);
    PUP_CHECK(n.size() == 2 && n[0] + n[1] == c.triplane_dim, kCfg, "'", k, "': got \"", v,
              "\", expected [sdf, part] adding up to triplane_dim = ", c.triplane_dim);
    c.sdf_channels = n[0];
  });
  f64("instance_norm_eps.voxel(3d)", c.voxel_norm_eps);
  f64("instance_norm_eps.point(1d)", c.point_norm_eps);
  f64("leaky_relu", c.leaky_slope);
  c.validate();
  return c;
}

PartFieldConfig partfield_config_from_weights(const TensorMap& w, const std::string& prefix,
                                              const PartFieldConfig& base) {
  const char* where = "partfield_config_from_weights";
  const std::string m = prefix.empty() ? "model" : prefix + ".model";
  PartFieldConfig c = base;
  // PVCNN layer widths, grouped into base's blocks.
  const std::string enc = m + ".pvcnn.pc_encoder.encoder";
  const int64_t nl = count_prefixed(w, enc, "voxel_layers.0.weight");
  const auto want_layers = base.pvcnn_layers();
  PUP_CHECK(nl == int64_t(want_layers.size()), where, enc, ": got ", nl, " PVConv layers, expected ",
            want_layers.size(), " as in the base config's blocks");
  int64_t li = 0;
  for (auto& b : c.pvcnn_blocks)
    for (int64_t k = 0; k < b.num_blocks; ++k, ++li) {
      const Tensor& t = need(w, enc + "." + std::to_string(li) + ".voxel_layers.0.weight", 5);
      if (li == 0) c.pvcnn_in_channels = t.size(1);
      if (k == 0) b.out_channels = t.size(0);
      PUP_CHECK(t.size(0) == b.out_channels, where, enc, ".", li, " width: got ", t.size(0),
                ", expected ", b.out_channels, " like the rest of its block");
    }
  c.z_triplane_channels = c.layer0_channels();
  const std::string un = m + ".pvcnn.unet_encoder.down_convs";
  c.unet_depth = count_prefixed(w, un, "block.conv1.weight");
  PUP_CHECK(c.unet_depth >= 1, where, "missing tensor '", un, ".0.block.conv1.weight'");
  c.unet_start_channels = need(w, un + ".0.block.conv1.weight", 4).size(0);
  const std::string tt = m + ".triplane_transformer";
  const Tensor& pe = need(w, tt + ".pos_embed", 3);
  c.transformer_dim = pe.size(2);
  c.triplane_low_res = int64_t(std::llround(std::sqrt(double(pe.size(1)) / 3.0)));
  PUP_CHECK(3 * c.triplane_low_res * c.triplane_low_res == pe.size(1), where, tt, ".pos_embed: got ", pe.str(),
            ", expected 3 r^2 tokens");
  c.z_triplane_resolution = 4 * c.triplane_low_res;
  c.transformer_layers = count_prefixed(w, tt + ".transformer.layers", "norm1.weight");
  c.tt_input_dim = need(w, tt + ".downsampler.0.weight", 4).size(1);
  c.triplane_dim = need(w, tt + ".upsampler.weight", 4).size(1);
  const std::string sd = m + ".sdf_decoder.layers";
  const int64_t ns = count_prefixed(w, sd, "weight", 2);
  PUP_CHECK(ns >= 2, where, sd, ": got ", ns, " linear layers, expected >= 2");
  const Tensor& s0 = need(w, sd + ".0.weight", 2);
  c.sdf_decoder_in = s0.size(1);
  c.sdf_decoder_width = s0.size(0);
  c.sdf_decoder_hidden_layers = ns - 1;
  c.validate();
  return c;
}

// ---------------------------------------------------------------- stage functions

Tensor partfield_voxel_coords(const Tensor& X_in, int64_t r) {
  const char* where = "partfield_voxel_coords";
  check_xyz(X_in, where);
  PUP_CHECK(r >= 1, where, "resolution: got ", r, ", expected >= 1");
  Tensor X = X_in.detach().contiguous();
  const int64_t B = X.size(0), N = X.size(1);
  Tensor out = empty({B, 3, N}, X.dtype());
  dispatch_float(X.dtype(), where, [&](auto tag) {
    using T = decltype(tag);
    const T* px = X.data<T>();
    T* po = out.data<T>();
    const T hi = T(r - 1);
    for (int64_t b = 0; b < B; ++b)
      for (int64_t i = 0; i < N; ++i)
        for (int64_t a = 0; a < 3; ++a) {
          // The reference's chain: encode() maps X to [-0.5, 0.5], PVCNNEncoder doubles it, and
          // Voxelization maps [-1, 1] to [0, r]; each step rounds in the compute type.
          T p = (px[(b * N + i) * 3 + a] + T(1)) / T(2) - T(0.5);
          T c = p * T(2);
          T v = (c + T(1)) / T(2) * T(r);
          po[(b * 3 + a) * N + i] = v < T(0) ? T(0) : (v > hi ? hi : v);
        }
  });
  return out;
}

Tensor partfield_voxel_index(const Tensor& vc_in, int64_t r) {
  const char* where = "partfield_voxel_index";
  check_float(vc_in, where, "voxel_coords");
  PUP_CHECK(vc_in.dim() == 3 && vc_in.size(1) == 3, where, "voxel_coords shape: got ", shape_str(vc_in.shape()),
            ", expected [B,3,N]");
  Tensor vc = vc_in.detach().contiguous();
  const int64_t B = vc.size(0), N = vc.size(2);
  Tensor out = empty({B, N}, DType::I64);
  int64_t* po = out.data<int64_t>();
  dispatch_float(vc.dtype(), where, [&](auto tag) {
    using T = decltype(tag);
    const T* p = vc.data<T>();
    for (int64_t b = 0; b < B; ++b)
      for (int64_t i = 0; i < N; ++i) {
        int64_t v[3];
        for (int64_t a = 0; a < 3; ++a) {
          // torch.round: half to even, which nearbyint gives in the default rounding mode.
          v[a] = int64_t(std::nearbyint(double(p[(b * 3 + a) * N + i])));
          PUP_CHECK(v[a] >= 0 && v[a] < r, where, "voxel coordinate: got ", p[(b * 3 + a) * N + i],
                    ", expected within [0, ", r - 1, "]");
        }
        po[b * N + i] = (v[0] * r + v[1]) * r + v[2];
      }
  });
  return out;
}

Tensor partfield_voxelize(const Tensor& feat, const Tensor& index, int64_t r) {
  const char* where = "partfield_voxelize";
  check_float(feat, where, "feat");
  PUP_CHECK(feat.dim() == 3, where, "feat shape: got ", shape_str(feat.shape()), ", expected [B,C,N]");
  PUP_CHECK(index.defined() && index.dim() == 2 && index.size(0) == feat.size(0) && index.size(1) == feat.size(2),
            where, "index shape: got ", index.defined() ? shape_str(index.shape()) : "undefined", ", expected [",
            feat.size(0), ", ", feat.size(2), "]");
  const int64_t B = feat.size(0), C = feat.size(1);
  std::vector<Tensor> per;
  for (int64_t b = 0; b < B; ++b) {
    Tensor m = scatter_mean(transpose(select(feat, 0, b), 0, 1), select(index, 0, b), r * r * r);  // [r^3, C]
    per.push_back(reshape(transpose(m, 0, 1), {C, r, r, r}));
  }
  return stack(per, 0);
}

Tensor partfield_devoxelize(const Tensor& grid, const Tensor& vc) {
  const char* where = "partfield_devoxelize";
  check_float(grid, where, "grid");
  PUP_CHECK(grid.dim() == 5 && grid.size(2) == grid.size(3) && grid.size(3) == grid.size(4), where,
            "grid shape: got ", shape_str(grid.shape()), ", expected [B,C,r,r,r]");
  PUP_CHECK(vc.defined() && vc.dim() == 3 && vc.size(0) == grid.size(0) && vc.size(1) == 3, where,
            "voxel_coords shape: got ", vc.defined() ? shape_str(vc.shape()) : "undefined", ", expected [",
            grid.size(0), ",3,N]");
  const int64_t B = grid.size(0), C = grid.size(1), N = vc.size(2), r = grid.size(2);
  // (v * 2 + 1) / r - 1 puts voxel centres on align_corners=false sample positions. The grid's
  // last axis is read as (W, H, D) while the grid was filled (D, H, W) = (x, y, z): the transpose
  // the reference has and its weights were trained with.
  Tensor g = sub(div(add(mul(vc.detach(), 2.0), 1.0), double(r)), 1.0);
  g = reshape(permute(g, {0, 2, 1}), {B, 1, 1, N, 3});
  Tensor f = grid_sample(grid, g, GridSampleMode::Bilinear, GridPadding::Border, false);  // [B,C,1,1,N]
  return reshape(f, {B, C, N});
}

Tensor partfield_point_input(const Tensor& X, int64_t channels) {
  const char* where = "partfield_point_input";
  check_xyz(X, where);
  PUP_CHECK(channels >= 6, where, "channels: got ", channels, ", expected >= 6");
  // encode(): xyz' = (X + 1) / 2 - 0.5 and features [xyz', X]; PVCNNEncoder doubles both.
  Tensor p = sub(div(add(X, 1.0), 2.0), 0.5);
  Tensor f = permute(mul(concat({p, X}, 2), 2.0), {0, 2, 1});  // [B,6,N]
  if (channels == 6) return f.contiguous();
  return pad(f, {0, 0, 0, channels - 6});
}

Tensor partfield_plane_index(const Tensor& X_in, int64_t R) {
  const char* where = "partfield_plane_index";
  check_xyz(X_in, where);
  PUP_CHECK(R >= 1, where, "resolution: got ", R, ", expected >= 1");
  Tensor X = X_in.detach().contiguous();
  const int64_t B = X.size(0), N = X.size(1);
  Tensor out = empty({B, 3, N}, DType::I64);
  int64_t* po = out.data<int64_t>();
  dispatch_float(X.dtype(), where, [&](auto tag) {
    using T = decltype(tag);
    const T* px = X.data<T>();
    // (col axis, row axis) of the xy, yz and xz planes.
    const int axes[3][2] = {{0, 1}, {1, 2}, {0, 2}};
    for (int64_t b = 0; b < B; ++b)
      for (int64_t i = 0; i < N; ++i) {
        int64_t cell[3];
        for (int a = 0; a < 3; ++a) {
          T p = (px[(b * N + i) * 3 + a] + T(1)) / T(2) - T(0.5);
          // normalize_coordinate with padding 0: divide by 1 + 10e-6 (a division in the compute
          // type, as torch does), shift to [0, 1], and pull values >= 1 back inside.
          T u = p / T(1.0 + 10e-6) + T(0.5);
          if (u >= T(1)) u = T(1 - 10e-6);
          if (u < T(0)) u = T(0);
          cell[a] = int64_t(u * T(R));  // .long() truncates; u >= 0
        }
        for (int pl = 0; pl < 3; ++pl)
          po[(b * 3 + pl) * N + i] = cell[axes[pl][0]] + R * cell[axes[pl][1]];
      }
  });
  return out;
}

Tensor partfield_scatter_planes(const Tensor& feat, const Tensor& index, int64_t R) {
  const char* where = "partfield_scatter_planes";
  check_float(feat, where, "feat");
  PUP_CHECK(feat.dim() == 3, where, "feat shape: got ", shape_str(feat.shape()), ", expected [B,C,N]");
  PUP_CHECK(index.defined() && index.dim() == 3 && index.size(0) == feat.size(0) && index.size(1) == 3 &&
                index.size(2) == feat.size(2),
            where, "plane index shape: got ", index.defined() ? shape_str(index.shape()) : "undefined",
            ", expected [", feat.size(0), ",3,", feat.size(2), "]");
  const int64_t B = feat.size(0), C = feat.size(1);
  std::vector<Tensor> per;
  for (int64_t b = 0; b < B; ++b) {
    Tensor rows = transpose(select(feat, 0, b), 0, 1);  // [N, C]
    std::vector<Tensor> planes;
    for (int64_t pl = 0; pl < 3; ++pl) {
      Tensor m = scatter_mean(rows, select(select(index, 0, b), 0, pl), R * R);  // [R^2, C]
      planes.push_back(reshape(transpose(m, 0, 1), {C, R, R}));
    }
    per.push_back(stack(planes, 0));
  }
  return stack(per, 0);
}

Tensor partfield_roll(const Tensor& planes) {
  PUP_CHECK(planes.dim() == 5 && planes.size(1) == 3, "partfield_roll", "planes shape: got ",
            shape_str(planes.shape()), ", expected [B,3,C,H,W]");
  const int64_t B = planes.size(0), C = planes.size(2), H = planes.size(3), W = planes.size(4);
  return reshape(permute(planes, {0, 2, 1, 3, 4}), {B, C, 3 * H, W});
}

Tensor partfield_unroll(const Tensor& rolled) {
  PUP_CHECK(rolled.dim() == 4 && rolled.size(2) % 3 == 0, "partfield_unroll", "rolled shape: got ",
            shape_str(rolled.shape()), ", expected [B,C,3H,W]");
  const int64_t B = rolled.size(0), C = rolled.size(1), H = rolled.size(2) / 3, W = rolled.size(3);
  return permute(reshape(rolled, {B, C, 3, H, W}), {0, 2, 1, 3, 4});
}

Tensor partfield_sample_plane(const Tensor& plane, const Tensor& X, int64_t which) {
  const char* where = "partfield_sample_plane";
  check_float(plane, where, "plane");
  check_xyz(X, where);
  PUP_CHECK(plane.dim() == 4 && plane.size(0) == X.size(0), where, "plane shape: got ", shape_str(plane.shape()),
            ", expected [", X.size(0), ",C,H,W]");
  PUP_CHECK(which >= 0 && which < 3, where, "plane: got ", which, ", expected 0 (xy), 1 (yz) or 2 (xz)");
  const int64_t B = X.size(0), N = X.size(1), C = plane.size(1);
  const int64_t axes[3][2] = {{0, 1}, {1, 2}, {0, 2}};
  Tensor g = concat({narrow(X, 2, axes[which][0], 1), narrow(X, 2, axes[which][1], 1)}, 2);  // [B,N,2]
  Tensor f = grid_sample(plane, reshape(g, {B, 1, N, 2}), GridSampleMode::Bilinear, GridPadding::Border,
                         true);  // [B,C,1,N]
  return permute(reshape(f, {B, C, N}), {0, 2, 1});
}

Tensor partfield_sample_triplane(const Tensor& planes, const Tensor& X) {
  PUP_CHECK(planes.dim() == 5 && planes.size(1) == 3, "partfield_sample_triplane", "planes shape: got ",
            shape_str(planes.shape()), ", expected [B,3,C,H,W]");
  Tensor acc;
  for (int64_t pl = 0; pl < 3; ++pl) {
    Tensor f = partfield_sample_plane(select(planes, 1, pl), X, pl);
    acc = pl == 0 ? f : add(acc, f);
  }
  return acc;
}

Tensor partfield_conv_same(const Tensor& x, const Tensor& w, const Tensor& b, int64_t min_in_channels) {
  const char* where = "partfield_conv_same";
  PUP_CHECK(x.defined() && w.defined() && (x.dim() == 4 || x.dim() == 5), where, "input shape: got ",
            x.defined() ? shape_str(x.shape()) : "undefined", ", expected [N,C,H,W] or [N,C,D,H,W]");
  const int64_t nd = x.dim() - 2;
  PUP_CHECK(w.dim() == x.dim() && w.size(2) % 2 == 1, where, "weight shape: got ", shape_str(w.shape()),
            ", expected an odd cubic kernel of rank ", x.dim());
  const int64_t k = w.size(2), p = k / 2;
  bool cubic = true;
  for (int64_t a = 2; a < w.dim(); ++a) cubic = cubic && w.size(a) == k;
  PUP_CHECK(cubic, where, "weight shape: got ", shape_str(w.shape()), ", expected equal kernel sizes");
  auto reference = [&] { return nd == 2 ? conv2d(x, w, b, {1}, {p}) : conv3d(x, w, b, {1}, {p}); };
  if (x.dtype() != DType::F32 || w.dtype() != DType::F32 || (b.defined() && b.dtype() != DType::F32) ||
      needs_grad({x, w, b}) || w.size(1) != x.size(1) || (b.defined() && b.numel() != w.size(0)) ||
      x.size(1) < min_in_channels)
    return reference();  // also the path that reports shape errors

  // Lowering without a column matrix: on the zero-padded input flattened per channel, output
  // position o reads input q(o) + off(kappa) for kernel tap kappa, with q and off linear in the
  // padded strides. So every tap is one GEMM [Co, Ci] x (padded input shifted by off(kappa)),
  // accumulated over the taps into outputs laid out on the padded grid, then cropped. The
  // positions between valid rows cost a few percent of extra columns; no k^d-fold copy is made.
  const int64_t N = x.size(0), Ci = x.size(1), Co = w.size(0);
  Shape S(x.shape().begin() + 2, x.shape().end()), Sp = S;
  for (auto& v : Sp) v += 2 * p;
  const Shape st = contiguous_strides(Sp);
  const int64_t L = shape_numel(Sp), taps = shape_numel(Shape(size_t(nd), k));
  int64_t Nq = 1;
  for (int64_t a = 0; a < nd; ++a) Nq += (S[size_t(a)] - 1) * st[size_t(a)];
  // Taps as [taps][Co][Ci] matrices.
  Tensor wc = w.contiguous();
  Tensor wk = empty({taps, Co, Ci});
  {
    const float* pw = wc.data<float>();
    float* pk = wk.data<float>();
#pragma omp parallel for schedule(static) if (Co * Ci * taps > (1 << 16))
    for (int64_t o = 0; o < Co; ++o)
      for (int64_t c = 0; c < Ci; ++c)
        for (int64_t t = 0; t < taps; ++t) pk[(t * Co + o) * Ci + c] = pw[(o * Ci + c) * taps + t];
  }
  std::vector<int64_t> off(static_cast<size_t>(taps));
  for (int64_t t = 0; t < taps; ++t) {
    int64_t rem = t, o = 0;
    for (int64_t a = nd - 1; a >= 0; --a) {
      o += (rem % k) * st[size_t(a)];
      rem /= k;
    }
    off[size_t(t)] = o;
  }
  Tensor xc = x.contiguous();
  Shape os{N, Co};
  os.insert(os.end(), S.begin(), S.end());
  Tensor out = empty(os);
  const int64_t inner = S.back(), rows = shape_numel(S) / inner, plane = shape_numel(S);
  Tensor xp = zeros({Ci * L});
  Tensor full = empty({Co * Nq});
  float* pxp = xp.data<float>();
  float* pf = full.data<float>();
  Tensor bkeep = b.defined() ? b.contiguous() : Tensor();
  const float* pb = bkeep.defined() ? bkeep.data<float>() : nullptr;
  // Padded offset of the first element of output/input row r (all axes but the last).
  auto row_q = [&](int64_t r) {
    int64_t q = 0;
    for (int64_t a = nd - 2; a >= 0; --a) {
      q += (r % S[size_t(a)]) * st[size_t(a)];
      r /= S[size_t(a)];
    }
    return q;
  };
  int64_t centre = 0;
  for (int64_t a = 0; a < nd; ++a) centre += p * st[size_t(a)];
  for (int64_t n = 0; n < N; ++n) {
    const float* px = xc.data<float>() + n * Ci * plane;
#pragma omp parallel for schedule(static) if (Ci * plane > (1 << 16))
    for (int64_t c = 0; c < Ci; ++c)
      for (int64_t r = 0; r < rows; ++r)
        std::copy(px + (c * rows + r) * inner, px + (c * rows + r + 1) * inner, pxp + c * L + centre + row_q(r));
    for (int64_t t = 0; t < taps; ++t)
      kernels::gemm(false, false, Co, Nq, Ci, 1.0f, wk.data<float>() + t * Co * Ci, Ci, pxp + off[size_t(t)], L,
                    t == 0 ? 0.0f : 1.0f, pf, Nq);
    float* po = out.data<float>() + n * Co * plane;
#pragma omp parallel for schedule(static) if (Co * plane > (1 << 16))
    for (int64_t o = 0; o < Co; ++o) {
      const float bias = pb ? pb[o] : 0.0f;
      for (int64_t r = 0; r < rows; ++r) {
        const float* src = pf + o * Nq + row_q(r);
        float* dst = po + (o * rows + r) * inner;
        for (int64_t i = 0; i < inner; ++i) dst[i] = src[i] + bias;
      }
    }
  }
  return out;
}

// ---------------------------------------------------------------- layers

void ConvParams::declare(const ParamScope& s, const Shape& weight_shape, bool with_bias, bool transposed) {
  s.param("weight", &weight, weight_shape);
  // torch stores a transposed conv's weight [Cin, Cout, k...], so its bias follows axis 1.
  if (with_bias) s.param("bias", &bias, {weight_shape.at(transposed ? 1 : 0)});
}

void GroupNormLayer::declare(const ParamScope& s, int64_t c, double epsilon) {
  channels = c;
  groups = std::min<int64_t>(c, 32);
  eps = epsilon;
  s.param("weight", &weight, {c});
  s.param("bias", &bias, {c});
  weight = ones({c});
}

Tensor GroupNormLayer::operator()(const Tensor& x) const { return group_norm(x, groups, weight, bias, eps); }

void PVConvLayer::declare(const ParamScope& s, int64_t in_c, int64_t out_c, int64_t res) {
  in = in_c;
  out = out_c;
  resolution = res;
  voxel0.declare(s.scope("voxel_layers.0"), {out, in, 3, 3, 3});
  voxel3.declare(s.scope("voxel_layers.3"), {out, out, 3, 3, 3});
  point.declare(s.scope("point_features.layers.0"), {out, in, 1});
}

void Conv3dAware::declare(const ParamScope& s, int64_t c_in, int64_t c_out) {
  for (int i = 0; i < 3; ++i) plane_convs[i].declare(s.scope("plane_convs." + std::to_string(i)), {c_out, 3 * c_in, 1, 1});
}

Tensor Conv3dAware::operator()(const Tensor& planes) const {
  PUP_CHECK(planes.dim() == 5 && planes.size(1) == 3 && planes.size(3) == planes.size(4), "Conv3dAware",
            "planes shape: got ", shape_str(planes.shape()), ", expected [B,3,C,H,H]");
  // The third plane is stored [row z][col x]; transposed it becomes (x, z), so that plane i's
  // rows are plane j's rows and its columns plane k's columns, j = i+1, k = i+2 (mod 3).
  std::array<Tensor, 3> L{select(planes, 1, 0), select(planes, 1, 1), transpose(select(planes, 1, 2), 2, 3)};
  std::array<Tensor, 3> out;
  for (int i = 0; i < 3; ++i) {
    const Tensor& li = L[i];
    const Tensor& lj = L[(i + 1) % 3];
    const Tensor& lk = L[(i + 2) % 3];
    const int64_t H = li.size(2), W = li.size(3);
    // jpool[r][s] = mean over w of L_j[s][w]; kpool[r][s] = mean over h of L_k[h][r].
    Tensor jpool = expand(unsqueeze(mean(lj, {3}), 2), {-1, -1, H, -1});
    Tensor kpool = expand(unsqueeze(mean(lk, {2}), 3), {-1, -1, -1, W});
    out[i] = conv2d(concat({li, jpool, kpool}, 1), plane_convs[i].weight, plane_convs[i].bias);
  }
  out[2] = transpose(out[2], 2, 3);
  return stack({out[0], out[1], out[2]}, 1);
}

void ResBlock3dAware::declare(const ParamScope& s, int64_t c_in, int64_t c_out, double gn_eps) {
  in = c_in;
  out = c_out;
  norm1.declare(s.scope("norm1"), in, gn_eps);
  conv1.declare(s.scope("conv1"), {out, in, 3, 3});
  norm_mid.declare(s.scope("norm_mid"), out, gn_eps);
  conv_3daware.declare(s.scope("conv_3daware"), out, out);
  norm2.declare(s.scope("norm2"), out, gn_eps);
  conv2.declare(s.scope("conv2"), {out, out, 3, 3});
  if (in != out) nin_shortcut.declare(s.scope("nin_shortcut"), {out, in, 1, 1});
}

Tensor ResBlock3dAware::operator()(const Tensor& x) const {
  // Norms and 3x3 convs run on the rolled tensor: statistics span all three planes and the zero
  // padding sits only at the outer border, so the kernels reach across plane seams.
  Tensor h = partfield_conv_same(swish(norm1(x)), conv1.weight, conv1.bias);
  h = swish(norm_mid(h));
  h = partfield_roll(conv_3daware(partfield_unroll(h)));
  h = partfield_conv_same(swish(norm2(h)), conv2.weight, conv2.bias);
  Tensor skip = in != out ? conv2d(x, nin_shortcut.weight, nin_shortcut.bias) : x;
  return add(skip, h);
}

void UNetTriplane3dAware::declare(const ParamScope& s, int64_t channels, int64_t depth, int64_t start,
                                  double gn_eps) {
  down_convs.resize(size_t(depth));
  up_convs.resize(size_t(depth - 1));
  int64_t ins = channels, outs = start;
  for (int64_t i = 0; i < depth; ++i) {
    outs = start << i;
    down_convs[size_t(i)].block.declare(s.scope("down_convs." + std::to_string(i) + ".block"), ins, outs, gn_eps);
    down_convs[size_t(i)].downsample = i < depth - 1;
    ins = outs;
  }
  for (int64_t i = 0; i + 1 < depth; ++i) {
    ins = outs;
    outs = ins / 2;
    const ParamScope u = s.scope("up_convs." + std::to_string(i));
    up_convs[size_t(i)].norm1.declare(u.scope("norm1"), ins + outs, gn_eps);
    up_convs[size_t(i)].block.declare(u.scope("block"), ins + outs, outs, gn_eps);
  }
  norm_out.declare(s.scope("norm_out"), outs, gn_eps);
  conv_final.declare(s.scope("conv_final"), {channels, outs, 1, 1});
}

Tensor UNetTriplane3dAware::operator()(const Tensor& planes) const {
  Tensor x = partfield_roll(planes);
  std::vector<Tensor> skips;
  for (const auto& d : down_convs) {
    x = d.block(x);
    skips.push_back(x);
    // Plane heights stay even down to the last pool, so 2x2 windows never straddle a seam and
    // pooling the rolled tensor equals the reference's per-plane pooling.
    if (d.downsample) x = avg_pool2d(x, {2}, {2});
  }
  for (size_t i = 0; i < up_convs.size(); ++i) {
    const Tensor& skip = skips[skips.size() - 2 - i];
    x = concat({upsample_nearest(x, 2), skip}, 1);
    x = up_convs[i].block(up_convs[i].norm1(x));
  }
  x = conv2d(swish(norm_out(x)), conv_final.weight, conv_final.bias);
  return partfield_unroll(x);
}

void TriplaneBlock::declare(const ParamScope& s, int64_t dim, int64_t n_heads, double eps) {
  heads = n_heads;
  norm1.declare(s.scope("norm1"), dim, eps);
  s.param("self_attn.in_proj_weight", &in_proj_weight, {3 * dim, dim});
  out_proj.declare(s.scope("self_attn.out_proj"), dim, dim, false);
  norm2.declare(s.scope("norm2"), dim, eps);
  mlp0.declare(s.scope("mlp.0"), dim, 4 * dim);
  mlp3.declare(s.scope("mlp.3"), 4 * dim, dim);
}

Tensor TriplaneBlock::operator()(const Tensor& x) const {
  const int64_t B = x.size(0), L = x.size(1), D = x.size(2), hd = D / heads;
  Tensor qkv = linear(norm1(x), in_proj_weight);  // [B,L,3D]
  auto part = [&](int64_t i) { return permute(reshape(narrow(qkv, 2, i * D, D), {B, L, heads, hd}), {0, 2, 1, 3}); };
  Tensor q = part(0), k = part(1), v = part(2);
  // Queries in chunks: the attention op builds an [Lq, Lk] score block per head, which at 3072
  // tokens is 38 MB of fresh (page-faulting) memory per head and call, 3x the cost of the
  // arithmetic on these VMs. Blocks of ~8 MB are recycled by the heap instead. Rows are
  // independent, so the result is the same.
  const int64_t chunk =
      std::max<int64_t>(1, std::min(L, std::max<int64_t>(64, (int64_t(1) << 21) / std::max<int64_t>(L, 1))));
  std::vector<Tensor> parts;
  for (int64_t s0 = 0; s0 < L; s0 += chunk)
    parts.push_back(attention(narrow(q, 2, s0, std::min(chunk, L - s0)), k, v, Tensor(), Tensor(), Tensor(), false,
                              1.0 / std::sqrt(double(hd))));
  Tensor o = parts.size() == 1 ? parts[0] : concat(parts, 2);
  Tensor h = add(x, out_proj(reshape(permute(o, {0, 2, 1, 3}), {B, L, D})));
  return add(h, mlp3(gelu(mlp0(norm2(h)))));
}

void TriplaneTransformer::declare(const ParamScope& s, const PartFieldConfig& cfg) {
  const int64_t D = cfg.transformer_dim, r = cfg.triplane_low_res, Cin = cfg.tt_input_dim, T = cfg.triplane_dim;
  low_res = r;
  s.param("pos_embed", &pos_embed, {1, 3 * r * r, D});
  layers.resize(size_t(cfg.transformer_layers));
  for (size_t i = 0; i < layers.size(); ++i)
    layers[i].declare(s.scope("transformer.layers." + std::to_string(i)), D, cfg.transformer_heads,
                      cfg.layer_norm_eps);
  norm.declare(s.scope("transformer.norm"), D, cfg.layer_norm_eps);
  down0.declare(s.scope("downsampler.0"), {D, Cin, 3, 3});
  down3.declare(s.scope("downsampler.3"), {D, D, 3, 3});
  upsampler.declare(s.scope("upsampler"), {D, T, 4, 4}, true, true);
  mlp0.declare(s.scope("mlp.0"), Cin, T);
  mlp2.declare(s.scope("mlp.2"), T, T);
}

Tensor TriplaneTransformer::downsample(const Tensor& planes) const {
  const int64_t B = planes.size(0), P = planes.size(1), C = planes.size(2), H = planes.size(3), W = planes.size(4);
  Tensor x = reshape(planes, {B * P, C, H, W});
  // One plane at a time: the full-resolution conv output is the largest tensor of the encoder
  // (D x R^2 per plane), and the convolution of each image is independent anyway.
  std::vector<Tensor> out;
  for (int64_t i = 0; i < B * P; ++i) {
    Tensor y = narrow(x, 0, i, 1);
    y = max_pool2d(relu(partfield_conv_same(y, down0.weight, down0.bias)), {2}, {2});
    out.push_back(max_pool2d(relu(partfield_conv_same(y, down3.weight, down3.bias)), {2}, {2}));
  }
  Tensor y = concat(out, 0);
  return reshape(y, {B, P, y.size(1), y.size(2), y.size(3)});
}

Tensor TriplaneTransformer::tokens(const Tensor& down) const {
  const int64_t B = down.size(0), D = down.size(2);
  PUP_CHECK(down.size(3) == low_res && down.size(4) == low_res && D == pos_embed.size(2), "TriplaneTransformer",
            "downsampled planes: got ", shape_str(down.shape()), ", expected [B,3,", pos_embed.size(2), ",", low_res,
            ",", low_res, "]");
  Tensor x = add(pos_embed, reshape(permute(down, {0, 1, 3, 4, 2}), {B, 3 * low_res * low_res, D}));
  for (const auto& l : layers) x = l(x);
  return norm(x);
}

Tensor TriplaneTransformer::upsample(const Tensor& tok, int64_t c0, int64_t c1) const {
  const int64_t B = tok.size(0), D = tok.size(2), r = low_res, P = tok.size(1) / (r * r);
  PUP_CHECK(tok.dim() == 3 && P * r * r == tok.size(1), "TriplaneTransformer", "tokens: got ",
            shape_str(tok.shape()), ", expected [B, planes * ", r * r, ", D]");
  const int64_t T = upsampler.weight.size(1);
  if (c1 < 0) c1 = T;
  Tensor x = reshape(permute(reshape(tok, {B, P, r, r, D}), {0, 1, 4, 2, 3}), {B * P, D, r, r});
  Tensor w = upsampler.weight, b = upsampler.bias;
  if (c0 != 0 || c1 != T) {
    w = narrow(w, 1, c0, c1 - c0).contiguous();
    b = narrow(b, 0, c0, c1 - c0).contiguous();
  }
  x = conv_transpose2d(x, w, b, {4});
  return reshape(x, {B, P, x.size(1), x.size(2), x.size(3)});
}

Tensor TriplaneTransformer::pixel_mlp(const Tensor& planes, int64_t c0, int64_t c1) const {
  const int64_t T = mlp2.weight.size(0);
  if (c1 < 0) c1 = T;
  Tensor h = relu(mlp0(permute(planes, {0, 1, 3, 4, 2})));
  Tensor y;
  if (c0 == 0 && c1 == T) {
    y = mlp2(h);
  } else {
    y = linear(h, narrow(mlp2.weight, 0, c0, c1 - c0), narrow(mlp2.bias, 0, c0, c1 - c0));
  }
  return permute(y, {0, 1, 4, 2, 3});
}

Tensor TriplaneTransformer::operator()(const Tensor& planes) const {
  return add(pixel_mlp(planes), upsample(tokens(downsample(planes))));
}

// ---------------------------------------------------------------- PartField

void PartField::declare(const ParamScope& s, const PartFieldConfig& cfg) {
  cfg.validate();
  cfg_ = cfg;
  const ParamScope m = s.scope("model");
  const ParamScope pv = m.scope("pvcnn");
  const auto layers = cfg.pvcnn_layers();
  pc_encoder.resize(layers.size());
  for (size_t i = 0; i < layers.size(); ++i)
    pc_encoder[i].declare(pv.scope("pc_encoder.encoder." + std::to_string(i)), layers[i][0], layers[i][1],
                          layers[i][2]);
  unet.declare(pv.scope("unet_encoder"), cfg.z_triplane_channels, cfg.unet_depth, cfg.unet_start_channels,
               cfg.group_norm_eps);
  triplane_transformer.declare(m.scope("triplane_transformer"), cfg);
  const int64_t nsdf = cfg.sdf_decoder_hidden_layers + 1, w = cfg.sdf_decoder_width;
  sdf_decoder.resize(size_t(nsdf));
  for (int64_t i = 0; i < nsdf; ++i) {
    Shape shape{i + 1 == nsdf ? 1 : w, i == 0 ? cfg.sdf_decoder_in : w};
    m.param("sdf_decoder.layers." + std::to_string(2 * i) + ".weight", &sdf_decoder[size_t(i)], shape);
  }
  m.param("logit_scale", &logit_scale, {1});
  logit_scale = ones({1});
}

void PartField::check_points(const Tensor& points) const {
  const char* where = "PartField";
  PUP_CHECK(!pc_encoder.empty(), where, "not declared");
  check_float(points, where, "points");
  PUP_CHECK(points.dim() == 3 && points.size(2) >= 3 && points.size(1) >= 1, where, "points shape: got ",
            shape_str(points.shape()), ", expected [B,N,>=3] with xyz first");
}

PVConvOutput PartField::pvconv0(const Tensor& X) const {
  const PVConvLayer& l = pc_encoder.at(0);
  const int64_t r = l.resolution;
  PVConvOutput o;
  o.voxel_coords = partfield_voxel_coords(X, r);
  Tensor feat = partfield_point_input(X, l.in);
  o.voxel_grid = partfield_voxelize(feat, partfield_voxel_index(o.voxel_coords, r), r);
  const double eps = cfg_.voxel_norm_eps, slope = cfg_.leaky_slope;
  Tensor v = partfield_conv_same(o.voxel_grid, l.voxel0.weight, l.voxel0.bias);
  v = leaky_relu(instance_norm(v, Tensor(), Tensor(), eps), slope);
  v = partfield_conv_same(v, l.voxel3.weight, l.voxel3.bias);
  o.voxel_feat = leaky_relu(instance_norm(v, Tensor(), Tensor(), eps), slope);
  o.point_branch = relu(instance_norm(conv1d(feat, l.point.weight, l.point.bias), Tensor(), Tensor(),
                                      cfg_.point_norm_eps));
  o.out = add(partfield_devoxelize(o.voxel_feat, o.voxel_coords), o.point_branch);
  return o;
}

Tensor PartField::scatter(const Tensor& X, const Tensor& point_feat) const {
  const int64_t R = cfg_.z_triplane_resolution;
  return partfield_scatter_planes(point_feat, partfield_plane_index(X, R), R);
}

PartFieldTrace PartField::trace(const Tensor& points) const {
  check_points(points);
  NoGrad ng;
  PartFieldTrace t;
  Tensor X = mul(narrow(points, 2, 0, 3), 2.0);
  t.pvconv0 = pvconv0(X);
  t.scattered_planes = scatter(X, t.pvconv0.out);
  t.unet_out = unet(t.scattered_planes);
  t.tt_downsampled = triplane_transformer.downsample(t.unet_out);
  t.tt_tokens = triplane_transformer.tokens(t.tt_downsampled);
  t.planes = add(triplane_transformer.pixel_mlp(t.unet_out), triplane_transformer.upsample(t.tt_tokens));
  t.part_features =
      partfield_sample_triplane(narrow(t.planes, 2, cfg_.sdf_channels, cfg_.part_channels()), X);
  return t;
}

Tensor PartField::point_features(const Tensor& points) const {
  check_points(points);
  NoGrad ng;
  Tensor X = mul(narrow(points, 2, 0, 3), 2.0);
  Tensor planes = unet(scatter(X, pvconv0(X).out));
  const auto& tt = triplane_transformer;
  Tensor tok = tt.tokens(tt.downsample(planes));
  // Plane by plane, and only the part channels (the SDF rows of the last two linear maps are
  // skipped): sampling is a sum over planes, so the full [B,3,T,R,R] output never exists.
  const int64_t c0 = cfg_.sdf_channels, c1 = cfg_.triplane_dim, rr = tt.low_res * tt.low_res;
  Tensor acc;
  for (int64_t pl = 0; pl < 3; ++pl) {
    Tensor part = add(tt.pixel_mlp(narrow(planes, 1, pl, 1), c0, c1), tt.upsample(narrow(tok, 1, pl * rr, rr), c0, c1));
    Tensor f = partfield_sample_plane(select(part, 1, 0), X, pl);
    acc = pl == 0 ? f : add(acc, f);
  }
  return acc;
}

PartFieldModel::PartFieldModel(const PartFieldConfig& cfg, const std::string& prefix) {
  encoder.declare(registry.scope(prefix), cfg);
}

}  // namespace pup::nn
