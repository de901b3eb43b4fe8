#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>

#include "core/pup.h"
#include "fixtures.h"
#include "json_util.h"
#include "gradcheck.h"
#include "io/safetensors.h"
#include "nn/partfield.h"
#include "test_util.h"

using namespace pup;
using pup::test::read_json;
using pup::test::flatten_json;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {

const char* kFixture = "fixtures/skinning_tiny";

std::string fixture_path(const std::string& file) { return test::shared_dir() + "/" + kFixture + "/" + file; }

double max_abs_diff(const Tensor& a, const Tensor& b) {
  INFO("shapes " << shape_str(a.shape()) << " vs " << shape_str(b.shape()));
  REQUIRE(shape_str(a.shape()) == shape_str(b.shape()));
  auto x = a.to_vector<double>(), y = b.to_vector<double>();
  double m = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    double d = std::abs(x[i] - y[i]);
    if (!(d <= m)) m = std::isnan(d) ? std::numeric_limits<double>::infinity() : d;
  }
  return m;
}

nn::PartFieldConfig fixture_config() {
  std::map<std::string, std::string> kv;
  flatten_json(read_json(fixture_path("config.json")).at("partfield"), "", kv);
  return nn::partfield_config_from_strings(kv);
}

// The PartField entries of a checkpoint map, renamed nothing: the model binds them strictly.
TensorMap partfield_entries(const TensorMap& all, const std::string& prefix) {
  TensorMap r;
  for (const auto& [n, t] : all)
    if (n.compare(0, prefix.size(), prefix) == 0) r[n] = t;
  return r;
}

struct Tiny {
  nn::PartFieldConfig cfg;
  TensorMap weights, expected, inputs;
  Tensor points;  // [1, 256, 6]
  Tiny() {
    cfg = fixture_config();
    weights = io::read_safetensors(fixture_path("weights.safetensors")).tensors;
    expected = io::read_safetensors(fixture_path("expected.safetensors")).tensors;
    inputs = io::read_safetensors(fixture_path("inputs.safetensors")).tensors;
    points = unsqueeze(inputs.at("query_points_normal"), 0);
  }
  Tensor want(const std::string& name) const { return unsqueeze(expected.at(name), 0); }
};

// -------------------------------------------------------------- naive twins (double, loops)

// Trilinear border sampling of grid [B,C,r,r,r] at voxel coordinates [B,3,N], reading the grid
// as [c][z][y][x]: the reference's transposed devoxelization written out.
Tensor naive_devoxelize(const Tensor& grid, const Tensor& vc) {
  auto g = grid.contiguous().to_vector<double>();
  auto v = vc.contiguous().to_vector<double>();
  const int64_t B = grid.size(0), C = grid.size(1), r = grid.size(2), N = vc.size(2);
  std::vector<double> out(size_t(B * C * N));
  auto at = [&](int64_t b, int64_t c, int64_t d, int64_t h, int64_t w) {
    return g[size_t((((b * C + c) * r + d) * r + h) * r + w)];
  };
  for (int64_t b = 0; b < B; ++b)
    for (int64_t i = 0; i < N; ++i) {
      double p[3];
      int64_t lo[3];
      double f[3];
      for (int a = 0; a < 3; ++a) {
        p[a] = std::clamp(v[size_t((b * 3 + a) * N + i)], 0.0, double(r - 1));
        lo[a] = std::min<int64_t>(int64_t(std::floor(p[a])), r - 1);
        f[a] = p[a] - double(lo[a]);
      }
      for (int64_t c = 0; c < C; ++c) {
        double s = 0;
        for (int dz = 0; dz < 2; ++dz)
          for (int dy = 0; dy < 2; ++dy)
            for (int dx = 0; dx < 2; ++dx) {
              double wgt = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
              if (wgt == 0) continue;
              s += wgt * at(b, c, std::min(lo[2] + dz, r - 1), std::min(lo[1] + dy, r - 1),
                            std::min(lo[0] + dx, r - 1));
            }
        out[size_t((b * C + c) * N + i)] = s;
      }
    }
  return from_vector<double>(out, {B, C, N});
}

// Mean of feat [B,C,N] per index slot [B,N] -> [B,C,slots].
Tensor naive_bucket_mean(const Tensor& feat, const Tensor& index, int64_t slots) {
  auto f = feat.contiguous().to_vector<double>();
  auto ix = index.contiguous().to_vector<int64_t>();
  const int64_t B = feat.size(0), C = feat.size(1), N = feat.size(2);
  std::vector<double> sum(size_t(B * C * slots), 0.0), cnt(size_t(B * slots), 0.0);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t i = 0; i < N; ++i) {
      int64_t s = ix[size_t(b * N + i)];
      cnt[size_t(b * slots + s)] += 1;
      for (int64_t c = 0; c < C; ++c) sum[size_t((b * C + c) * slots + s)] += f[size_t((b * C + c) * N + i)];
    }
  for (int64_t b = 0; b < B; ++b)
    for (int64_t c = 0; c < C; ++c)
      for (int64_t s = 0; s < slots; ++s) {
        double n = cnt[size_t(b * slots + s)];
        sum[size_t((b * C + c) * slots + s)] = n > 0 ? sum[size_t((b * C + c) * slots + s)] / n : 0.0;
      }
  return from_vector<double>(sum, {B, C, slots});
}

// ConvTriplane3dAware written out from its definition (planes [B,3,C,H,H], weights [Co,3C,1,1]).
Tensor naive_conv3daware(const Tensor& planes, const std::array<nn::ConvParams, 3>& convs) {
  auto p = planes.contiguous().to_vector<double>();
  const int64_t B = planes.size(0), C = planes.size(2), H = planes.size(3);
  const int64_t Co = convs[0].weight.size(0);
  // L_i[c][r][s]; plane 2 read transposed.
  auto L = [&](int64_t b, int i, int64_t c, int64_t r, int64_t s) {
    if (i == 2) std::swap(r, s);
    return p[size_t(((((b * 3 + i) * C + c) * H + r) * H + s))];
  };
  std::vector<double> out(size_t(B * 3 * Co * H * H));
  for (int64_t b = 0; b < B; ++b)
    for (int i = 0; i < 3; ++i) {
      const int j = (i + 1) % 3, k = (i + 2) % 3;
      auto w = convs[size_t(i)].weight.contiguous().to_vector<double>();
      auto bias = convs[size_t(i)].bias.contiguous().to_vector<double>();
      for (int64_t o = 0; o < Co; ++o)
        for (int64_t r = 0; r < H; ++r)
          for (int64_t s = 0; s < H; ++s) {
            double acc = bias[size_t(o)];
            for (int64_t c = 0; c < C; ++c) {
              double jp = 0, kp = 0;
              for (int64_t t = 0; t < H; ++t) {
                jp += L(b, j, c, s, t);  // mean over w of L_j[s][w]
                kp += L(b, k, c, t, r);  // mean over h of L_k[h][r]
              }
              acc += w[size_t(o * 3 * C + c)] * L(b, i, c, r, s) + w[size_t(o * 3 * C + C + c)] * jp / double(H) +
                     w[size_t(o * 3 * C + 2 * C + c)] * kp / double(H);
            }
            // Plane 2's output is transposed back.
            int64_t rr = i == 2 ? s : r, ss = i == 2 ? r : s;
            out[size_t((((b * 3 + i) * Co + o) * H + rr) * H + ss)] = acc;
          }
    }
  return from_vector<double>(out, {B, 3, Co, H, H});
}

// Bilinear align_corners=true border sampling of planes [B,3,C,H,W] at X [B,N,3], summed.
Tensor naive_sample_triplane(const Tensor& planes, const Tensor& X) {
  auto p = planes.contiguous().to_vector<double>();
  auto x = X.contiguous().to_vector<double>();
  const int64_t B = planes.size(0), C = planes.size(2), H = planes.size(3), W = planes.size(4), N = X.size(1);
  const int axes[3][2] = {{0, 1}, {1, 2}, {0, 2}};
  std::vector<double> out(size_t(B * N * C), 0.0);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t n = 0; n < N; ++n)
      for (int pl = 0; pl < 3; ++pl) {
        double u = std::clamp((x[size_t((b * N + n) * 3 + axes[pl][0])] + 1) / 2 * double(W - 1), 0.0, double(W - 1));
        double v = std::clamp((x[size_t((b * N + n) * 3 + axes[pl][1])] + 1) / 2 * double(H - 1), 0.0, double(H - 1));
        int64_t u0 = std::min<int64_t>(int64_t(std::floor(u)), W - 1), v0 = std::min<int64_t>(int64_t(std::floor(v)), H - 1);
        double fu = u - double(u0), fv = v - double(v0);
        int64_t u1 = std::min(u0 + 1, W - 1), v1 = std::min(v0 + 1, H - 1);
        for (int64_t c = 0; c < C; ++c) {
          auto at = [&](int64_t r, int64_t s) { return p[size_t(((((b * 3 + pl) * C + c) * H + r) * W + s))]; };
          out[size_t((b * N + n) * C + c)] += (1 - fv) * ((1 - fu) * at(v0, u0) + fu * at(v0, u1)) +
                                              fv * ((1 - fu) * at(v1, u0) + fu * at(v1, u1));
        }
      }
  return from_vector<double>(out, {B, N, C});
}

void fill64(nn::ConvParams& c, uint64_t& seed, double scale = 0.5) {
  c.weight = rand64(c.weight.shape(), seed++, -scale, scale);
  if (c.bias.defined()) c.bias = rand64(c.bias.shape(), seed++, -0.2, 0.2);
}
void fill64(nn::GroupNormLayer& g, uint64_t& seed) {
  g.weight = add(rand64(g.weight.shape(), seed++, -0.3, 0.3, false), 1.0).requires_grad_();
  g.bias = rand64(g.bias.shape(), seed++, -0.2, 0.2);
}
void fill64(nn::Linear& l, uint64_t& seed) {
  l.weight = rand64(l.weight.shape(), seed++, -0.5, 0.5);
  if (l.bias.defined()) l.bias = rand64(l.bias.shape(), seed++, -0.2, 0.2);
}
void fill64(nn::LayerNorm& l, uint64_t& seed) {
  l.weight = add(rand64(l.weight.shape(), seed++, -0.3, 0.3, false), 1.0).requires_grad_();
  l.bias = rand64(l.bias.shape(), seed++, -0.2, 0.2);
}

// A small f64 configuration for unit tests (every stage at toy size).
nn::PartFieldConfig small_cfg() {
  nn::PartFieldConfig c;
  c.pvcnn_blocks = {{6, 1, 4}, {4, 1, 2}};
  c.z_triplane_channels = 6;
  c.z_triplane_resolution = 8;
  c.unet_depth = 2;
  c.unet_start_channels = 4;
  c.tt_input_dim = 6;
  c.transformer_dim = 8;
  c.transformer_layers = 1;
  c.transformer_heads = 2;
  c.triplane_low_res = 2;
  c.triplane_dim = 10;
  c.sdf_channels = 4;
  c.sdf_decoder_in = 4;
  c.sdf_decoder_width = 3;
  c.sdf_decoder_hidden_layers = 2;
  return c;
}

}  // namespace

// -------------------------------------------------------------- config

TEST_CASE("skin.partfield: full-size defaults and the fixture's reduced config") {
  nn::PartFieldConfig d;
  d.validate();
  CHECK(d.part_channels() == 448);
  CHECK(d.layer0_resolution() == 32);
  CHECK(d.layer0_channels() == 256);
  auto layers = d.pvcnn_layers();
  REQUIRE(layers.size() == 4);
  CHECK(layers[0] == std::array<int64_t, 3>{8, 256, 32});
  CHECK(layers[1] == std::array<int64_t, 3>{256, 128, 16});
  CHECK(layers[2] == std::array<int64_t, 3>{128, 128, 16});
  CHECK(layers[3] == std::array<int64_t, 3>{128, 256, 8});

  CHECK_THROWS_WITH(nn::partfield_config_from_strings({{"triplane_transformer.triplane_low_res", "16"}}),
                    Catch::Contains("triplane_low_res") && Catch::Contains("resolution / 4"));
  CHECK_THROWS_WITH(nn::partfield_config_from_strings({{"triplane_transformer.mha_bias", "true"}}),
                    Catch::Contains("mha_bias"));
  CHECK_THROWS_WITH(nn::partfield_config_from_strings({{"z_triplane_channels", "12x"}}),
                    Catch::Contains("'z_triplane_channels'") && Catch::Contains("12x"));
  CHECK_THROWS_WITH(nn::partfield_config_from_strings({{"split", "[64,30]"}}), Catch::Contains("triplane_dim = 512"));
  CHECK_THROWS_WITH(nn::partfield_config_from_strings({{"pvcnn_blocks", "[[64,1]]"}}), Catch::Contains("triples"));
  CHECK_THROWS_WITH(nn::partfield_config_from_strings({{"z_triplane_channels", "128"}}),
                    Catch::Contains("pvcnn_blocks[0] channels") && Catch::Contains("128"));
  // The yaml's names land on the same fields.
  auto y = nn::partfield_config_from_strings({{"triplane_channels_low", "128"}, {"triplane_channels_high", "512"}});
  CHECK(y.tt_input_dim == 256);
  CHECK(y.triplane_dim == 512);

  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  nn::PartFieldConfig c = fixture_config();
  CHECK(c.pvcnn_blocks.size() == 3);
  CHECK(c.layer0_resolution() == 8);
  CHECK(c.z_triplane_channels == 64);
  CHECK(c.z_triplane_resolution == 16);
  CHECK(c.unet_depth == 2);
  CHECK(c.unet_start_channels == 32);
  CHECK(c.transformer_dim == 64);
  CHECK(c.transformer_layers == 2);
  CHECK(c.transformer_heads == 4);
  CHECK(c.triplane_low_res == 4);
  CHECK(c.triplane_dim == 96);
  CHECK(c.sdf_channels == 64);
  CHECK(c.part_channels() == 32);
  CHECK(c.voxel_norm_eps == 1e-4);
  CHECK(c.point_norm_eps == 1e-5);
  CHECK(c.layer_norm_eps == 1e-6);
  CHECK(c.leaky_slope == 0.1);

  // The same sizes read back from the tiny checkpoint's shapes (heads and resolutions from base).
  TensorMap w = io::read_safetensors(fixture_path("weights.safetensors")).tensors;
  nn::PartFieldConfig base = c;
  base.z_triplane_channels = 1;  // overwritten from the shapes
  base.transformer_dim = 1;
  base.unet_depth = 5;
  nn::PartFieldConfig fw = nn::partfield_config_from_weights(w, "point_embed", base);
  CHECK(fw.z_triplane_channels == 64);
  CHECK(fw.transformer_dim == 64);
  CHECK(fw.unet_depth == 2);
  CHECK(fw.triplane_low_res == 4);
  CHECK(fw.z_triplane_resolution == 16);
  CHECK(fw.pvcnn_blocks[1].out_channels == 8);
  CHECK(fw.sdf_decoder_hidden_layers == 6);
  CHECK_THROWS_WITH(nn::partfield_config_from_weights(w, "nothing_here", c), Catch::Contains("PVConv layers"));
}

// -------------------------------------------------------------- stages against naive twins

TEST_CASE("skin.partfield: shifted-GEMM same convolution equals conv2d and conv3d") {
  NoGrad ng;
  Generator gen(3);
  struct Case {
    Shape x, w;
    bool bias;
  };
  const Case cases[] = {
      {{2, 3, 7, 5}, {4, 3, 3, 3}, true},      // 2-D, batch 2, non-square
      {{1, 5, 6, 6}, {2, 5, 5, 5}, false},     // 5x5 kernel, no bias
      {{1, 4, 9, 3}, {3, 4, 1, 1}, true},      // 1x1
      {{2, 3, 4, 5, 6}, {5, 3, 3, 3, 3}, true},  // 3-D
      {{1, 2, 1, 1, 1}, {2, 2, 3, 3, 3}, true},  // a single voxel: everything is padding
  };
  for (const auto& c : cases) {
    INFO("x " << shape_str(c.x) << " w " << shape_str(c.w));
    Tensor x = uniform(c.x, -1, 1, gen), w = uniform(c.w, -1, 1, gen);
    Tensor b = c.bias ? uniform({c.w[0]}, -1, 1, gen) : Tensor();
    const int64_t p = c.w[2] / 2;
    Tensor want = c.x.size() == 4 ? conv2d(x, w, b, {1}, {p}) : conv3d(x, w, b, {1}, {p});
    Tensor got = nn::partfield_conv_same(x, w, b, 1);  // the GEMM-per-tap path even for thin inputs
    CHECK(max_abs_diff(got, want) < 1e-5);
    CHECK(max_abs_diff(got, zeros_like(got)) > 0.1);  // not trivially zero
  }
  // Non-contiguous input (a transposed view) reads the same values.
  Tensor x = uniform({1, 3, 6, 8}, -1, 1, gen), w = uniform({2, 3, 3, 3}, -1, 1, gen);
  CHECK(max_abs_diff(nn::partfield_conv_same(transpose(transpose(x, 2, 3).contiguous(), 2, 3), w, Tensor(), 1),
                     conv2d(x, w, Tensor(), {1}, {1})) < 1e-5);
  // Wide enough for the default threshold: 64 input channels, 3-D.
  Tensor xw = uniform({1, 64, 3, 4, 5}, -1, 1, gen), ww = uniform({3, 64, 3, 3, 3}, -0.2, 0.2, gen);
  CHECK(max_abs_diff(nn::partfield_conv_same(xw, ww), conv3d(xw, ww, Tensor(), {1}, {1})) < 1e-5);
  // A weight from another layer (wrong input width) goes to conv2d's error.
  CHECK_THROWS_WITH(nn::partfield_conv_same(x, uniform({2, 4, 3, 3}, -1, 1, gen), Tensor(), 1),
                    Catch::Contains("conv2d"));
  CHECK_THROWS_WITH(nn::partfield_conv_same(x, uniform({2, 3, 2, 2}, -1, 1, gen), Tensor(), 1), Catch::Contains("odd"));
}

TEST_CASE("skin.partfield: same convolution falls back to the differentiable conv") {
  // Under autograd (and in f64) it is conv2d itself, so gradients flow.
  CHECK_GRAD([&](const V& in) { return nn::partfield_conv_same(transpose(in[0], 2, 3), in[1], in[2], 1); },
             {rand64({1, 2, 4, 3}, 61), rand64({3, 2, 3, 3}, 62), rand64({3}, 63)});
}

TEST_CASE("skin.partfield: voxel coordinates round half to even and index [x][y][z]") {
  // With r = 8 the voxel coordinate is clamp((X + 1) / 2 * 8, 0, 7); these are exact in f64.
  Tensor X = from_vector<double>({-1.0, 0.0, 1.0,           // -> 0, 4, 8 clamped to 7
                                  -0.875, -0.625, -0.375,   // -> 0.5, 1.5, 2.5 -> 0, 2, 2
                                  0.125, 0.375, 0.625},     // -> 4.5, 5.5, 6.5 -> 4, 6, 6
                                 {1, 3, 3});
  Tensor vc = nn::partfield_voxel_coords(X, 8);
  REQUIRE(shape_str(vc.shape()) == "[1, 3, 3]");
  CHECK(vc.at({0, 0, 0}) == 0.0);
  CHECK(vc.at({0, 1, 0}) == 4.0);
  CHECK(vc.at({0, 2, 0}) == 7.0);
  CHECK(vc.at({0, 0, 1}) == 0.5);
  CHECK(vc.at({0, 1, 1}) == 1.5);
  CHECK(vc.at({0, 2, 1}) == 2.5);
  CHECK(vc.at({0, 0, 2}) == 4.5);
  CHECK(vc.at({0, 1, 2}) == 5.5);
  CHECK(vc.at({0, 2, 2}) == 6.5);
  Tensor idx = nn::partfield_voxel_index(vc, 8);
  CHECK(idx.at({0, 0}) == (0 * 8 + 4) * 8 + 7);
  CHECK(idx.at({0, 1}) == (0 * 8 + 2) * 8 + 2);
  CHECK(idx.at({0, 2}) == (4 * 8 + 6) * 8 + 6);
  // The f32 path gives the same voxels.
  CHECK(max_abs_diff(nn::partfield_voxel_index(nn::partfield_voxel_coords(X.to(DType::F32), 8), 8), idx) == 0);
  CHECK_THROWS_WITH(nn::partfield_voxel_coords(zeros({1, 3, 2}, DType::F64), 8), Catch::Contains("[B,N,3]"));
}

TEST_CASE("skin.partfield: voxelize, devoxelize and plane scatter match loops") {
  const int64_t B = 2, C = 3, N = 40, r = 4, R = 8;
  Tensor X = rand64({B, N, 3}, 1, -1.2, 1.2, false);  // some outside [-1, 1]: clamps and borders
  Tensor feat = rand64({B, C, N}, 2, -1, 1, false);
  Tensor vc = nn::partfield_voxel_coords(X, r);
  Tensor vi = nn::partfield_voxel_index(vc, r);
  Tensor grid = nn::partfield_voxelize(feat, vi, r);
  CHECK(max_abs_diff(reshape(grid, {B, C, r * r * r}), naive_bucket_mean(feat, vi, r * r * r)) < 1e-12);

  Tensor g = rand64({B, C, r, r, r}, 3, -1, 1, false);
  Tensor dv = nn::partfield_devoxelize(g, vc);
  CHECK(max_abs_diff(dv, naive_devoxelize(g, vc)) < 1e-12);
  // Reading the grid untransposed is a different function: the x/z order matters.
  CHECK(max_abs_diff(dv, naive_devoxelize(transpose(g, 2, 4), vc)) > 1e-2);

  Tensor pi = nn::partfield_plane_index(X, R);
  REQUIRE(shape_str(pi.shape()) == "[2, 3, 40]");
  Tensor sp = nn::partfield_scatter_planes(feat, pi, R);
  REQUIRE(shape_str(sp.shape()) == "[2, 3, 3, 8, 8]");
  for (int64_t pl = 0; pl < 3; ++pl)
    CHECK(max_abs_diff(reshape(select(sp, 1, pl), {B, C, R * R}),
                       naive_bucket_mean(feat, select(pi, 1, pl).contiguous(), R * R)) < 1e-12);

  // Hand-computed cells at R = 16: 0 -> 8, the top edge 1 -> 15 (pulled inside), -1 -> 0, and a
  // point just below a cell edge stays in the lower cell because of the 1/(1 + 1e-5) shrink.
  Tensor Xh = from_vector<double>({0.0, 1.0, -1.0, 0.25, 0.5, -0.25}, {1, 2, 3});
  Tensor ph = nn::partfield_plane_index(Xh, 16);
  CHECK(ph.at({0, 0, 0}) == 8 + 16 * 15);  // xy: col x = 8, row y = 15
  CHECK(ph.at({0, 1, 0}) == 15 + 16 * 0);  // yz: col y = 15, row z = 0
  CHECK(ph.at({0, 2, 0}) == 8 + 16 * 0);   // xz: col x = 8, row z = 0
  // X = 0.25 -> p = 0.125 -> u = 0.125 / (1 + 1e-5) + 0.5 -> 9.99998 -> 9, not 10; the shrink
  // pulls negative p up: z -0.25 -> 6.00002 -> 6.
  CHECK(ph.at({0, 0, 1}) == 9 + 16 * 11);  // x 0.25 -> 9; y 0.5 -> 11.99996 -> 11
  CHECK(ph.at({0, 2, 1}) == 9 + 16 * 6);

  // Gradients: voxelize w.r.t. the features (transposed input), devoxelize w.r.t. the grid
  // (non-contiguous permuted input), scatter w.r.t. the features.
  Tensor vc_s = nn::partfield_voxel_coords(rand64({1, 6, 3}, 4, -1, 1, false), 3);
  Tensor vi_s = nn::partfield_voxel_index(vc_s, 3);
  CHECK_GRAD([&](const V& in) { return nn::partfield_voxelize(transpose(in[0], 1, 2), vi_s, 3); },
             {rand64({1, 6, 2}, 5)});
  CHECK_GRAD([&](const V& in) { return nn::partfield_devoxelize(permute(in[0], {0, 1, 4, 3, 2}), vc_s); },
             {rand64({1, 2, 3, 3, 3}, 6)});
  Tensor Xs = rand64({1, 6, 3}, 7, -1, 1, false);
  Tensor pi_s = nn::partfield_plane_index(Xs, 2);
  CHECK_GRAD([&](const V& in) { return nn::partfield_scatter_planes(in[0], pi_s, 2); }, {rand64({1, 2, 6}, 8)});
}

TEST_CASE("skin.partfield: triplane sampling and the 3D-aware conv match loops") {
  const int64_t B = 2, C = 3, H = 5, N = 17;
  Tensor planes = rand64({B, 3, C, H, H}, 11, -1, 1, false);
  Tensor X = rand64({B, N, 3}, 12, -1.1, 1.1, false);  // some beyond the border
  Tensor s = nn::partfield_sample_triplane(planes, X);
  CHECK(max_abs_diff(s, naive_sample_triplane(planes, X)) < 1e-12);
  // Swapping the third plane's reading (z, x) for (x, z) gives something else.
  Tensor swapped = stack({select(planes, 1, 0), select(planes, 1, 1), transpose(select(planes, 1, 2), 2, 3)}, 1);
  CHECK(max_abs_diff(s, naive_sample_triplane(swapped, X)) > 1e-2);

  nn::ParamRegistry reg("conv3daware");
  nn::Conv3dAware conv;
  conv.declare(reg.scope("c"), C, 4);
  uint64_t seed = 20;
  for (auto& p : conv.plane_convs) fill64(p, seed);
  Tensor got = conv(planes);
  CHECK(max_abs_diff(got, naive_conv3daware(planes, conv.plane_convs)) < 1e-12);

  CHECK_GRAD([&](const V& in) { return nn::partfield_sample_triplane(permute(in[0], {0, 1, 2, 4, 3}), in[1]); },
             {rand64({1, 3, 2, 3, 3}, 13), rand64({1, 4, 3}, 14, -0.9, 0.9)});
  CHECK_GRAD([&](const V& in) { return conv(transpose(in[0], 3, 4)); }, {rand64({1, 3, 3, 3, 3}, 15)});
  CHECK_GRAD(
      [&](const V& in) {
        nn::Conv3dAware c2 = conv;
        c2.plane_convs[2].weight = in[1];
        return c2(in[0]);
      },
      {rand64({1, 3, 3, 2, 2}, 16), conv.plane_convs[2].weight.detach().clone().requires_grad_()});
}

TEST_CASE("skin.partfield: ResBlock, UNet and transformer block are differentiable") {
  nn::ParamRegistry reg("small");
  nn::ResBlock3dAware rb;
  rb.declare(reg.scope("rb"), 3, 4, 1e-6);
  uint64_t seed = 40;
  for (auto* g : {&rb.norm1, &rb.norm_mid, &rb.norm2}) fill64(*g, seed);
  for (auto* c : {&rb.conv1, &rb.conv2, &rb.nin_shortcut}) fill64(*c, seed);
  for (auto& c : rb.conv_3daware.plane_convs) fill64(c, seed);
  // Rolled input [1,3,3*2,2] built from a permuted (non-contiguous) tensor.
  CHECK_GRAD([&](const V& in) { return rb(permute(in[0], {0, 1, 3, 2})); }, {rand64({1, 3, 2, 6}, 41)});
  CHECK_GRAD(
      [&](const V& in) {
        nn::ResBlock3dAware b = rb;
        b.norm_mid.weight = in[1];
        b.conv1.weight = in[2];
        return b(in[0]);
      },
      {rand64({1, 3, 6, 2}, 42), rb.norm_mid.weight.detach().clone().requires_grad_(),
       rb.conv1.weight.detach().clone().requires_grad_()});

  nn::PartFieldConfig c = small_cfg();
  nn::ParamRegistry reg2("unet");
  nn::UNetTriplane3dAware unet;
  unet.declare(reg2.scope("u"), 2, 2, 2, 1e-6);
  for (auto& d : unet.down_convs) {
    for (auto* g : {&d.block.norm1, &d.block.norm_mid, &d.block.norm2}) fill64(*g, seed);
    for (auto* cv : {&d.block.conv1, &d.block.conv2}) fill64(*cv, seed);
    if (d.block.nin_shortcut.weight.defined()) fill64(d.block.nin_shortcut, seed);
    for (auto& p : d.block.conv_3daware.plane_convs) fill64(p, seed);
  }
  for (auto& u : unet.up_convs) {
    for (auto* g : {&u.norm1, &u.block.norm1, &u.block.norm_mid, &u.block.norm2}) fill64(*g, seed);
    for (auto* cv : {&u.block.conv1, &u.block.conv2}) fill64(*cv, seed);
    if (u.block.nin_shortcut.weight.defined()) fill64(u.block.nin_shortcut, seed);
    for (auto& p : u.block.conv_3daware.plane_convs) fill64(p, seed);
  }
  fill64(unet.norm_out, seed);
  fill64(unet.conv_final, seed);
  CHECK_GRAD([&](const V& in) { return unet(in[0]); }, {rand64({1, 3, 2, 2, 2}, 43)});

  nn::ParamRegistry reg3("tt");
  nn::TriplaneBlock blk;
  blk.declare(reg3.scope("b"), c.transformer_dim, c.transformer_heads, 1e-6);
  fill64(blk.norm1, seed);
  fill64(blk.norm2, seed);
  fill64(blk.out_proj, seed);
  fill64(blk.mlp0, seed);
  fill64(blk.mlp3, seed);
  blk.in_proj_weight = rand64(blk.in_proj_weight.shape(), seed++, -0.5, 0.5);
  CHECK_GRAD([&](const V& in) { return blk(transpose(in[0], 0, 1)); }, {rand64({3, 2, 8}, 44)});
  CHECK_GRAD(
      [&](const V& in) {
        nn::TriplaneBlock b = blk;
        b.in_proj_weight = in[1];
        return b(in[0]);
      },
      {rand64({1, 3, 8}, 45), blk.in_proj_weight.detach().clone().requires_grad_()});
}

TEST_CASE("skin.partfield: transformer block equals nn.MultiheadAttention written out, chunked or not") {
  nn::ParamRegistry reg("tt");
  nn::TriplaneBlock blk;
  const int64_t D = 8, H = 2, hd = 4;
  blk.declare(reg.scope("b"), D, H, 1e-6);
  uint64_t seed = 70;
  fill64(blk.norm1, seed);
  fill64(blk.norm2, seed);
  fill64(blk.out_proj, seed);
  fill64(blk.mlp0, seed);
  fill64(blk.mlp3, seed);
  blk.in_proj_weight = rand64(blk.in_proj_weight.shape(), seed++, -0.5, 0.5);
  // in_proj rows [0, D) are Q, [D, 2D) K, [2D, 3D) V; heads are consecutive column groups of hd.
  auto naive = [&](const Tensor& x) {
    const int64_t B = x.size(0), L = x.size(1);
    Tensor h = blk.norm1(x);
    auto proj = [&](int64_t i) {
      Tensor w = narrow(blk.in_proj_weight, 0, i * D, D);
      return permute(reshape(matmul(h, t(w)), {B, L, H, hd}), {0, 2, 1, 3});
    };
    Tensor o = attention_reference(proj(0), proj(1), proj(2));
    Tensor y = add(x, matmul(reshape(permute(o, {0, 2, 1, 3}), {B, L, D}), t(blk.out_proj.weight)));
    return add(y, blk.mlp3(gelu(blk.mlp0(blk.norm2(y)))));
  };
  NoGrad ng;
  Tensor small = rand64({2, 5, D}, 71, -1, 1, false);
  CHECK(max_abs_diff(blk(small), naive(small)) < 1e-12);
  // 1600 tokens: the block attends in query chunks (2^21 / 1600 = 1310 rows, then 290).
  Tensor big = rand64({1, 1600, D}, 72, -1, 1, false);
  CHECK(max_abs_diff(blk(big), naive(big)) < 1e-12);
  // K and V swapped in the packing is a different function.
  nn::TriplaneBlock swapped = blk;
  swapped.in_proj_weight = concat({narrow(blk.in_proj_weight, 0, 0, D), narrow(blk.in_proj_weight, 0, 2 * D, D),
                                   narrow(blk.in_proj_weight, 0, D, D)}, 0);
  CHECK(max_abs_diff(swapped(small), naive(small)) > 1e-3);
}

TEST_CASE("skin.partfield: a small model runs every stage in f32 and f64 alike") {
  nn::PartFieldModel m(small_cfg(), "pe");
  // Random weights (the zeros from registration would make every stage trivial).
  Generator gen(5);
  TensorMap w;
  for (auto& [n, t] : m.registry.state_dict()) w[n] = uniform(t.shape(), -0.4, 0.4, gen);
  m.registry.bind(w);
  Tensor pts = uniform({2, 30, 6}, -0.5, 0.5, gen);
  nn::PartFieldTrace t = m.encoder.trace(pts);
  CHECK(shape_str(t.pvconv0.voxel_grid.shape()) == "[2, 8, 4, 4, 4]");
  CHECK(shape_str(t.scattered_planes.shape()) == "[2, 3, 6, 8, 8]");
  CHECK(shape_str(t.tt_downsampled.shape()) == "[2, 3, 8, 2, 2]");
  CHECK(shape_str(t.tt_tokens.shape()) == "[2, 12, 8]");
  CHECK(shape_str(t.planes.shape()) == "[2, 3, 10, 8, 8]");
  CHECK(shape_str(t.part_features.shape()) == "[2, 30, 6]");
  // The fast path (part channels only) equals the traced one.
  Tensor pf = m.encoder.point_features(pts);
  CHECK(max_abs_diff(pf, t.part_features) < 1e-5);
  CHECK(!pf.requires_grad());
  // Batch items are independent: item 1 alone gives the same features.
  Tensor one = m.encoder.point_features(narrow(pts, 0, 1, 1));
  CHECK(max_abs_diff(one, narrow(pf, 0, 1, 1)) < 1e-5);
  // Normals (channels 3..5) are ignored, xyz alone is accepted.
  CHECK(max_abs_diff(m.encoder.point_features(narrow(pts, 2, 0, 3)), pf) == 0.0);
  CHECK_THROWS_WITH(m.encoder.point_features(zeros({30, 3})), Catch::Contains("[B,N,>=3]"));
  CHECK_THROWS_WITH(m.encoder.point_features(zeros({1, 30, 2})), Catch::Contains("[1, 30, 2]"));
}

// -------------------------------------------------------------- golden (reference run)

TEST_CASE("skin.partfield: every intermediate matches the reference run of skinning_tiny") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  Tiny f;
  nn::PartFieldModel m(f.cfg, "point_embed");
  m.registry.bind(partfield_entries(f.weights, "point_embed.model."));  // strict: nothing missing or left over
  nn::PartFieldTrace t = m.encoder.trace(f.points);
  const double tol = 1e-4;  // the fixture README's PartField tolerance
  // Voxel coordinates are exact f32 arithmetic on the same inputs.
  CHECK_CLOSE("pf_voxel_norm_coords", t.pvconv0.voxel_coords, f.want("pf_voxel_norm_coords"), 1e-6);
  CHECK_CLOSE("pf_voxel_grid", t.pvconv0.voxel_grid, f.want("pf_voxel_grid"), tol);
  CHECK_CLOSE("pf_voxel_feat", t.pvconv0.voxel_feat, f.want("pf_voxel_feat"), tol);
  CHECK_CLOSE("pf_point_branch", t.pvconv0.point_branch, f.want("pf_point_branch"), tol);
  CHECK_CLOSE("pf_pvconv0_out", t.pvconv0.out, f.want("pf_pvconv0_out"), tol);
  CHECK_CLOSE("pf_scattered_planes", t.scattered_planes, f.want("pf_scattered_planes"), tol);
  CHECK_CLOSE("pf_unet_out", t.unet_out, f.want("pf_unet_out"), tol);
  CHECK_CLOSE("pf_tt_downsampled", t.tt_downsampled, f.want("pf_tt_downsampled"), tol);
  CHECK_CLOSE("pf_tt_tokens_out", t.tt_tokens, f.want("pf_tt_tokens_out"), tol);
  CHECK_CLOSE("pf_planes", t.planes, f.want("pf_planes"), tol);
  CHECK_CLOSE("part_features", t.part_features, f.want("part_features"), tol);
  CHECK_CLOSE("point_features", m.encoder.point_features(f.points), f.want("part_features"), tol);

  // Each stage from the reference's own input, so an error cannot hide behind an earlier one.
  const auto& tt = m.encoder.triplane_transformer;
  CHECK_CLOSE("unet from reference planes", m.encoder.unet(f.want("pf_scattered_planes")), f.want("pf_unet_out"), tol);
  CHECK_CLOSE("downsampler from reference", tt.downsample(f.want("pf_unet_out")), f.want("pf_tt_downsampled"), tol);
  CHECK_CLOSE("tokens from reference", tt.tokens(f.want("pf_tt_downsampled")), f.want("pf_tt_tokens_out"), tol);
  CHECK_CLOSE("planes from reference",
              add(tt.pixel_mlp(f.want("pf_unet_out")), tt.upsample(f.want("pf_tt_tokens_out"))), f.want("pf_planes"), tol);
  Tensor X = mul(narrow(f.points, 2, 0, 3), 2.0);
  CHECK_CLOSE("sampling from reference",
              nn::partfield_sample_triplane(narrow(f.want("pf_planes"), 2, 64, 32), X), f.want("part_features"), tol);
  CHECK_CLOSE("scatter from reference", m.encoder.scatter(X, f.want("pf_pvconv0_out")), f.want("pf_scattered_planes"),
              tol);
  CHECK_CLOSE("devoxelize from reference",
              add(nn::partfield_devoxelize(f.want("pf_voxel_feat"), f.want("pf_voxel_norm_coords")),
                  f.want("pf_point_branch")),
              f.want("pf_pvconv0_out"), tol);
  // Rows 0..3 sit on half-voxel coordinates: their voxels come from round-half-even.
  Tensor vc = f.want("pf_voxel_norm_coords");
  int halves = 0;
  for (int64_t i = 0; i < 4; ++i)
    for (int64_t a = 0; a < 3; ++a) {
      double v = vc.at({0, a, i});
      halves += (v - std::floor(v)) == 0.5;
    }
  CHECK(halves > 0);
}

// -------------------------------------------------------------- key manifest

TEST_CASE("skin.partfield: full-size model registers exactly the checkpoint's PartField tensors") {
  REQUIRE_SHARED_OR_SKIP("fixtures/key_manifest");
  nn::PartFieldModel m;  // official sizes
  std::map<std::string, std::string> ours;
  int64_t elements = 0;
  for (const auto& s : m.registry.list()) {
    ours[s.name] = shape_str(s.shape);
    elements += shape_numel(s.shape);
  }
  for (const char* file : {"skinning_depth1.json", "skinning_depth2.json"}) {
    INFO(file);
    auto j = read_json(test::shared_dir() + "/fixtures/key_manifest/" + file);
    std::map<std::string, std::string> want;
    for (auto it = j.at("keys").begin(); it != j.at("keys").end(); ++it) {
      if (it.key().rfind("point_embed.model.", 0) != 0) continue;
      want[it.key()] = shape_str(it.value().at("shape").get<Shape>());
      CHECK(it.value().at("kind").get<std::string>() == "parameter");
    }
    std::vector<std::string> missing, unexpected, wrong;
    for (const auto& [n, s] : want) {
      auto o = ours.find(n);
      if (o == ours.end()) missing.push_back(n);
      else if (o->second != s) wrong.push_back(n + " " + o->second + " vs " + s);
    }
    for (const auto& [n, s] : ours)
      if (!want.count(n)) unexpected.push_back(n);
    INFO("missing " << missing.size() << (missing.empty() ? "" : ", first " + missing[0]));
    INFO("unexpected " << unexpected.size() << (unexpected.empty() ? "" : ", first " + unexpected[0]));
    INFO("wrong " << wrong.size() << (wrong.empty() ? "" : ", first " + wrong[0]));
    CHECK(want.size() == 203);
    CHECK(missing.empty());
    CHECK(unexpected.empty());
    CHECK(wrong.empty());
    CHECK(elements == j.at("elements_by_prefix").at("point_embed.model").get<int64_t>());
  }
  // The shapes alone give the default config back.
  TensorMap w;
  for (auto& [n, t] : m.registry.state_dict()) w[n] = t;
  nn::PartFieldConfig base;
  base.transformer_dim = 64;
  base.z_triplane_channels = 64;
  base.tt_input_dim = 64;
  base.pvcnn_blocks[0].out_channels = 64;
  nn::PartFieldConfig c = nn::partfield_config_from_weights(w, "point_embed", base);
  nn::PartFieldConfig d;
  CHECK(c.transformer_dim == d.transformer_dim);
  CHECK(c.z_triplane_channels == d.z_triplane_channels);
  CHECK(c.tt_input_dim == d.tt_input_dim);
  CHECK(c.triplane_dim == d.triplane_dim);
  CHECK(c.unet_depth == d.unet_depth);
  CHECK(c.triplane_low_res == d.triplane_low_res);
  CHECK(c.transformer_layers == d.transformer_layers);
}
