#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <memory>
#include <string>

#include "core/ops/linalg.h"
#include "core/pup.h"
#include "fixtures.h"
#include "io/safetensors.h"
#include "json_util.h"
#include "nn/layers.h"
#include "nn/precision.h"
#include "nn/skeleton_decoder.h"
#include "test_util.h"

using namespace pup;
using pup::test::max_abs_diff;

namespace {

struct TwoLinears {
  nn::ParamRegistry reg{"TwoLinears"};
  nn::Linear a, b;
  TwoLinears(int64_t in, int64_t mid, int64_t out) {
    a.declare(reg.scope("a"), in, mid);
    b.declare(reg.scope("b"), mid, out, false);
    Generator g(5);
    for (auto& [name, t] : reg.named_parameters()) copy_into(t, normal(t.shape(), 0.0, 0.5, g));
  }
};

int64_t argmax3(std::span<const float> l) {
  return 3 + int64_t(std::max_element(l.begin() + 3, l.end()) - (l.begin() + 3));
}

// Fraction of steps whose argmax (over the coordinate/parent ids, as greedy decoding without
// specials would pick) equals `want` when the session is fed `want` itself (teacher forcing: one
// disagreement does not derail the rest). want[0] is predicted by the prefill.
double agreement(const nn::SkeletonDecoder& dec, const Tensor& prefix, const std::vector<int64_t>& want) {
  NoGrad ng;
  nn::SkeletonDecoderSession s(dec);
  std::span<const float> l = s.prefill(prefix);
  int64_t same = 0;
  for (size_t k = 0; k < want.size(); ++k) {
    same += argmax3(l) == want[k];
    if (k + 1 < want.size()) l = s.step_reference(want[k]);
  }
  return double(same) / double(want.size());
}

std::vector<int64_t> greedy_f32(const nn::SkeletonDecoder& dec, const Tensor& prefix, int64_t n) {
  NoGrad ng;
  nn::SkeletonDecoderSession s(dec);
  std::span<const float> l = s.prefill(prefix);
  std::vector<int64_t> out;
  for (int64_t k = 0; k < n; ++k) {
    out.push_back(argmax3(l));
    if (k + 1 < n) l = s.step(out.back());
  }
  return out;
}

}  // namespace

TEST_CASE("skeleton.precision: parse, names and bytes") {
  CHECK(nn::parse_precision("bf16") == nn::Precision::BF16);
  CHECK(nn::parse_precision("fp32") == nn::Precision::F32);
  CHECK(std::string(nn::precision_name(nn::Precision::INT8)) == "int8");
  CHECK(nn::precision_bytes(nn::Precision::BF16) == 2);
  CHECK_THROWS_WITH(nn::parse_precision("fp8"), Catch::Contains("expected f32, bf16 or int8"));
}

TEST_CASE("skeleton.precision: Linear uses its packed copy for inference only") {
  TwoLinears m(70, 40, 9);
  Generator g(9);
  Tensor x = normal({3, 5, 70}, 0, 1, g);
  Tensor ref = m.a(x);
  CHECK(m.a.precision() == nn::Precision::F32);
  CHECK(m.a.packed() == nullptr);

  CHECK(nn::set_precision(m.reg, nn::Precision::BF16) == 2);
  REQUIRE(m.a.packed() != nullptr);
  CHECK(m.a.precision() == nn::Precision::BF16);
  Tensor low;
  {
    NoGrad ng;
    low = m.a(x);
  }
  CHECK(low.shape() == ref.shape());
  const double d = max_abs_diff(low, ref);
  CHECK(d > 0);     // the copy really is used
  CHECK(d < 0.05);  // bf16 weights: ~2^-9 relative per weight over 70 terms of size ~0.5
  // The same rows through the naive twin on the packed weights (bias added after).
  std::vector<float> xs = x.contiguous().to_vector<float>(), y(size_t(15 * 40));
  // Where the dpbf16ps path runs, its twin models how it sees x (rounded to bf16 by default).
  if (kernels::lowp_uses_dpbf16(kernels::lowp_isa(), 15, *m.a.packed()))
    kernels::gemm_lowp_naive(kernels::lowp_x(), 15, xs.data(), 70, *m.a.packed(), 0.f, y.data(), 40);
  else
    kernels::gemm_lowp_naive(15, xs.data(), 70, *m.a.packed(), 0.f, y.data(), 40);
  std::vector<float> bias = m.a.bias.to_vector<float>(), got = low.contiguous().to_vector<float>();
  double worst = 0;
  for (size_t i = 0; i < y.size(); ++i) worst = std::max(worst, std::abs(double(y[i] + bias[i % 40]) - got[i]));
  CHECK(worst < 1e-4);
  // apply() on raw rows is the same computation.
  std::vector<float> y2(size_t(15 * 40));
  m.a.apply(xs.data(), 15, y2.data());
  CHECK(y2 == got);

  // Anything differentiable runs on the f32 weights, bit for bit the plain linear().
  Tensor xr = x.detach();
  xr.requires_grad_(true);
  Tensor yg = m.a(xr);
  CHECK(max_abs_diff(yg, linear(x, m.a.weight, m.a.bias)) == 0);
  sum(yg).backward();
  CHECK(xr.grad().defined());

  // int8 is coarser but still close, and F32 drops the copies.
  CHECK(nn::set_precision(m.reg, nn::Precision::INT8) == 2);
  {
    NoGrad ng;
    const double d8 = max_abs_diff(m.a(x), ref);
    CHECK(d8 > 0);
    CHECK(d8 < 0.2);
  }
  CHECK(nn::set_precision(m.reg, nn::Precision::F32) == 2);
  CHECK(m.a.packed() == nullptr);
  {
    NoGrad ng;
    CHECK(max_abs_diff(m.a(x), ref) == 0);
  }
}

TEST_CASE("skeleton.precision: a re-bound weight invalidates the packed copy") {
  TwoLinears m(16, 8, 4);
  nn::set_precision(m.reg, nn::Precision::BF16);
  REQUIRE(m.b.packed() != nullptr);
  TensorMap ck;
  for (auto& [name, t] : m.reg.state_dict()) ck[name] = t.contiguous().clone();
  m.reg.bind(ck);  // new storage: the old copy no longer describes the weight
  CHECK(m.b.packed() == nullptr);
  CHECK(m.b.precision() == nn::Precision::F32);
  // A registry that does not own the layer converts nothing.
  TwoLinears other(16, 8, 4);
  CHECK(nn::set_precision(other.reg, nn::Precision::INT8) == 2);
  CHECK(m.b.packed() == nullptr);
}

TEST_CASE("skeleton.precision: bf16 and int8 token agreement on the skeleton_tiny fixture") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skeleton_tiny");
  const std::string dir = test::shared_dir() + "/fixtures/skeleton_tiny/";
  io::SafetensorsFile weights = io::read_safetensors(dir + "weights.safetensors");
  io::SafetensorsFile expected = io::read_safetensors(dir + "expected.safetensors");
  nlohmann::json config = test::read_json(dir + "config.json");
  std::map<std::string, std::string> kv;
  for (const auto& [k, v] : config["opt_effective"].items())
    if (v.is_number_integer()) kv[k] = std::to_string(v.get<int64_t>());
  kv["cond_length"] = std::to_string(config["cond_length"].get<int64_t>());
  kv["cond_dim"] = std::to_string(config["cond_dim"].get<int64_t>());
  kv["n_max_joints"] = std::to_string(config["n_max_joints"].get<int64_t>());
  kv["n_discrete_size"] = std::to_string(config["demo_args"]["n_discrete_size"].get<int64_t>());
  kv["seq_shuffle"] = config["demo_args"]["seq_shuffle"].get<bool>() ? "true" : "false";
  auto reg = std::make_unique<nn::ParamRegistry>("SkeletonDecoder");
  auto dec = std::make_unique<nn::SkeletonDecoder>();
  dec->declare(reg->scope(""), nn::SkeletonDecoderConfig::from_strings(kv));
  nn::BindOptions o;
  o.ignore_prefixes = {"point_encoder."};
  reg->bind(weights.tensors, o);
  const Tensor prefix = expected.tensors.at("prefix_embeds");
  const std::vector<int64_t> want = expected.tensors.at("greedy_tokens").to_vector<int64_t>();
  REQUIRE(want.size() == 406);

  CHECK(agreement(*dec, prefix, want) == 1.0);  // f32: the reference's own greedy sequence
  nn::set_precision(*reg, nn::Precision::BF16);
  const double bf = agreement(*dec, prefix, want);
  nn::set_precision(*reg, nn::Precision::INT8);
  const double i8 = agreement(*dec, prefix, want);
  std::cout << "skeleton_tiny token agreement vs f32 (406 teacher-forced steps): bf16 " << 100 * bf << " %, int8 "
            << 100 * i8 << " %\n";
  CHECK(bf >= 0.97);
  CHECK(i8 >= 0.90);
}

TEST_CASE("skeleton.precision: token agreement on a full-width random decoder") {
  // The full-size configuration (width 1024, ffn 4096, 16 heads, 257 prefix rows) with 1 of its 24
  // layers, random weights scaled like trained ones (1 / sqrt(fan-in)).
  nn::SkeletonDecoderConfig cfg = nn::SkeletonDecoderConfig::joint_token();
  cfg.num_layers = 1;
  nn::ParamRegistry reg("SkeletonDecoder");
  auto dec = std::make_unique<nn::SkeletonDecoder>();
  dec->declare(reg.scope(""), cfg);
  Generator g(11);
  for (auto& [name, t] : reg.named_parameters()) {
    const bool ln = name.find("layer_norm.weight") != std::string::npos;
    const bool table = name.find("embed") != std::string::npos;
    const double sd = ln ? 0.1 : table ? 1.0 : 1.0 / std::sqrt(double(t.size(-1)));
    copy_into(t, normal(t.shape(), ln ? 1.0 : 0.0, sd, g));
  }
  const Tensor prefix = normal({cfg.cond_length, cfg.hidden_size}, 0, 1, g);
  const std::vector<int64_t> want = greedy_f32(*dec, prefix, 16);
  CHECK(agreement(*dec, prefix, want) == 1.0);
  CHECK(nn::set_precision(reg, nn::Precision::BF16) == 2 + 6 * cfg.num_layers);
  const double bf = agreement(*dec, prefix, want);
  nn::set_precision(reg, nn::Precision::INT8);
  const double i8 = agreement(*dec, prefix, want);
  std::cout << "full-width random decoder (1 layer) token agreement vs f32 (16 steps): bf16 " << 100 * bf
            << " %, int8 " << 100 * i8 << " %\n";
  CHECK(bf >= 0.9);
  CHECK(i8 >= 0.8);
}
