#include <catch2/catch.hpp>

#include <cmath>
#include <fstream>
#include <limits>
#include <numbers>
#include <nlohmann/json.hpp>
#include <set>

#include "core/ops/index.h"
#include "core/pup.h"
#include "fixtures.h"
#include "json_util.h"
#include "gradcheck.h"
#include "io/safetensors.h"
#include "nn/michelangelo.h"
#include "test_util.h"

using namespace pup;
using pup::test::read_json;
using pup::test::json_scalars;
using pup::test::max_abs_diff;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {

const char* kFixture = "fixtures/michelangelo_tiny";

std::string fixture_path(const std::string& file) { return test::shared_dir() + "/" + kFixture + "/" + file; }

Tensor rows(const Tensor& x, int64_t n) { return narrow(x, 0, 0, n); }

// Tiny fixture: config, weights, input and expectations.
struct Tiny {
  nn::MichelangeloConfig cfg;
  TensorMap weights, expected;
  Tensor surface;  // [1, 512, 6]
  Tiny() {
    cfg = nn::michelangelo_config_from_strings(json_scalars(read_json(fixture_path("config.json"))));
    weights = io::read_safetensors(fixture_path("weights.safetensors")).tensors;
    expected = io::read_safetensors(fixture_path("expected.safetensors")).tensors;
    surface = unsqueeze(io::read_safetensors(fixture_path("inputs.safetensors")).tensors.at("surface"), 0);
    // shape_projection's second axis is the CLIP width, which config.json does not record.
    cfg = nn::michelangelo_config_from_weights(weights, "point_encoder", cfg);
  }
  Tensor want(const std::string& name) const { return unsqueeze(expected.at(name), 0); }
};

// Fills every weight of a block with f64 values so the block can be finite-differenced.
void fill64(nn::Linear& l, uint64_t& seed) {
  l.weight = rand64(l.weight.shape(), seed++, -0.6, 0.6);
  if (l.bias.defined()) l.bias = rand64(l.bias.shape(), seed++, -0.2, 0.2);
}
void fill64(nn::LayerNorm& l, uint64_t& seed) {
  l.weight = add(rand64(l.weight.shape(), seed++, -0.3, 0.3, false), 1.0).requires_grad_();
  l.bias = rand64(l.bias.shape(), seed++, -0.2, 0.2);
}

// The attention the reference writes, element by element: per-head slices of the packed
// projection ([q|k|v] or [k|v] of head_dim each), q and k both scaled by d^-1/4, softmax over keys.
Tensor naive_attention(const Tensor& q_packed, int64_t q_off, int64_t q_stride, const Tensor& kv_packed,
                       int64_t k_off, int64_t v_off, int64_t kv_stride, int64_t heads, int64_t D) {
  auto q = q_packed.contiguous().to_vector<double>();
  auto kv = kv_packed.contiguous().to_vector<double>();
  const int64_t B = q_packed.size(0), T = q_packed.size(1), S = kv_packed.size(1);
  const int64_t qw = q_packed.size(2), kw = kv_packed.size(2);
  const double s = 1.0 / std::sqrt(std::sqrt(double(D)));
  std::vector<double> out(size_t(B * T * heads * D), 0.0);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t h = 0; h < heads; ++h)
      for (int64_t t = 0; t < T; ++t) {
        std::vector<double> w(static_cast<size_t>(S));
        double mx = -1e300;
        for (int64_t j = 0; j < S; ++j) {
          double acc = 0;
          for (int64_t c = 0; c < D; ++c)
            acc += q[size_t((b * T + t) * qw + h * q_stride + q_off + c)] * s *
                   kv[size_t((b * S + j) * kw + h * kv_stride + k_off + c)] * s;
          w[size_t(j)] = acc;
          mx = std::max(mx, acc);
        }
        double z = 0;
        for (double& x : w) z += (x = std::exp(x - mx));
        for (int64_t j = 0; j < S; ++j)
          for (int64_t c = 0; c < D; ++c)
            out[size_t(((b * T + t) * heads + h) * D + c)] +=
                w[size_t(j)] / z * kv[size_t((b * S + j) * kw + h * kv_stride + v_off + c)];
      }
  return from_vector<double>(out, {B, T, heads * D});
}

nn::MichelangeloConfig small_cfg() {
  nn::MichelangeloConfig c;
  c.width = 8;
  c.heads = 2;
  c.mlp_ratio = 2;
  c.num_latents = 3;
  c.embed_dim = 2;
  c.num_freqs = 2;
  c.num_encoder_layers = 1;
  c.num_decoder_layers = 1;
  c.projection_dim = 8;
  return c;
}

}  // namespace

TEST_CASE("skeleton.michelangelo: Fourier features are raw xyz then dim-major sin and cos") {
  nn::FourierEmbedder f(3, false, 3);
  CHECK(f.out_dim() == 21);
  CHECK(f.frequencies() == std::vector<double>{1, 2, 4});
  Tensor x = from_vector<double>({0.1, -0.2, 0.3}, {1, 3});
  auto e = f(x).to_vector<double>();
  REQUIRE(e.size() == 21);
  const double xs[3] = {0.1, -0.2, 0.3}, fr[3] = {1, 2, 4};
  for (int d = 0; d < 3; ++d) {
    CHECK(e[size_t(d)] == xs[d]);
    for (int k = 0; k < 3; ++k) {
      CHECK(e[size_t(3 + 3 * d + k)] == Approx(std::sin(xs[d] * fr[k])).margin(1e-15));
      CHECK(e[size_t(12 + 3 * d + k)] == Approx(std::cos(xs[d] * fr[k])).margin(1e-15));
    }
  }
  nn::FourierEmbedder fp(2, true, 3);
  CHECK(fp.frequencies()[1] == Approx(2 * std::numbers::pi));
  CHECK(fp(x).at({0, 4}) == Approx(std::sin(0.1 * 2 * std::numbers::pi)));  // x at frequency 2 pi
  CHECK_THROWS_WITH(f(zeros({2, 4}, DType::F64)), Catch::Contains("FourierEmbedder") && Catch::Contains("[2, 4]"));

  // Gradient through a transposed (non-contiguous) input, with pi frequencies.
  CHECK_GRAD([&](const V& in) { return fp(transpose(in[0], 0, 1)); }, {rand64({3, 4}, 11)});
}

TEST_CASE("skeleton.michelangelo: packed per-head attention matches the reference written out") {
  const int64_t B = 2, T = 3, S = 5, H = 3, D = 4;
  Tensor qkv = rand64({B, T, 3 * H * D}, 21, -1.5, 1.5, false);
  Tensor got = nn::michelangelo_self_attention(qkv, H);
  // Per head h: q = cols [h 3D, h 3D + D), k the next D, v the D after.
  CHECK(max_abs_diff(got, naive_attention(qkv, 0, 3 * D, qkv, D, 2 * D, 3 * D, H, D)) < 1e-12);
  // The [Q_all | K_all | V_all] reading is a different function: the layout matters.
  CHECK(max_abs_diff(got, naive_attention(qkv, 0, D, qkv, H * D, 2 * H * D, D, H, D)) > 1e-3);

  Tensor q = rand64({B, T, H * D}, 22, -1.5, 1.5, false);
  Tensor kv = rand64({B, S, 2 * H * D}, 23, -1.5, 1.5, false);
  Tensor gc = nn::michelangelo_cross_attention(q, kv, H);
  CHECK(max_abs_diff(gc, naive_attention(q, 0, D, kv, 0, D, 2 * D, H, D)) < 1e-12);
  CHECK(max_abs_diff(gc, naive_attention(q, 0, D, kv, 0, H * D, D, H, D)) > 1e-3);

  // f32 agrees with the f64 twin to rounding.
  Tensor g32 = nn::michelangelo_self_attention(qkv.to(DType::F32), H);
  CHECK(max_abs_diff(g32, got) < 1e-5);

  CHECK_THROWS_WITH(nn::michelangelo_self_attention(zeros({1, 2, 10}, DType::F64), 3),
                    Catch::Contains("multiple of 3 * heads"));
  CHECK_THROWS_WITH(nn::michelangelo_cross_attention(q, rand64({B, S, H * D}, 1, -1, 1, false), H),
                    Catch::Contains("kv = 2 q"));

  // Gradients through both packings, from transposed (non-contiguous) packed inputs.
  CHECK_GRAD([&](const V& in) { return nn::michelangelo_self_attention(transpose(in[0], 0, 1), 2); },
             {rand64({3, 2, 12}, 24)});
  CHECK_GRAD(
      [&](const V& in) { return nn::michelangelo_cross_attention(in[0], transpose(in[1], 0, 1), 2); },
      {rand64({2, 3, 4}, 25), rand64({4, 2, 8}, 26)});
}

TEST_CASE("skeleton.michelangelo: cross and self blocks are differentiable in inputs and weights") {
  nn::MichelangeloConfig c = small_cfg();
  nn::ParamRegistry reg("blocks");
  nn::MichelangeloCrossBlock cross;
  nn::MichelangeloSelfBlock self;
  cross.declare(reg.scope("cross"), c);
  self.declare(reg.scope("self"), c);
  uint64_t seed = 100;
  for (nn::LayerNorm* l : {&cross.ln_1, &cross.ln_2, &cross.ln_3, &self.ln_1, &self.ln_2}) fill64(*l, seed);
  for (nn::Linear* l : {&cross.c_q, &cross.c_kv, &cross.c_proj, &cross.mlp.c_fc, &cross.mlp.c_proj, &self.c_qkv,
                        &self.c_proj, &self.mlp.c_fc, &self.mlp.c_proj})
    fill64(*l, seed);
  // The queries broadcast over the batch as the encoder's learned queries do; the data arrives
  // transposed (non-contiguous).
  CHECK_GRAD(
      [&](const V& in) { return cross(expand(in[0], {2, 3, 8}), transpose(in[1], 0, 1)); },
      {rand64({1, 3, 8}, 1), rand64({4, 2, 8}, 2)});
  CHECK_GRAD(
      [&](const V& in) {
        nn::MichelangeloCrossBlock b = cross;
        b.c_kv.weight = in[1];
        b.ln_2.weight = in[2];
        return b(in[0], rand64({2, 4, 8}, 3, -1, 1, false));
      },
      {rand64({2, 3, 8}, 4), cross.c_kv.weight.detach().clone().requires_grad_(),
       cross.ln_2.weight.detach().clone().requires_grad_()});
  CHECK_GRAD([&](const V& in) { return self(transpose(in[0], 0, 1)); }, {rand64({3, 2, 8}, 5)});
  CHECK_GRAD(
      [&](const V& in) {
        nn::MichelangeloSelfBlock b = self;
        b.c_qkv.weight = in[1];
        b.mlp.c_fc.bias = in[2];
        return b(in[0]);
      },
      {rand64({2, 3, 8}, 6), self.c_qkv.weight.detach().clone().requires_grad_(),
       self.mlp.c_fc.bias.detach().clone().requires_grad_()});
}

TEST_CASE("skeleton.michelangelo: config from strings and from checkpoint shapes") {
  nn::MichelangeloConfig d;
  CHECK(d.num_queries() == 257);
  CHECK(d.head_dim() == 64);
  CHECK(d.fourier_dim() == 51);
  CHECK(d.input_dim() == 54);
  auto c = nn::michelangelo_config_from_strings(
      {{"width", "64"}, {"heads", "4"}, {"include_pi", "true"}, {"layernorm_eps", "1e-06"}, {"gelu", "x"}});
  CHECK(c.width == 64);
  CHECK(c.heads == 4);
  CHECK(c.include_pi);
  CHECK(c.layernorm_eps == 1e-6);
  CHECK(c.num_latents == 256);
  CHECK_THROWS_WITH(nn::michelangelo_config_from_strings({{"width", "64x"}}),
                    Catch::Contains("'width'") && Catch::Contains("64x"));
  CHECK_THROWS_WITH(nn::michelangelo_config_from_strings({{"width", "100"}}),
                    Catch::Contains("width / heads") && Catch::Contains("100"));
  CHECK_THROWS_WITH(nn::michelangelo_config_from_strings({{"qkv_bias", "yes"}}), Catch::Contains("true or false"));

  // Shapes of a declared model read back into the same config.
  nn::MichelangeloConfig s = small_cfg();
  s.num_encoder_layers = 2;
  s.num_decoder_layers = 3;
  s.qkv_bias = true;
  nn::MichelangeloModel m(s, "pe");
  TensorMap w;
  for (auto& [n, t] : m.registry.state_dict()) w[n] = t;
  nn::MichelangeloConfig base = small_cfg();
  base.num_latents = 99;
  auto r = nn::michelangelo_config_from_weights(w, "pe", base);
  CHECK(r.num_latents == 3);
  CHECK(r.num_encoder_layers == 2);
  CHECK(r.num_decoder_layers == 3);
  CHECK(r.qkv_bias);
  CHECK(r.point_feats == 3);
  CHECK(r.embed_dim == 2);
  CHECK(r.projection_dim == 8);
  CHECK_THROWS_WITH(nn::michelangelo_config_from_weights(w, "point_encoder", base),
                    Catch::Contains("point_encoder.model.shape_model.encoder.query"));
  nn::MichelangeloConfig many = base;
  many.num_freqs = 20;  // 123 Fourier features cannot fit a 54-wide input_proj
  CHECK_THROWS_WITH(nn::michelangelo_config_from_weights(w, "pe", many), Catch::Contains("input_proj"));
}

TEST_CASE("skeleton.michelangelo: every intermediate equals the reference (michelangelo_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny fx;
  CHECK(fx.cfg.width == 64);
  CHECK(fx.cfg.heads == 4);
  CHECK(fx.cfg.num_latents == 16);
  CHECK(fx.cfg.embed_dim == 8);
  CHECK(fx.cfg.num_encoder_layers == 2);
  CHECK(fx.cfg.num_decoder_layers == 2);
  CHECK(fx.cfg.projection_dim == 64);
  CHECK_FALSE(fx.cfg.qkv_bias);
  CHECK(fx.cfg.use_ln_post);

  nn::MichelangeloModel model(fx.cfg, "point_encoder");
  model.registry.bind(fx.weights);  // strict: every file entry is a registered name and vice versa
  const nn::MichelangeloEncoder& enc = model.encoder;
  NoGrad ng;

  Tensor s4 = narrow(fx.surface, 1, 0, 4);
  CHECK_CLOSE("fourier_first4", enc.fourier(narrow(s4, 2, 0, 3)), fx.want("fourier_first4"), 1e-6);
  CHECK_CLOSE("input_proj_in_first4", enc.point_features(s4), fx.want("input_proj_in_first4"), 1e-6);
  CHECK_CLOSE("input_proj_out_first4", rows(select(enc.embed_points(fx.surface), 0, 0), 4),
              fx.expected.at("input_proj_out_first4"), 1e-4);

  // Chained from the input, as encode() runs it.
  Tensor data = enc.embed_points(fx.surface);
  Tensor q = unsqueeze(enc.query, 0);
  Tensor x = enc.cross_attn(q, data);
  CHECK_CLOSE("cross_attn_out", x, fx.want("cross_attn_out"), 1e-4);
  x = enc.self_attn.resblocks[0](x);
  CHECK_CLOSE("encoder_self_attn_0_out", x, fx.want("encoder_self_attn_0_out"), 1e-4);
  x = enc.self_attn.resblocks[1](x);
  CHECK_CLOSE("encoder_self_attn_1_out", x, fx.want("encoder_self_attn_1_out"), 1e-4);
  Tensor tokens = enc.encode_tokens(fx.surface);
  CHECK_CLOSE("encoder_tokens", tokens, fx.want("encoder_tokens"), 1e-4);
  Tensor raw = narrow(tokens, 1, 1, 16);
  Tensor moments = enc.kl_moments(raw);
  CHECK_CLOSE("pre_kl_moments", moments, fx.want("pre_kl_moments"), 1e-4);
  Tensor mode = narrow(moments, 2, 0, 8);
  CHECK_CLOSE("kl_mode", mode, fx.want("kl_mode"), 1e-4);
  Tensor h = enc.post_kl(mode);
  CHECK_CLOSE("post_kl_out", h, fx.want("post_kl_out"), 1e-4);
  h = enc.transformer.resblocks[0](h);
  CHECK_CLOSE("decoder_block_0_out", h, fx.want("decoder_block_0_out"), 1e-4);
  h = enc.transformer.resblocks[1](h);
  CHECK_CLOSE("decoder_block_1_out", h, fx.want("decoder_block_1_out"), 1e-4);

  // Each stage fed the reference's own previous output, so an error is pinned to its stage.
  CHECK_CLOSE("self block 0 alone", enc.self_attn.resblocks[0](fx.want("cross_attn_out")),
              fx.want("encoder_self_attn_0_out"), 1e-4);
  CHECK_CLOSE("ln_post alone", enc.ln_post(fx.want("encoder_self_attn_1_out")), fx.want("encoder_tokens"), 1e-4);
  CHECK_CLOSE("to_shape_latents alone", enc.to_shape_latents(fx.want("latents_raw")), fx.want("decoded_latents"),
              2e-4);
  CHECK_CLOSE("decoder block 1 alone", enc.transformer.resblocks[1](fx.want("decoder_block_0_out")),
              fx.want("decoder_block_1_out"), 1e-4);

  // The entry point.
  nn::MichelangeloOutput out = enc.encode(fx.surface);
  CHECK_CLOSE("shape_embed", out.shape_embed, fx.want("shape_embed"), 1e-4);
  CHECK_CLOSE("latents_raw", out.raw_latents, fx.want("latents_raw"), 1e-4);
  CHECK_CLOSE("decoded_latents", out.latents, fx.want("decoded_latents"), 2e-4);
  Tensor ctx = out.context();
  CHECK(ctx.shape() == Shape{1, 17, 64});
  CHECK_CLOSE("context head", select(ctx, 1, 0), fx.want("shape_embed"), 1e-4);
  CHECK_CLOSE("context latents", narrow(ctx, 1, 1, 16), fx.want("decoded_latents"), 2e-4);
}

TEST_CASE("skeleton.michelangelo: point order and batching do not change the encoding") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny fx;
  nn::MichelangeloModel model(fx.cfg);
  model.registry.bind(fx.weights);
  const auto& enc = model.encoder;
  Generator g(5);
  Tensor perm = randperm(512, g);
  Tensor shuffled = index_select(fx.surface, 1, perm);
  // A second, different cloud: the first 300 points mirrored in x (normals mirrored too).
  Tensor other = mul(narrow(fx.surface, 1, 0, 300), from_vector<float>({-1, 1, 1, -1, 1, 1}, {6}));
  nn::MichelangeloOutput a = enc.encode(fx.surface), b = enc.encode(shuffled), o = enc.encode(other);
  CHECK(max_abs_diff(a.shape_embed, b.shape_embed) < 2e-5);
  CHECK(max_abs_diff(a.latents, b.latents) < 5e-5);
  CHECK(max_abs_diff(a.latents, o.latents) > 1e-2);  // the comparison can fail

  // Batch of two equal-size clouds: each sample equals its own single run.
  Tensor pair = concat({narrow(fx.surface, 1, 0, 300), other}, 0);
  nn::MichelangeloOutput ab = enc.encode(pair), a300 = enc.encode(narrow(fx.surface, 1, 0, 300));
  CHECK(ab.latents.shape() == Shape{2, 16, 64});
  CHECK(max_abs_diff(narrow(ab.latents, 0, 0, 1), a300.latents) < 1e-5);
  CHECK(max_abs_diff(narrow(ab.latents, 0, 1, 1), o.latents) < 1e-5);
  CHECK(max_abs_diff(narrow(ab.shape_embed, 0, 1, 1), o.shape_embed) < 1e-5);
}

TEST_CASE("skeleton.michelangelo: bad inputs and mismatched checkpoints give clear errors") {
  nn::MichelangeloConfig c = small_cfg();
  nn::MichelangeloModel m(c);
  const auto& enc = m.encoder;
  CHECK_THROWS_WITH(enc.encode(zeros({1, 10, 3})), Catch::Contains("surface shape") && Catch::Contains("[1, 10, 3]"));
  CHECK_THROWS_WITH(enc.encode(zeros({10, 6})), Catch::Contains("surface shape"));
  CHECK_THROWS_WITH(enc.encode(zeros({1, 0, 6})), Catch::Contains("N >= 1"));
  CHECK_THROWS_WITH(enc.encode(zeros({1, 4, 6}, DType::F64)), Catch::Contains("surface dtype"));
  Tensor nan = zeros({1, 4, 6});
  nan.data<float>()[13] = std::numeric_limits<float>::quiet_NaN();
  CHECK_THROWS_WITH(enc.encode(nan), Catch::Contains("value 13") && Catch::Contains("finite"));
  CHECK(enc.encode(zeros({1, 4, 6})).latents.shape() == Shape{1, 3, 8});

  // A shape-only model holds zeros too, and binds like any other.
  nn::MichelangeloModel lazy(c, "point_encoder", true);
  CHECK(lazy.encoder.cross_attn.c_kv.weight.strides() == Shape{0, 0});
  Generator g(3);
  TensorMap rnd;
  for (auto& [n, t] : m.registry.state_dict()) rnd[n] = normal(t.shape(), 0, 0.5, g);
  Tensor cloud = uniform({2, 7, 6}, -1, 1, g);
  CHECK(max_abs_diff(lazy.encoder.encode(cloud).latents, enc.encode(cloud).latents) == 0);
  m.registry.bind(rnd);
  lazy.registry.bind(rnd);
  CHECK(lazy.encoder.cross_attn.c_kv.weight.strides() == Shape{8, 1});
  Tensor la = lazy.encoder.encode(cloud).latents;
  CHECK(max_abs_diff(la, enc.encode(cloud).latents) == 0);
  CHECK(max_abs_diff(la, zeros(la.shape())) > 1e-2);

  nn::MichelangeloEncoder fresh;
  CHECK_THROWS_WITH(fresh.encode(zeros({1, 4, 6})), Catch::Contains("before declare"));

  // A checkpoint of another width and with one encoder block fewer: every problem in one error.
  nn::MichelangeloConfig other = c;
  other.width = 12;
  other.heads = 3;
  other.num_encoder_layers = 0;
  nn::MichelangeloModel wrong(other);
  TensorMap w;
  for (auto& [n, t] : wrong.registry.state_dict()) w[n] = t;
  try {
    m.registry.bind(w);
    FAIL("bind accepted a checkpoint of another width");
  } catch (const Error& e) {
    std::string msg = e.what();
    CHECK_THAT(msg, Catch::Contains("missing     point_encoder.model.shape_model.encoder.self_attn.resblocks.0"));
    CHECK_THAT(msg, Catch::Contains("shape  point_encoder.model.shape_model.encoder.query"));
  }
}

TEST_CASE("skeleton.michelangelo: full-size registry equals the checkpoint key manifests") {
  REQUIRE_SHARED_OR_SKIP("fixtures/key_manifest");
  // Official defaults, shape-only slots: names and shapes without 740 MB of zeros.
  nn::MichelangeloModel model({}, "point_encoder", true);
  std::map<std::string, Shape> ours;
  int64_t elements = 0;
  for (const auto& s : model.registry.list()) {
    ours[s.name] = s.shape;
    elements += shape_numel(s.shape);
    CHECK(s.kind == nn::SlotKind::Parameter);
  }
  CHECK(ours.size() == 308);
  for (const char* file : {"skeleton_joint_token.json", "skeleton_bone_token.json", "skinning_depth1.json"}) {
    INFO(file);
    auto j = read_json(test::shared_dir() + "/fixtures/key_manifest/" + file);
    std::map<std::string, Shape> want;
    for (auto it = j["keys"].begin(); it != j["keys"].end(); ++it)
      if (it.key().rfind("point_encoder.", 0) == 0) want[it.key()] = it.value()["shape"].get<Shape>();
    std::vector<std::string> missing, unused, wrong;
    for (const auto& [n, s] : want) {
      auto f = ours.find(n);
      if (f == ours.end()) missing.push_back(n);
      else if (f->second != s) wrong.push_back(n + " " + shape_str(f->second) + " vs " + shape_str(s));
    }
    for (const auto& [n, s] : ours)
      if (!want.count(n)) unused.push_back(n);
    CHECK(missing == std::vector<std::string>{});
    CHECK(unused == std::vector<std::string>{});
    CHECK(wrong == std::vector<std::string>{});
    CHECK(elements == j["elements_by_prefix"]["point_encoder.model"].get<int64_t>());
    for (const auto& np : j["non_persistent_buffers_not_in_state_dict"])
      CHECK(ours.count(np.get<std::string>()) == 0);
  }
}
