#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <memory>
#include <set>
#include <sstream>
#include <string>

#include "core/ops/index.h"
#include "core/pup.h"
#include "fixtures.h"
#include "json_util.h"
#include "gradcheck.h"
#include "io/safetensors.h"
#include "nn/skeleton_decoder.h"
#include "nn/skeleton_gpt.h"
#include "rig/skeleton_decode.h"
#include "rig/skeleton_tokens.h"
#include "test_util.h"

using namespace pup;
using pup::test::read_json;
using pup::test::max_abs_diff;

namespace {

const char* kFixture = "fixtures/skeleton_tiny";

std::string fixture_path(const std::string& f) { return test::shared_dir() + "/" + kFixture + "/" + f; }

// The decoder's fields from the fixture's config.json, as strings (how configs travel).
std::map<std::string, std::string> decoder_strings(const nlohmann::json& cfg) {
  std::map<std::string, std::string> kv;
  auto put = [&](const std::string& k, const nlohmann::json& v) {
    if (v.is_boolean()) kv[k] = v.get<bool>() ? "true" : "false";
    else if (v.is_number_integer()) kv[k] = std::to_string(v.get<int64_t>());
  };
  for (const auto& [k, v] : cfg["opt_effective"].items()) put(k, v);
  put("cond_length", cfg["cond_length"]);
  put("cond_dim", cfg["cond_dim"]);
  put("n_max_joints", cfg["n_max_joints"]);
  put("seq_shuffle", cfg["demo_args"]["seq_shuffle"]);
  put("n_discrete_size", cfg["demo_args"]["n_discrete_size"]);
  return kv;
}

// The tiny fixture model: a decoder-only registry (the encoder's tensors are left to the
// SkeletonGPT test) bound to weights.safetensors.
struct Tiny {
  io::SafetensorsFile weights, expected, inputs;
  nlohmann::json config;
  nn::SkeletonDecoderConfig cfg;
  nn::ParamRegistry reg{"SkeletonDecoder"};
  nn::SkeletonDecoder dec;

  Tiny() {
    weights = io::read_safetensors(fixture_path("weights.safetensors"));
    expected = io::read_safetensors(fixture_path("expected.safetensors"));
    inputs = io::read_safetensors(fixture_path("inputs.safetensors"));
    config = read_json(fixture_path("config.json"));
    cfg = nn::SkeletonDecoderConfig::from_strings(decoder_strings(config));
    dec.declare(reg.scope(""), cfg);
    nn::BindOptions o;
    o.ignore_prefixes = {"point_encoder."};
    reg.bind(weights.tensors, o);
  }
  const Tensor& ex(const std::string& n) const {
    auto it = expected.tensors.find(n);
    INFO(n);
    REQUIRE(it != expected.tensors.end());
    return it->second;
  }
};

Tiny& tiny() {
  static std::unique_ptr<Tiny> t = std::make_unique<Tiny>();
  return *t;
}

// Worst excess over the README's logit tolerance (1e-3 abs + 1e-4 rel); <= 0 passes.
double logit_excess(const std::vector<float>& got, const std::vector<float>& want) {
  REQUIRE(got.size() == want.size());
  double worst = -1;
  for (size_t i = 0; i < got.size(); ++i)
    worst = std::max(worst, std::abs(double(got[i]) - double(want[i])) - (1e-3 + 1e-4 * std::abs(double(want[i]))));
  return worst;
}
double logit_excess(const Tensor& got, const Tensor& want) {
  REQUIRE(got.shape() == want.shape());
  return logit_excess(got.to_vector<float>(), want.to_vector<float>());
}

std::vector<int64_t> ints(const Tensor& t) { return t.to_vector<int64_t>(); }

Tensor first_n(const Tensor& tokens, int64_t n) { return narrow(tokens, 0, 0, n).contiguous(); }

std::vector<float> row(const Tensor& m, int64_t r) { return select(m, 0, r).contiguous().to_vector<float>(); }

int64_t first_near_tie(const std::vector<float>& margins, double eps = 1e-3) {
  for (size_t i = 0; i < margins.size(); ++i)
    if (margins[i] <= eps) return int64_t(i);
  return int64_t(margins.size());
}

// Every tensor member of a decoder with its registered name (for re-typing in the gradient check).
template <class F>
void for_each_member(nn::SkeletonDecoder& d, F f) {
  if (d.config().indicators) f("target_aware_pos_embed", d.target_aware_pos_embed);
  for (nn::Linear* l : {&d.cond_head_proj, &d.cond_proj}) {
    f("linear.weight", l->weight);
    f("linear.bias", l->bias);
  }
  for (nn::Embedding* e : {&d.embed_tokens, &d.embed_positions, &d.token_embed_positions, &d.cond_embed})
    f("embedding.weight", e->weight);
  for (auto& l : d.layers) {
    for (nn::Linear* x : {&l.q_proj, &l.k_proj, &l.v_proj, &l.out_proj, &l.fc1, &l.fc2}) {
      f("linear.weight", x->weight);
      f("linear.bias", x->bias);
    }
    for (nn::LayerNorm* x : {&l.self_attn_layer_norm, &l.final_layer_norm}) {
      f("layer_norm.weight", x->weight);
      f("layer_norm.bias", x->bias);
    }
  }
}

// A random decoder at a given size for the tests that need no fixture.
struct RandomModel {
  nn::ParamRegistry reg{"SkeletonDecoder"};
  nn::SkeletonDecoder dec;
  explicit RandomModel(const nn::SkeletonDecoderConfig& c, uint64_t seed = 3) {
    dec.declare(reg.scope(""), c);
    Generator g(seed);
    // Sizes like a trained model's: unit embeddings, 1/sqrt(fan_in) projections, LN gains near 1.
    for (auto& [name, t] : reg.named_parameters()) {
      const bool ln = name.find("layer_norm.weight") != std::string::npos;
      const bool table = name.find("embed") != std::string::npos;
      const bool bias = name.size() > 4 && name.compare(name.size() - 4, 4, "bias") == 0;
      const double sd = ln || bias ? 0.1 : table ? 1.0 : 1.0 / std::sqrt(double(t.size(-1)));
      copy_into(t, normal(t.shape(), ln ? 1.0 : 0.0, sd, g));
    }
  }
};

nn::SkeletonDecoderConfig small_config() {
  nn::SkeletonDecoderConfig c;
  c.hidden_size = 128;
  c.num_heads = 4;
  c.num_layers = 2;
  c.ffn_dim = 256;
  c.cond_length = 9;
  c.cond_dim = 16;
  return c;
}

}  // namespace

TEST_CASE("skeleton.decoder: official and fixture configurations") {
  nn::SkeletonDecoderConfig j = nn::SkeletonDecoderConfig::joint_token();
  CHECK(j.max_length() == 663);
  CHECK(j.generate_length() == 406);
  CHECK(j.position_rows() == 665);
  CHECK(j.slot_rows() == 7);
  CHECK(j.tape_tokens() == 400);
  CHECK(j.vocab_size() == 131);
  CHECK(j.head_dim() == 64);
  nn::SkeletonDecoderConfig b = nn::SkeletonDecoderConfig::bone_token();
  CHECK(b.max_length() == 859);
  CHECK(b.generate_length() == 602);
  CHECK(b.position_rows() == 861);
  CHECK(b.slot_rows() == 9);
  CHECK(b.tape_tokens() == 594);
  CHECK(b.indicators);
  CHECK_FALSE(nn::SkeletonDecoderConfig::magicarticulate().indicators);
  // The reference CLI's n_max_bones counts bones; the joint-token model holds one more joint.
  CHECK(nn::SkeletonDecoderConfig::from_strings({{"n_max_bones", "100"}}).max_groups == 101);
  CHECK(nn::SkeletonDecoderConfig::from_strings({{"joint_token", "false"}, {"n_max_bones", "100"}}).max_groups == 100);
  CHECK_THROWS_WITH(nn::SkeletonDecoderConfig::from_strings({{"vocab_size", "50272"}}),
                    Catch::Contains("[SkeletonDecoderConfig] vocab_size: got 50272, expected"));
  CHECK_THROWS_WITH(nn::SkeletonDecoderConfig::from_strings({{"bone_per_token", "5"}}),
                    Catch::Contains("tokens_per_group: got 5"));
  CHECK_THROWS_WITH(nn::SkeletonDecoderConfig::from_strings({{"hidden_size", "100"}}),
                    Catch::Contains("multiple of num_heads"));

  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny& t = tiny();
  CHECK(t.cfg.hidden_size == 64);
  CHECK(t.cfg.num_heads == 4);
  CHECK(t.cfg.num_layers == 2);
  CHECK(t.cfg.ffn_dim == 128);
  CHECK(t.cfg.cond_length == 17);
  CHECK(t.cfg.cond_dim == 64);
  CHECK(t.cfg.max_length() == t.config["max_length"].get<int64_t>());
  CHECK(t.cfg.generate_length() == t.config["generate_length"].get<int64_t>());
  CHECK(t.cfg.position_rows() == t.config["embed_positions_rows"].get<int64_t>());
  CHECK(t.cfg.tape_tokens() == t.config["n_tape_tokens"].get<int64_t>());
  // The same sizes read back from the checkpoint's shapes (heads are not in the shapes).
  nn::SkeletonDecoderConfig base;
  base.num_heads = 4;
  nn::SkeletonDecoderConfig w = nn::SkeletonDecoderConfig::from_weights(t.weights.tensors, base);
  CHECK(w.hidden_size == 64);
  CHECK(w.num_layers == 2);
  CHECK(w.ffn_dim == 128);
  CHECK(w.cond_length == 17);
  CHECK(w.cond_dim == 64);
  CHECK(w.tokens_per_group == 4);
  CHECK(w.max_groups == 101);
  CHECK(w.indicators);
  TensorMap partial = t.weights.tensors;
  partial.erase("cond_proj.weight");
  CHECK_THROWS_WITH(nn::SkeletonDecoderConfig::from_weights(partial, base), Catch::Contains("'cond_proj.weight'"));
}

TEST_CASE("skeleton.decoder: the full-size registry is exactly the key manifest") {
  REQUIRE_SHARED_OR_SKIP("fixtures/key_manifest");
  struct Variant {
    const char* file;
    nn::SkeletonGPTConfig cfg;
  };
  for (const Variant& v : {Variant{"skeleton_joint_token.json", nn::SkeletonGPTConfig::joint_token()},
                           Variant{"skeleton_bone_token.json", nn::SkeletonGPTConfig::bone_token()}}) {
    INFO(v.file);
    nlohmann::json m = read_json(test::shared_dir() + "/fixtures/key_manifest/" + v.file);
    nn::SkeletonGPT model(v.cfg, /*shape_only=*/true);
    std::map<std::string, Shape> want, got, got_decoder;
    for (const auto& [k, e] : m["keys"].items()) want[k] = e["shape"].get<Shape>();
    for (const nn::SlotInfo& s : model.registry.list()) {
      got[s.name] = s.shape;
      CHECK(s.kind == nn::SlotKind::Parameter);
    }
    std::vector<std::string> missing, unexpected, wrong;
    for (const auto& [k, s] : want) {
      auto it = got.find(k);
      if (it == got.end()) missing.push_back(k);
      else if (it->second != s) wrong.push_back(k);
    }
    for (const auto& [k, s] : got)
      if (!want.count(k)) unexpected.push_back(k);
    INFO("missing " << missing.size() << (missing.empty() ? "" : ": " + missing[0]));
    INFO("unexpected " << unexpected.size() << (unexpected.empty() ? "" : ": " + unexpected[0]));
    INFO("wrong shape " << wrong.size() << (wrong.empty() ? "" : ": " + wrong[0]));
    CHECK(missing.empty());
    CHECK(unexpected.empty());
    CHECK(wrong.empty());
    CHECK(got.size() == m["n_keys"].get<size_t>());
    // Tied lm_head: one tensor behind two names, counted once.
    int64_t unique = 0;
    for (const Tensor& p : model.registry.parameters()) unique += p.numel();
    CHECK(unique == m["n_parameters_unique"].get<int64_t>());
    // The decoder's own part alone: everything but the encoder's prefix.
    int64_t decoder_keys = 0;
    for (const auto& [k, s] : want)
      if (k.rfind("point_encoder.", 0) != 0) ++decoder_keys;
    int64_t declared_by_decoder = 0;
    for (const auto& [k, s] : got)
      if (k.rfind("point_encoder.", 0) != 0) ++declared_by_decoder;
    CHECK(declared_by_decoder == decoder_keys);
  }
}

TEST_CASE("skeleton.decoder: prefix embeddings and layer-0 inputs match the fixture") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny& t = tiny();
  NoGrad ng;
  for (const std::string p : {"", "B_"}) {
    INFO("run " << (p.empty() ? "A" : "B"));
    Tensor f = t.dec.encode_feature(t.ex(p + "shape_embed"), t.ex(p + "decoded_latents"));
    CHECK(max_abs_diff(f, t.ex(p + "encode_feature")) < 1e-4);
    Tensor pe = t.dec.prefix_embeds(t.ex(p + "shape_embed"), t.ex(p + "decoded_latents"));
    CHECK(max_abs_diff(pe, t.ex(p + "prefix_embeds")) < 1e-4);
    // Batched inputs give the same rows.
    Tensor pb = t.dec.prefix_embeds(unsqueeze(t.ex(p + "shape_embed"), 0), unsqueeze(t.ex(p + "decoded_latents"), 0));
    CHECK(max_abs_diff(select(pb, 0, 0), pe) == 0);
    const Tensor& h0 = t.ex(p + "h0_all");
    const int64_t P = t.cfg.cond_length, fed = h0.size(0) - P;
    CHECK(max_abs_diff(t.dec.prefix_inputs(t.ex(p + "prefix_embeds")), narrow(h0, 0, 0, P)) < 1e-4);
    Tensor tok = first_n(t.ex(p + "greedy_tokens"), fed);
    CHECK(max_abs_diff(t.dec.token_inputs(tok, 1), narrow(h0, 0, P, fed)) < 1e-4);
  }
  // Forced ids put bos/pad in the middle: their slot rows are the special ones.
  const Tensor& fh = t.ex("forced_h0_all");
  const int64_t fed = fh.size(0) - t.cfg.cond_length;
  Tensor forced = first_n(t.ex("forced_tokens"), fed);
  CHECK(max_abs_diff(t.dec.token_inputs(forced, 1), narrow(fh, 0, t.cfg.cond_length, fed)) < 1e-4);
  // Slot and indicator rules of spec 2.4.
  CHECK(t.dec.slot_of(0, 1) == 0);
  CHECK(t.dec.slot_of(50, 1) == 6);  // Python modulo: (1 - 2) % 4 + 3
  CHECK(t.dec.slot_of(50, 2) == 3);
  CHECK(t.dec.slot_of(2, 7) == 2);
  CHECK(t.dec.tape_row_of(1) == -1);
  CHECK(t.dec.tape_row_of(2) == 1);
  CHECK(t.dec.tape_row_of(5) == 1);
  CHECK(t.dec.tape_row_of(6) == 2);
  CHECK(t.dec.tape_row_of(401) == 100);
  CHECK(t.dec.tape_row_of(402) == -1);
}

TEST_CASE("skeleton.decoder: SkeletonGPT binds the whole checkpoint and encodes the fixture clouds") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny& t = tiny();
  nn::SkeletonGPTConfig base;
  base.encoder.heads = t.config["michelangelo"]["heads"].get<int64_t>();
  base.decoder.num_heads = t.cfg.num_heads;
  nn::SkeletonGPTConfig cfg = nn::SkeletonGPTConfig::from_weights(t.weights.tensors, base);
  CHECK(cfg.decoder.cond_length == 17);
  nn::SkeletonGPT gpt(cfg);
  gpt.registry.bind(t.weights.tensors);  // strict: nothing missing, nothing unused
  for (const std::string p : {"", "B_"}) {
    INFO("run " << (p.empty() ? "A" : "B"));
    Tensor prefix = gpt.prefix_embeds(t.inputs.tensors.at(p + "pc_normal"));
    CHECK(max_abs_diff(prefix, t.ex(p + "prefix_embeds")) < 1e-4);
  }
  // A checkpoint of the other variant is refused with every offending name.
  nn::SkeletonGPTConfig bone = cfg;
  bone.decoder.tokens_per_group = 6;
  bone.decoder.max_groups = 100;
  nn::SkeletonGPT wrong(bone);
  CHECK_THROWS_WITH(wrong.registry.bind(t.weights.tensors),
                    Catch::Contains("token_embed_positions.weight") && Catch::Contains("target_aware_pos_embed") &&
                        Catch::Contains("embed_positions.weight"));
  TensorMap truncated = t.weights.tensors;
  truncated.erase("transformer.model.decoder.layers.1.fc2.bias");
  CHECK_THROWS_WITH(gpt.registry.bind(truncated), Catch::Contains("layers.1.fc2.bias"));
}

TEST_CASE("skeleton.decoder: first-step, teacher-forced and KV-cache logits match the fixture") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny& t = tiny();
  NoGrad ng;
  for (const std::string p : {"", "B_"}) {
    INFO("run " << (p.empty() ? "A" : "B"));
    const Tensor& prefix = t.ex(p + "prefix_embeds");
    const Tensor& step_logits = t.ex(p + "step_logits");
    const int64_t steps = step_logits.size(0), P = t.cfg.cond_length;
    Tensor fed = first_n(t.ex(p + "greedy_tokens"), steps - 1);

    // One causal pass over prefix + fed tokens; row P-1+k predicts token k+1.
    Tensor tf = t.dec.forward(prefix, fed);
    REQUIRE(tf.size(0) == P + steps - 1);
    Tensor tf_rows = narrow(tf, 0, P - 1, steps);
    CHECK(logit_excess(tf_rows, t.ex(p + "teacher_forced_logits")) <= 0);
    CHECK(logit_excess(tf_rows, step_logits) <= 0);
    CHECK(logit_excess(row(tf, P - 1), t.ex(p + "first_step_logits").to_vector<float>()) <= 0);
    Tensor hidden = t.dec.run_layers(concat({t.dec.prefix_inputs(prefix), t.dec.token_inputs(fed, 1)}, 0));
    CHECK(max_abs_diff(hidden, t.ex(p + "final_hidden_all")) < 1e-4);

    // The cached path: fast steps, and their tensor-op twin in a second session.
    nn::SkeletonDecoderSession fast(t.dec), twin(t.dec);
    std::span<const float> a = fast.prefill(prefix);
    twin.prefill(prefix);
    CHECK(logit_excess(std::vector<float>(a.begin(), a.end()), t.ex(p + "first_step_logits").to_vector<float>()) <= 0);
    auto ids = ints(fed);
    double worst_fixture = -1, worst_twin = 0, worst_tf = 0;
    for (int64_t k = 0; k < steps - 1; ++k) {
      std::span<const float> lf = fast.step(ids[size_t(k)]);
      std::span<const float> lt = twin.step_reference(ids[size_t(k)]);
      std::vector<float> vf(lf.begin(), lf.end()), vt(lt.begin(), lt.end());
      worst_fixture = std::max(worst_fixture, logit_excess(vf, row(step_logits, k + 1)));
      std::vector<float> tfr = row(tf_rows, k + 1);
      for (size_t i = 0; i < vf.size(); ++i) {
        worst_twin = std::max(worst_twin, std::abs(double(vf[i]) - double(vt[i])));
        worst_tf = std::max(worst_tf, std::abs(double(vf[i]) - double(tfr[i])));
      }
    }
    CHECK(worst_fixture <= 0);
    CHECK(worst_twin < 2e-5);
    CHECK(worst_tf < 1e-4);  // the README's reference: <= 5e-5 between its two paths
    CHECK(fast.tokens_fed() == steps - 1);
    CHECK(fast.positions() == P + steps - 1);
  }
  // Forced ids (specials mid-sequence) through the cache.
  nn::SkeletonDecoderSession s(t.dec);
  const Tensor& want = t.ex("forced_step_logits");
  auto forced = ints(t.ex("forced_tokens"));
  std::span<const float> l = s.prefill(t.ex("prefix_embeds"));
  double worst = logit_excess(std::vector<float>(l.begin(), l.end()), row(want, 0));
  for (size_t k = 0; k + 1 < forced.size(); ++k) {
    l = s.step(forced[k]);
    worst = std::max(worst, logit_excess(std::vector<float>(l.begin(), l.end()), row(want, int64_t(k) + 1)));
  }
  CHECK(worst <= 0);
}

TEST_CASE("skeleton.decoder: greedy, no-indicator, constrained and sampled decoding") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny& t = tiny();
  const Tensor& prefix = t.ex("prefix_embeds");
  rig::DecodeOptions greedy;
  greedy.mode = rig::DecodeMode::Greedy;
  greedy.record_logits = true;
  int64_t calls = 0, last_step = 0;
  greedy.on_token = [&](const rig::DecodeProgress& p) {
    ++calls;
    CHECK(p.step == last_step + 1);
    CHECK(p.max_steps == 406);
    last_step = p.step;
  };

  SECTION("run A: the whole sequence, exact (min top-2 margin 0.019)") {
    rig::DecodeResult r = rig::decode_skeleton_tokens(t.dec, prefix, greedy);
    CHECK(r.tokens == ints(t.ex("greedy_tokens")));
    CHECK_FALSE(r.ended_with_eos);
    CHECK(calls == 406);
    auto want = t.ex("step_top2_margin").to_vector<float>();
    REQUIRE(r.top2_margin.size() == want.size());
    double worst = 0;
    for (size_t i = 0; i < want.size(); ++i) worst = std::max(worst, std::abs(double(r.top2_margin[i]) - want[i]));
    CHECK(worst < 2e-3);
    CHECK(logit_excess(r.logits, t.ex("step_logits").to_vector<float>()) <= 0);
    // The greedy output is a valid skeleton, so constrained decoding changes nothing.
    rig::DecodeOptions c;
    rig::DecodeResult rc = rig::decode_skeleton_tokens(t.dec, prefix, c);
    CHECK(rc.tokens == r.tokens);
    CHECK(rc.masked_steps == 0);
  }
  SECTION("run B: exact up to its first near-tie, then constrained decoding stays valid") {
    const Tensor& pb = t.ex("B_prefix_embeds");
    rig::DecodeResult r = rig::decode_skeleton_tokens(t.dec, pb, greedy);
    auto want = ints(t.ex("B_greedy_tokens"));
    const int64_t tie = first_near_tie(t.ex("B_step_top2_margin").to_vector<float>());
    INFO("first near-tie at step " << tie);
    REQUIRE(tie > 100);
    REQUIRE(int64_t(r.tokens.size()) >= tie);
    CHECK(std::vector<int64_t>(r.tokens.begin(), r.tokens.begin() + tie) ==
          std::vector<int64_t>(want.begin(), want.begin() + tie));
    if (r.tokens == want) {
      CHECK(r.ended_with_eos);
      CHECK(r.tokens.size() == 300);
    }
    rig::DecodeResult rc = rig::decode_skeleton_tokens(t.dec, pb, rig::DecodeOptions{});
    CHECK(rc.masked_steps > 0);
    rig::SkeletonPostprocess pp = rig::postprocess_tokens(rc.tokens, {});
    CHECK(pp.valid);
    CHECK_FALSE(rig::postprocess_tokens(want, {}).valid);
  }
  SECTION("without per-token indicators (older transformers)") {
    rig::DecodeOptions o = greedy;
    o.on_token = nullptr;
    o.token_indicators = false;
    for (const std::string p : {"", "B_"}) {
      INFO("run " << (p.empty() ? "A" : "B"));
      rig::DecodeResult r = rig::decode_skeleton_tokens(t.dec, t.ex(p + "prefix_embeds"), o);
      auto want = ints(t.ex(p + "greedy_tokens_no_indicator"));
      const Tensor& wl = t.ex(p + "step_logits_no_indicator");
      // Margins of the expected logits decide where the sequence must agree exactly.
      std::vector<float> margins;
      for (int64_t k = 0; k < wl.size(0); ++k) {
        auto v = row(wl, k);
        std::sort(v.begin(), v.end());
        margins.push_back(v[v.size() - 1] - v[v.size() - 2]);
      }
      const int64_t n = std::min<int64_t>(first_near_tie(margins), int64_t(want.size()));
      INFO("agreement required for " << n << " steps");
      REQUIRE(n > 100);
      REQUIRE(int64_t(r.tokens.size()) >= n);
      CHECK(std::vector<int64_t>(r.tokens.begin(), r.tokens.begin() + n) ==
            std::vector<int64_t>(want.begin(), want.begin() + n));
      CHECK(logit_excess(std::vector<float>(r.logits.begin(), r.logits.begin() + n * 131),
                         narrow(wl, 0, 0, n).contiguous().to_vector<float>()) <= 0);
    }
  }
  SECTION("sampling: seeded, top-k 1 is greedy, constrained samples stay valid") {
    rig::DecodeOptions s;
    s.mode = rig::DecodeMode::Sample;
    s.max_new_tokens = 60;
    s.constrain_samples = false;
    s.seed = 7;
    rig::DecodeResult a = rig::decode_skeleton_tokens(t.dec, prefix, s);
    rig::DecodeResult b = rig::decode_skeleton_tokens(t.dec, prefix, s);
    CHECK(a.tokens == b.tokens);
    s.seed = 8;
    s.temperature = 3.0;
    rig::DecodeResult c = rig::decode_skeleton_tokens(t.dec, prefix, s);
    CHECK(c.tokens != a.tokens);
    s.top_k = 1;
    rig::DecodeResult k1 = rig::decode_skeleton_tokens(t.dec, prefix, s);
    auto g = ints(t.ex("greedy_tokens"));
    CHECK(k1.tokens == std::vector<int64_t>(g.begin(), g.begin() + 60));
    s.top_k = 0;
    s.top_p = 1e-6;  // only the most likely token survives nucleus filtering
    rig::DecodeResult p1 = rig::decode_skeleton_tokens(t.dec, prefix, s);
    CHECK(p1.tokens == k1.tokens);
    s.top_p = 0.9;
    s.max_new_tokens = -1;
    s.constrain_samples = true;
    for (uint64_t seed = 0; seed < 3; ++seed) {
      s.seed = seed;
      rig::DecodeResult r = rig::decode_skeleton_tokens(t.dec, prefix, s);
      INFO("seed " << seed);
      CHECK(rig::postprocess_tokens(r.tokens, {}).valid);
    }
  }
}

TEST_CASE("skeleton.decoder: the fast decode step equals its tensor-op twin for every variant") {
  for (int variant = 0; variant < 3; ++variant) {
    nn::SkeletonDecoderConfig c = small_config();
    if (variant == 1) {
      c.tokens_per_group = 6;
      c.max_groups = 100;
    }
    if (variant == 2) {
      c.tokens_per_group = 6;
      c.max_groups = 100;
      c.indicators = false;
    }
    INFO("variant " << variant);
    RandomModel m(c, 11 + uint64_t(variant));
    Generator g(5);
    Tensor prefix = normal({c.cond_length, c.hidden_size}, 0, 1, g);
    // Tokens with specials mid-way and enough steps to cross the tape's end would be long; 40
    // steps cover slots, indicators and specials.
    std::vector<int64_t> ids = {0, 70, 71, 72, 3, 2, 90, 91, 92, 93, 94, 95, 0, 40, 41, 42, 43, 44, 45, 46};
    while (ids.size() < 40) ids.push_back(3 + int64_t(ids.size()) * 3 % 128);
    nn::SkeletonDecoderSession fast(m.dec), twin(m.dec);
    fast.prefill(prefix);
    twin.prefill(prefix);
    Tensor tf;
    {
      NoGrad ng;
      tf = m.dec.forward(prefix, from_vector<int64_t>(ids, {int64_t(ids.size())}));
    }
    double worst_twin = 0, worst_tf = 0, largest = 0;
    for (size_t k = 0; k < ids.size(); ++k) {
      auto lf = fast.step(ids[k]);
      auto lt = twin.step_reference(ids[k]);
      auto tr = row(tf, c.cond_length + int64_t(k));
      for (size_t i = 0; i < lf.size(); ++i) {
        worst_twin = std::max(worst_twin, std::abs(double(lf[i]) - double(lt[i])));
        worst_tf = std::max(worst_tf, std::abs(double(lf[i]) - double(tr[i])));
        largest = std::max(largest, std::abs(double(tr[i])));
      }
    }
    INFO("largest logit " << largest);
    CHECK(largest > 1);
    // Float rounding only: a few ulps of the largest logit.
    CHECK(worst_twin < 1e-6 * largest);
    CHECK(worst_tf < 2e-6 * largest);
    // The cache storage is the one allocated with the session.
    CHECK(fast.cache().keys(0).storage() == fast.cache().keys(1).storage());
  }
}

TEST_CASE("skeleton.decoder: constrained decoding of random models ends in a valid rig for every variant") {
  for (int variant = 0; variant < 3; ++variant) {
    nn::SkeletonDecoderConfig c;
    c.hidden_size = 32;
    c.num_heads = 2;
    c.num_layers = 1;
    c.ffn_dim = 64;
    c.cond_length = 5;
    c.cond_dim = 8;
    if (variant > 0) {
      c.tokens_per_group = 6;
      c.max_groups = 100;
      c.indicators = variant == 1;
    }
    INFO("variant " << variant);
    RandomModel m(c, 21 + uint64_t(variant));
    Generator g(2);
    Tensor prefix = normal({c.cond_length, c.hidden_size}, 0, 1, g);
    rig::DecodeResult r = rig::decode_skeleton_tokens(m.dec, prefix, rig::DecodeOptions{});
    rig::PostprocessOptions o;
    o.layout = c.joint_token_layout() ? rig::TokenLayout::Joint : rig::TokenLayout::Bone;
    o.root = c.joint_token_layout() ? rig::RootRule::JointToken : rig::RootRule::Hierarchical;
    o.generate_length = c.generate_length();
    rig::SkeletonPostprocess pp = rig::postprocess_tokens(r.tokens, o);
    INFO(pp.reason);
    CHECK(pp.valid);
    CHECK(int64_t(r.tokens.size()) <= c.generate_length());
  }
}

TEST_CASE("skeleton.decoder: the teacher-forced forward is differentiable") {
  nn::SkeletonDecoderConfig c;
  c.hidden_size = 8;
  c.num_heads = 2;
  c.num_layers = 1;
  c.ffn_dim = 12;
  c.cond_length = 3;
  c.cond_dim = 4;
  c.max_groups = 3;
  nn::ParamRegistry reg{"tiny"};
  nn::SkeletonDecoder dec;
  dec.declare(reg.scope(""), c);
  Generator g(9);
  // The ops run in f64 here; the members are re-typed in place (the registry only binds f32).
  for_each_member(dec, [&](const std::string& name, Tensor& p) {
    const bool ln = name == "layer_norm.weight";
    p = normal(p.shape(), ln ? 1.0 : 0.0, 0.5, g, DType::F64);
  });
  Tensor tokens = from_vector<int64_t>({0, 10, 20, 2, 30, 40, 50}, {1, 7});
  auto fn = [&](const std::vector<Tensor>& x) {
    // x[0]: prefix (read transposed: a non-contiguous input), x[1]: tape, x[2]: q_proj weight,
    // x[3]: embed_tokens (tied lm_head), x[4]: fc1 weight.
    dec.target_aware_pos_embed = x[1];
    dec.layers[0].q_proj.weight = x[2];
    dec.embed_tokens.weight = x[3];
    dec.layers[0].fc1.weight = x[4];
    Tensor prefix = unsqueeze(t(x[0]), 0);
    return dec.forward(prefix, tokens);
  };
  Tensor prefix = test::rand64({c.hidden_size, c.cond_length}, 1);
  Tensor tape = test::rand64({1, c.max_groups, c.hidden_size}, 2);
  Tensor wq = test::rand64({c.hidden_size, c.hidden_size}, 3);
  Tensor emb = test::rand64({c.vocab_size(), c.hidden_size}, 4);
  Tensor w1 = test::rand64({c.ffn_dim, c.hidden_size}, 5);
  CHECK_GRAD(fn, {prefix, tape, wq, emb, w1});
}

TEST_CASE("skeleton.decoder: bad inputs give clear errors") {
  nn::SkeletonDecoderConfig c = small_config();
  RandomModel m(c);
  nn::SkeletonDecoderSession s(m.dec);
  CHECK_THROWS_WITH(s.step(0), Catch::Contains("[SkeletonDecoderSession::step] step before prefill()"));
  CHECK_THROWS_WITH(s.prefill(zeros({c.cond_length + 1, c.hidden_size})),
                    Catch::Contains("prefix shape: got f32[1, 10, 128], expected [B?, 9, 128]"));
  s.prefill(zeros({c.cond_length, c.hidden_size}));
  CHECK_THROWS_WITH(s.step(131), Catch::Contains("token: got 131, expected in [0, 131)"));
  CHECK_THROWS_WITH(m.dec.token_inputs(from_vector<int64_t>({1, 2}, {2}), 406),
                    Catch::Contains("token numbers: got 406..407, expected within 1..406"));
  CHECK_THROWS_WITH(m.dec.encode_feature(zeros({c.cond_dim}), zeros({3, c.cond_dim})),
                    Catch::Contains("[SkeletonDecoder::encode_feature]"));
  // The session runs out exactly at generate_length fed tokens.
  nn::SkeletonDecoderConfig tc = c;
  tc.hidden_size = 16;
  tc.num_heads = 2;
  tc.num_layers = 1;
  tc.ffn_dim = 16;
  RandomModel tiny_model(tc);
  nn::SkeletonDecoderSession full(tiny_model.dec);
  full.prefill(zeros({tc.cond_length, tc.hidden_size}));
  for (int64_t k = 0; k < tc.generate_length(); ++k) full.step(3 + k % 100);
  CHECK(full.capacity() == 0);
  CHECK_THROWS_WITH(full.step(3), Catch::Contains("sequence full"));
  nn::SkeletonDecoder undeclared;
  CHECK_THROWS_WITH(nn::SkeletonDecoderSession{undeclared}, Catch::Contains("used before declare()"));
}
