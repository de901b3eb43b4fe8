#include <catch2/catch.hpp>

#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <numbers>

#include "core/pup.h"
#include "fixtures.h"
#include "json_util.h"
#include "gradcheck.h"
#include "io/safetensors.h"
#include "nn/skinning_net.h"
#include "test_util.h"

using namespace pup;
using pup::test::read_json;
using pup::test::json_scalars;
using pup::test::max_abs_diff;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {

const char* kFixture = "fixtures/skinning_tiny";

std::string fixture_path(const std::string& file) { return test::shared_dir() + "/" + kFixture + "/" + file; }

nn::SkinningConfig fixture_config(const nlohmann::json& j) {
  auto kv = json_scalars(j, /*with_floats=*/false);
  kv["proj_in_features"] = std::to_string(j.at("partfield").at("proj_in_features").get<int64_t>());
  return nn::skinning_config_from_strings(kv);
}

// The network of the tiny fixture, bound to its weights (encoders' tensors ignored here).
struct Tiny {
  nn::SkinningConfig cfg;
  TensorMap weights, inputs, expected;
  nn::ParamRegistry registry{"SkinningNet"};
  nn::SkinningNet net;
  Tiny() {
    cfg = fixture_config(read_json(fixture_path("config.json")));
    weights = io::read_safetensors(fixture_path("weights.safetensors")).tensors;
    inputs = io::read_safetensors(fixture_path("inputs.safetensors")).tensors;
    expected = io::read_safetensors(fixture_path("expected.safetensors")).tensors;
    net.declare(registry.scope(""), cfg);
    nn::BindOptions o;
    o.ignore_prefixes = {"point_encoder.", "point_embed."};
    registry.bind(weights, o);
  }
  const Tensor& in(const std::string& n) const { return inputs.at(n); }
  const Tensor& want(const std::string& n) const { return expected.at(n); }
  Tensor valid() const { return nn::as_joint_mask(in("valid_joints_mask")); }
};

// The reference's Attention.forward written out per element in double: scores q.k * d^-1/2 +
// bias, -FLT_MAX fills for masked queries (whole row) and masked keys, softmax, weighted values.
// q [Lq, H*D], k/v [Lk, H*D], bias [Lq, Lk, H] or empty, masks 0/1 or empty.
std::vector<double> naive_reference_attention(const std::vector<double>& q, const std::vector<double>& k,
                                              const std::vector<double>& v, int64_t Lq, int64_t Lk,
                                              int64_t H, int64_t D, const std::vector<double>& bias,
                                              const std::vector<uint8_t>& qmask,
                                              const std::vector<uint8_t>& kmask) {
  const double lowest = -double(std::numeric_limits<float>::max());
  std::vector<double> out(size_t(Lq * H * D), 0.0);
  for (int64_t h = 0; h < H; ++h)
    for (int64_t i = 0; i < Lq; ++i) {
      std::vector<double> s(static_cast<size_t>(Lk));
      for (int64_t j = 0; j < Lk; ++j) {
        double acc = 0;
        for (int64_t c = 0; c < D; ++c) acc += q[size_t(i * H * D + h * D + c)] * k[size_t(j * H * D + h * D + c)];
        acc /= std::sqrt(double(D));
        if (!bias.empty()) acc += bias[size_t((i * Lk + j) * H + h)];
        if (!qmask.empty() && !qmask[size_t(i)]) acc = lowest;
        if (!kmask.empty() && !kmask[size_t(j)]) acc = lowest;
        s[size_t(j)] = acc;
      }
      double m = -std::numeric_limits<double>::infinity();
      for (double x : s) m = std::max(m, x);
      double z = 0;
      for (double& x : s) z += (x = std::exp(x - m));
      for (int64_t j = 0; j < Lk; ++j)
        for (int64_t c = 0; c < D; ++c)
          out[size_t(i * H * D + h * D + c)] += s[size_t(j)] / z * v[size_t(j * H * D + h * D + c)];
    }
  return out;
}

// f64 weights for gradient checks.
void to64(nn::Linear& l, uint64_t& seed) {
  l.weight = rand64(l.weight.shape(), seed++, -0.6, 0.6, false);
  if (l.bias.defined()) l.bias = rand64(l.bias.shape(), seed++, -0.2, 0.2, false);
}
void to64(nn::LayerNorm& l, uint64_t& seed) {
  l.weight = add(rand64(l.weight.shape(), seed++, -0.3, 0.3, false), 1.0);
  l.bias = rand64(l.bias.shape(), seed++, -0.2, 0.2, false);
}
void to64(nn::SkinAttention& a, uint64_t& seed) {
  to64(a.norm, seed);
  to64(a.norm_context, seed);
  to64(a.to_q, seed);
  to64(a.to_kv, seed);
  to64(a.to_out, seed);
}
void to64(nn::SkinFeedForward& f, uint64_t& seed) {
  to64(f.norm, seed);
  to64(f.net0, seed);
  to64(f.net2, seed);
}
void to64(nn::SkinningBlock& b, uint64_t& seed) {
  for (auto* a : {&b.self_attn_j, &b.cross_attn_ps, &b.cross_attn_js, &b.cross_attn_jp, &b.cross_attn_pj}) to64(*a, seed);
  for (auto* f : {&b.ff_j, &b.ff_ps, &b.ff_js, &b.ff_jp, &b.ff_pj}) to64(*f, seed);
  b.rel_pos_embedding.weight = rand64(b.rel_pos_embedding.weight.shape(), seed++, -1, 1, false);
  to64(b.rel_pos_proj, seed);
  b.rel_pos_scale = from_vector<double>({0.7}, {1});
}

nn::SkinningConfig small_config() {
  nn::SkinningConfig c;
  c.dim = 8;
  c.heads = 2;
  c.dim_head = 3;
  c.ff_mult = 2;
  c.depth = 2;
  c.max_joints = 5;
  c.point_embed_hidden = 12;
  c.part_feature_dim = 4;
  c.taja_bins = 4;
  c.rel_pos_dim = 3;
  return c;
}

// 5 joint slots, the last two padding; joint 2 is disconnected from 0-1.
Tensor small_valid() { return from_vector<uint8_t>({1, 1, 1, 0, 0}, {1, 5}, DType::Bool); }
Tensor small_dist() {
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> d(25, 999.0);
  double real[3][3] = {{0, 1, inf}, {1, 0, inf}, {inf, inf, 0}};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) d[size_t(i * 5 + j)] = real[i][j];
  return from_vector<double>(d, {1, 5, 5});
}

}  // namespace

// -------------------------------------------------------------- layers against hand-made references

TEST_CASE("skin.net: PointEmbed basis is block-diagonal pi 2^k and the embedding is sin | cos | x") {
  Tensor b = nn::PointEmbed::reference_basis(48);
  REQUIRE(b.shape() == Shape{6, 24});
  for (int64_t i = 0; i < 6; ++i)
    for (int64_t c = 0; c < 24; ++c) {
      double want = (c / 4 == i) ? std::ldexp(1.0, int(c % 4)) * double(float(std::numbers::pi)) : 0.0;
      CHECK(b.at({i, c}) == Approx(want).epsilon(1e-7));
    }
  nn::ParamRegistry reg;
  nn::PointEmbed pe;
  pe.declare(reg.scope("pe"), 12, 3);
  CHECK(reg.list()[0].name == "pe.basis");
  CHECK(reg.list()[0].kind == nn::SlotKind::Buffer);
  // Identity-like mlp so the output shows the features: out_c = sum_k W[c][k] feat_k.
  Generator g(5);
  pe.mlp.weight = uniform({3, 18}, -1, 1, g);
  pe.mlp.bias = uniform({3}, -1, 1, g);
  Tensor x = uniform({2, 4, 6}, -0.5, 0.5, g);
  Tensor y = pe(x);
  REQUIRE(y.shape() == Shape{2, 4, 3});
  auto W = pe.mlp.weight.to_vector<double>();
  auto bias = pe.mlp.bias.to_vector<double>();
  for (int64_t n = 0; n < 4; ++n) {
    std::vector<double> feat(18, 0.0);
    for (int64_t i = 0; i < 6; ++i) {
      double xi = x.at({1, n, i});
      feat[size_t(i)] = std::sin(xi * std::numbers::pi);        // F = 1: one frequency per axis
      feat[size_t(6 + i)] = std::cos(xi * std::numbers::pi);
      feat[size_t(12 + i)] = xi;
    }
    for (int64_t c = 0; c < 3; ++c) {
      double acc = bias[size_t(c)];
      for (int64_t k = 0; k < 18; ++k) acc += W[size_t(c * 18 + k)] * feat[size_t(k)];
      CHECK(y.at({1, n, c}) == Approx(acc).margin(1e-5));
    }
  }
}

TEST_CASE("skin.net: attention with the reference's -FLT_MAX masks matches the per-element twin") {
  nn::SkinningConfig c = small_config();
  nn::ParamRegistry reg;
  nn::SkinAttention att;
  att.declare(reg.scope("a"), c);
  uint64_t seed = 100;
  to64(att, seed);
  const int64_t Lq = 5, Lk = 4, H = c.heads, D = c.dim_head;
  Tensor x = rand64({1, Lq, c.dim}, 1, -1, 1, false), ctx = rand64({1, Lk, c.dim}, 2, -1, 1, false);
  Tensor bias = rand64({1, Lq, Lk, H}, 3, -1, 1, false);
  std::vector<uint8_t> qm{1, 0, 1, 1, 0}, km{1, 1, 0, 1};
  Tensor qmask = from_vector<uint8_t>(qm, {1, Lq}, DType::Bool), kmask = from_vector<uint8_t>(km, {1, Lk}, DType::Bool);
  // The same projections the layer makes, then the reference's attention written out.
  auto q = att.to_q(att.norm(x)).to_vector<double>();
  auto kv = att.to_kv(att.norm_context(ctx));
  auto k = narrow(kv, 2, 0, H * D).contiguous().to_vector<double>();
  auto v = narrow(kv, 2, H * D, H * D).contiguous().to_vector<double>();
  auto check = [&](const Tensor& got, const std::vector<double>& heads_out) {
    Tensor want = att.to_out(from_vector<double>(heads_out, {1, Lq, H * D}));
    CHECK(max_abs_diff(got, want) < 1e-12);
  };
  SECTION("query mask: padded rows attend uniformly to every key") {
    check(att(x, ctx, qmask), naive_reference_attention(q, k, v, Lq, Lk, H, D, {}, qm, {}));
  }
  SECTION("key mask and per-head bias") {
    check(att(x, ctx, Tensor(), kmask, bias),
          naive_reference_attention(q, k, v, Lq, Lk, H, D, bias.to_vector<double>(), {}, km));
  }
  SECTION("both masks: a padded query ignores the key mask too") {
    check(att(x, ctx, qmask, kmask), naive_reference_attention(q, k, v, Lq, Lk, H, D, {}, qm, km));
  }
}

TEST_CASE("skin.net: TAJA bias bins hop counts, maps inf to the last bin and zeroes padding") {
  nn::SkinningConfig c = small_config();
  nn::ParamRegistry reg;
  nn::SkinningBlock blk;
  blk.declare(reg.scope("b"), c);
  uint64_t seed = 7;
  to64(blk, seed);
  Tensor d = small_dist();
  d.data<double>()[1] = 7.0;  // beyond the 4 bins: clamps to bin 3 like inf
  Tensor bias = blk.taja_bias(small_valid(), d);
  REQUIRE(bias.shape() == Shape{1, 5, 5, 2});
  auto E = blk.rel_pos_embedding.weight.to_vector<double>();
  auto W = blk.rel_pos_proj.weight.to_vector<double>();
  auto pb = blk.rel_pos_proj.bias.to_vector<double>();
  int expect_bin[3][3] = {{0, 3, 3}, {1, 0, 3}, {3, 3, 0}};
  for (int64_t i = 0; i < 5; ++i)
    for (int64_t j = 0; j < 5; ++j)
      for (int64_t h = 0; h < 2; ++h) {
        double want = 0;
        if (i < 3 && j < 3) {
          int bin = expect_bin[i][j];
          want = pb[size_t(h)];
          for (int64_t r = 0; r < 3; ++r) want += W[size_t(h * 3 + r)] * E[size_t(bin * 3 + r)];
          want *= 0.7;
        }
        INFO("i " << i << " j " << j << " h " << h);
        CHECK(bias.at({0, i, j, h}) == Approx(want).margin(1e-12));
      }
  Tensor nan_d = small_dist();
  nan_d.data<double>()[2] = std::nan("");
  CHECK_THROWS_WITH(blk.taja_bias(small_valid(), nan_d), Catch::Contains("got NaN"));
}

TEST_CASE("skin.net: gradient checks of attention, feed-forward, PointEmbed, block and head") {
  nn::SkinningConfig c = small_config();
  nn::ParamRegistry reg;
  nn::SkinningBlock blk;
  blk.declare(reg.scope("b"), c);
  uint64_t seed = 300;
  to64(blk, seed);
  Tensor valid = small_valid(), dist = small_dist();

  // Attention: the context is a transposed view, the bias broadcasts over the batch.
  CHECK_GRAD(
      [&](const V& a) {
        Tensor ctx = transpose(a[1], 1, 2);
        return blk.cross_attn_js(a[0], ctx, valid, Tensor(), a[2]);
      },
      {rand64({2, 5, 8}, 1), rand64({2, 8, 5}, 2), rand64({1, 5, 5, 2}, 3)});
  CHECK_GRAD([&](const V& a) { return blk.self_attn_j(a[0], a[0], Tensor(), valid, a[1]); },
             {rand64({1, 5, 8}, 4), rand64({1, 5, 5, 2}, 5)});
  CHECK_GRAD([&](const V& a) { return blk.ff_ps(narrow(a[0], 1, 1, 3)); }, {rand64({2, 5, 8}, 6)});

  nn::PointEmbed pe;
  pe.declare(reg.scope("pe"), 12, 8);
  pe.basis = pe.basis.to(DType::F64);
  to64(pe.mlp, seed);
  CHECK_GRAD([&](const V& a) { return pe(transpose(a[0], 0, 1)); }, {rand64({6, 3}, 7, -0.5, 0.5)});

  // The whole block, in its inputs and in the TAJA weights.
  CHECK_GRAD(
      [&](const V& a) {
        nn::SkinningBlock b = blk;
        b.rel_pos_embedding.weight = a[3];
        b.rel_pos_scale = a[4];
        auto pj = b(a[0], a[1], a[2], valid, dist);
        return concat({pj.first, pj.second}, 1);
      },
      {rand64({1, 6, 8}, 8), rand64({1, 5, 8}, 9), rand64({1, 3, 8}, 10), rand64({4, 3}, 11),
       rand64({1}, 12, 0.3, 0.9)});

  // Cosine softmax head, in the features and in alpha (negative on purpose: |alpha| is used).
  CHECK_GRAD([](const V& a) { return nn::skinning_softmax(nn::skinning_cosine(a[0], a[1]), a[2]); },
             {rand64({1, 4, 8}, 13), rand64({1, 5, 8}, 14), from_vector<double>({-3.0}, {}).requires_grad_()});
}

TEST_CASE("skin.net: padded joint slots change nothing but their own outputs") {
  // The valid joints' tokens must not depend on what sits in padded slots (keys are masked), while
  // a padded slot's own output is the reference's uniform-attention value, not zeros.
  nn::SkinningConfig c = small_config();
  nn::ParamRegistry reg;
  nn::SkinningBlock blk;
  blk.declare(reg.scope("b"), c);
  uint64_t seed = 500;
  to64(blk, seed);
  Tensor P = rand64({1, 6, 8}, 20, -1, 1, false), S = rand64({1, 3, 8}, 21, -1, 1, false);
  Tensor J = rand64({1, 5, 8}, 22, -1, 1, false);
  Tensor J2 = J.clone();
  for (int64_t i = 3; i < 5; ++i)
    for (int64_t ch = 0; ch < 8; ++ch) J2.data<double>()[i * 8 + ch] += 5.0;
  auto a = blk(P, J, S, small_valid(), small_dist());
  auto b = blk(P, J2, S, small_valid(), small_dist());
  CHECK(max_abs_diff(a.first, b.first) < 1e-12);
  CHECK(max_abs_diff(narrow(a.second, 1, 0, 3), narrow(b.second, 1, 0, 3)) < 1e-12);
  CHECK(max_abs_diff(narrow(a.second, 1, 3, 2), narrow(b.second, 1, 3, 2)) > 1e-3);
}

// -------------------------------------------------------------- golden: skinning_tiny

TEST_CASE("skin.net: config from config.json equals the one the checkpoint shapes give") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny t;
  nn::SkinningConfig w = nn::skinning_config_from_weights(t.weights, t.cfg);
  for (const nn::SkinningConfig* c : {&t.cfg, &w}) {
    CHECK(c->dim == 64);
    CHECK(c->heads == 2);
    CHECK(c->dim_head == 32);
    CHECK(c->ff_mult == 4);
    CHECK(c->depth == 2);
    CHECK(c->max_joints == 70);
    CHECK(c->taja_bins == 10);
    CHECK(c->rel_pos_dim == 16);
    CHECK(c->point_embed_hidden == 48);
    CHECK(c->part_feature_dim == 32);
    CHECK(c->use_taja);
  }
  // The basis buffer in the checkpoint is the constructor's.
  CHECK(max_abs_diff(t.weights.at("skeleton_condition.basis"), nn::PointEmbed::reference_basis(48)) == 0);
  CHECK(max_abs_diff(t.weights.at("point_embed_pe.basis"), nn::PointEmbed::reference_basis(48)) == 0);
  CHECK(t.net.scale.item() == Approx(-40.0));
}

TEST_CASE("skin.net: point and joint tokens equal the reference (skinning_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny t;
  NoGrad ng;
  nn::SkinningTrace tr;
  Tensor P = t.net.point_tokens(t.want("part_features"), t.in("query_points_normal"), &tr);
  CHECK_CLOSE("proj_out", tr.proj_out, t.want("proj_out"), 1e-4);
  CHECK_CLOSE("point_pe_out", tr.point_pe_out, t.want("point_pe_out"), 1e-4);
  CHECK_CLOSE("block0_point_in", P, t.want("block0_point_in"), 1e-4);
  CHECK_CLOSE("joint_embed", t.net.joint_tokens(t.in("bone_coor")), t.want("joint_embed"), 1e-4);
  CHECK_CLOSE("block0_joint_in", t.want("joint_embed"), t.want("block0_joint_in"), 0);
}

TEST_CASE("skin.net: every block intermediate equals the reference (skinning_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny t;
  NoGrad ng;
  Tensor valid = unsqueeze(t.valid(), 0), dist = unsqueeze(t.in("graph_dist"), 0);
  Tensor S = unsqueeze(t.want("shape_context"), 0);
  for (int b = 0; b < 2; ++b) {
    std::string p = "block" + std::to_string(b) + "_";
    INFO(p);
    nn::SkinBlockTrace tr;
    // Each block from the reference's own inputs, so an error shows up in the block that makes it.
    t.net.blocks[size_t(b)](unsqueeze(t.want(p + "point_in"), 0), unsqueeze(t.want(p + "joint_in"), 0), S, valid,
                            dist, &tr);
    auto cmp = [&](const char* name, const Tensor& got, double tol) {
      CHECK_CLOSE(p + name, squeeze(got, 0), t.want(p + name), tol);
    };
    cmp("taja_bias", tr.taja_bias, 1e-5);
    cmp("self_attn_j_out", tr.self_attn_j_out, 5e-4);
    cmp("ff_j_out", tr.ff_j_out, 5e-4);
    cmp("joint_enhance", tr.joint_enhance, 5e-4);
    cmp("cross_attn_ps_out", tr.cross_attn_ps_out, 5e-4);
    cmp("ff_ps_out", tr.ff_ps_out, 5e-4);
    cmp("point_context", tr.point_context, 5e-4);
    cmp("cross_attn_js_out", tr.cross_attn_js_out, 5e-4);
    cmp("ff_js_out", tr.ff_js_out, 5e-4);
    cmp("joint_context", tr.joint_context, 5e-4);
    cmp("cross_attn_jp_out", tr.cross_attn_jp_out, 5e-4);
    cmp("ff_jp_out", tr.ff_jp_out, 5e-4);
    cmp("cross_attn_pj_out", tr.cross_attn_pj_out, 5e-4);
    cmp("ff_pj_out", tr.ff_pj_out, 5e-4);
    cmp("point_out", tr.point_final, 5e-4);
    cmp("joint_out", tr.joint_refine, 5e-4);
  }
  CHECK_CLOSE("block1_point_in", t.want("block0_point_out"), t.want("block1_point_in"), 0);
}

TEST_CASE("skin.net: weights from the encoders' outputs equal the reference (skinning_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny t;
  NoGrad ng;
  nn::SkinningTrace tr;
  Tensor w = t.net.forward(t.want("part_features"), t.in("query_points_normal"), t.in("bone_coor"),
                           t.want("shape_context"), t.in("valid_joints_mask"), t.in("graph_dist"), &tr);
  REQUIRE(w.shape() == Shape{256, 70});
  CHECK_CLOSE("block1_point_out", squeeze(tr.blocks[1].point_final, 0), t.want("block1_point_out"), 5e-4);
  CHECK_CLOSE("block1_joint_out", squeeze(tr.blocks[1].joint_refine, 0), t.want("block1_joint_out"), 5e-4);
  CHECK_CLOSE("cos_scores", squeeze(tr.cos_scores, 0), t.want("cos_scores"), 1e-5);
  CHECK_CLOSE("skin_weights", w, t.want("skin_weights"), 1e-5);
  // Rows are distributions over all 70 slots, padding included.
  Tensor rs = sum(w, {1});
  CHECK_CLOSE("row sums", rs, ones({256}), 1e-5);
  CHECK(sum(narrow(w, 1, 9, 61)).item() > 0);
}

TEST_CASE("skin.net: batching and point order do not change the weights") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny t;
  NoGrad ng;
  Tensor pf = t.want("part_features"), q = t.in("query_points_normal");
  Tensor w1 = t.net.forward(pf, q, t.in("bone_coor"), t.want("shape_context"), t.valid(), t.in("graph_dist"));
  Tensor perm = flip(arange(256), {0});
  auto b2 = [](const Tensor& a, const Tensor& b) { return stack({a, b}, 0); };
  Tensor w2 = t.net.forward(b2(pf, index_select(pf, 0, perm)), b2(q, index_select(q, 0, perm)),
                            b2(t.in("bone_coor"), t.in("bone_coor")), b2(t.want("shape_context"), t.want("shape_context")),
                            b2(t.valid(), t.valid()), b2(t.in("graph_dist"), t.in("graph_dist")));
  REQUIRE(w2.shape() == Shape{2, 256, 70});
  CHECK(max_abs_diff(select(w2, 0, 0), w1) < 1e-6);
  CHECK(max_abs_diff(index_select(select(w2, 0, 1), 0, perm), w1) < 2e-5);
}

TEST_CASE("skin.net: mismatched inputs and checkpoints give clear errors") {
  nn::SkinningConfig c = small_config();
  nn::ParamRegistry reg;
  nn::SkinningNet net;
  net.declare(reg.scope(""), c);
  Tensor pf = zeros({6, 4}), q = zeros({6, 6}), bc = zeros({5, 6}), sc = zeros({3, 8});
  Tensor valid = from_vector<int64_t>({1, 1, 1, 0, 0}, {5}), gd = zeros({5, 5});
  CHECK(net.forward(pf, q, bc, sc, valid, gd).shape() == Shape{6, 5});
  CHECK_THROWS_WITH(net.forward(zeros({6, 5}), q, bc, sc, valid, gd), Catch::Contains("part_features: got f32[1, 6, 5]"));
  CHECK_THROWS_WITH(net.forward(pf, zeros({6, 3}), bc, sc, valid, gd), Catch::Contains("query_points_normal"));
  CHECK_THROWS_WITH(net.forward(pf, q, bc, zeros({3, 9}), valid, gd), Catch::Contains("shape_context"));
  CHECK_THROWS_WITH(net.forward(pf, q, bc, sc, zeros({4}), gd), Catch::Contains("valid mask"));
  CHECK_THROWS_WITH(net.forward(pf, q, bc, sc, valid, zeros({5, 4})), Catch::Contains("graph_dist"));
  CHECK_THROWS_WITH(net.forward(pf, q, unsqueeze(bc, 0), sc, valid, gd), Catch::Contains("unbatched"));
  nn::SkinningConfig bad = c;
  bad.point_embed_hidden = 10;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("point_embed_hidden: got 10"));
  CHECK_THROWS_WITH(nn::skinning_config_from_strings({{"depth", "two"}}), Catch::Contains("'depth': got \"two\""));
  // A checkpoint of a different width names every wrong tensor.
  nn::ParamRegistry other;
  nn::SkinningNet wide;
  nn::SkinningConfig c2 = c;
  c2.dim = 12;
  c2.depth = 1;
  wide.declare(other.scope(""), c2);
  TensorMap w;
  for (auto& [n, t] : other.state_dict()) w[n] = t;
  try {
    reg.bind(w);
    FAIL("bind accepted a checkpoint of another width");
  } catch (const Error& e) {
    std::string msg = e.what();
    CHECK_THAT(msg, Catch::Contains("skeleton_condition.mlp.weight"));
    CHECK_THAT(msg, Catch::Contains("blocks.1.ff_pj.norm.weight"));
  }
  CHECK_THROWS_WITH(nn::skinning_config_from_weights({}), Catch::Contains("missing tensor 'skeleton_condition.mlp.weight'"));
}

// -------------------------------------------------------------- key manifest

TEST_CASE("skin.net: full-size depth 1 and 2 register exactly the checkpoint's own tensors") {
  REQUIRE_SHARED_OR_SKIP("fixtures/key_manifest");
  for (int depth : {1, 2}) {
    std::string file = "skinning_depth" + std::to_string(depth) + ".json";
    INFO(file);
    nn::SkinningConfig cfg;
    cfg.depth = depth;
    nn::ParamRegistry reg;
    nn::SkinningNet net;
    net.declare(reg.scope(""), cfg, true);
    std::vector<std::string> ours_order;
    std::map<std::string, std::pair<std::string, std::string>> ours;
    std::map<std::string, int64_t> elements;
    for (const auto& s : reg.list()) {
      ours_order.push_back(s.name);
      ours[s.name] = {shape_str(s.shape), s.kind == nn::SlotKind::Buffer ? "buffer" : "parameter"};
      elements[s.name.substr(0, s.name.find('.'))] += shape_numel(s.shape);
    }
    std::ifstream jf(test::shared_dir() + "/fixtures/key_manifest/" + file);
    auto j = nlohmann::ordered_json::parse(jf);  // keeps the state_dict order
    std::vector<std::string> want_order;
    std::map<std::string, std::pair<std::string, std::string>> want;
    for (auto it = j.at("keys").begin(); it != j.at("keys").end(); ++it) {
      const std::string& n = it.key();
      if (n.rfind("point_encoder.", 0) == 0 || n.rfind("point_embed.", 0) == 0) continue;  // the encoders' own tests
      want_order.push_back(n);
      want[n] = {shape_str(it.value().at("shape").get<Shape>()), it.value().at("kind").get<std::string>()};
    }
    std::vector<std::string> missing, unexpected, wrong;
    for (const auto& [n, s] : want) {
      auto o = ours.find(n);
      if (o == ours.end()) missing.push_back(n);
      else if (o->second != s) wrong.push_back(n + " " + o->second.first + " " + o->second.second + " vs " + s.first + " " + s.second);
    }
    for (const auto& [n, s] : ours)
      if (!want.count(n)) unexpected.push_back(n);
    INFO("missing " << missing.size() << (missing.empty() ? "" : ", first " + missing[0]));
    INFO("unexpected " << unexpected.size() << (unexpected.empty() ? "" : ", first " + unexpected[0]));
    INFO("wrong " << wrong.size() << (wrong.empty() ? "" : ", first " + wrong[0]));
    CHECK(missing.empty());
    CHECK(unexpected.empty());
    CHECK(wrong.empty());
    CHECK(ours_order == want_order);  // state_dict order too
    const auto& ebp = j.at("elements_by_prefix");
    for (const char* p : {"scale", "skeleton_condition", "point_embed_pe", "proj", "blocks"}) {
      INFO(p);
      CHECK(elements[p] == ebp.at(p).get<int64_t>());
    }
    // The shapes alone give the official config back.
    TensorMap w;
    for (auto& [n, t] : reg.state_dict()) w[n] = t;
    nn::SkinningConfig back = nn::skinning_config_from_weights(w);
    CHECK(back.depth == depth);
    CHECK(back.dim == 768);
    CHECK(back.heads == 8);
    CHECK(back.dim_head == 64);
    CHECK(back.ff_mult == 4);
    CHECK(back.rel_pos_dim == 192);
    CHECK(back.part_feature_dim == 448);
  }
}
