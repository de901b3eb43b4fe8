#include <catch2/catch.hpp>

#include "core/pup.h"
#include "nn/module.h"

using namespace pup;
using namespace pup::nn;

namespace {

// A miniature decoder laid out like the reference checkpoints: embeddings, one block with a
// linear and a layer norm, a position buffer and a tied head.
struct Linear {
  Tensor weight, bias;
  Linear(const ParamScope& s, int64_t in, int64_t out) {
    s.param("weight", &weight, {out, in});
    s.param("bias", &bias, {out});
  }
};

struct TinyModel {
  ParamRegistry reg{"TinyModel"};
  Tensor embed, head, ln_w, ln_b, pos_ids, scale;
  Linear fc;
  explicit TinyModel(int64_t vocab = 5, int64_t d = 3)
      : fc(reg.scope("decoder.layers.0").scope("fc"), d, 2 * d) {
    auto dec = reg.scope("decoder");
    dec.param("embed_tokens.weight", &embed, {vocab, d});
    dec.param("layers.0.ln.weight", &ln_w, {d});
    dec.param("layers.0.ln.bias", &ln_b, {d});
    dec.buffer("position_ids", &pos_ids, {1, 4}, DType::I64);
    reg.param("lm_head.weight", &embed, {vocab, d});  // tied to embed_tokens
    reg.add("scale", &scale, {}, DType::F32, SlotKind::Parameter, /*optional=*/true);
  }
};

TensorMap good_checkpoint() {
  TensorMap m;
  Tensor emb = from_vector<float>({0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14}, {5, 3});
  m["decoder.embed_tokens.weight"] = emb;
  m["lm_head.weight"] = emb;
  m["decoder.layers.0.fc.weight"] = full({6, 3}, 0.5);
  m["decoder.layers.0.fc.bias"] = full({6}, -1);
  m["decoder.layers.0.ln.weight"] = ones({3});
  m["decoder.layers.0.ln.bias"] = zeros({3});
  m["decoder.position_ids"] = from_vector<int64_t>({0, 1, 2, 3}, {1, 4});
  return m;
}

BindOptions opts(std::vector<std::string> ignore, std::vector<std::string> prefixes) {
  BindOptions o;
  o.ignore = std::move(ignore);
  o.ignore_prefixes = std::move(prefixes);
  return o;
}

}  // namespace

TEST_CASE("core.registry: registration order, dotted names, listing") {
  TinyModel m;
  auto l = m.reg.list();
  REQUIRE(l.size() == 8);
  CHECK(l[0].name == "decoder.layers.0.fc.weight");
  CHECK(l[0].shape == Shape{6, 3});
  CHECK(l[1].name == "decoder.layers.0.fc.bias");
  CHECK(l[2].name == "decoder.embed_tokens.weight");
  CHECK(l[5].name == "decoder.position_ids");
  CHECK(l[5].kind == SlotKind::Buffer);
  CHECK(l[5].dtype == DType::I64);
  CHECK(l[7].optional);
  // Undefined slots start as zeros of the declared shape.
  CHECK(m.fc.weight.shape() == Shape{6, 3});
  CHECK(sum(abs(m.fc.weight)).item() == 0);
  CHECK(m.reg.describe().find("decoder.position_ids  i64[1, 4]  buffer\n") != std::string::npos);
  CHECK(m.reg.describe().find("scale  f32[]  param optional\n") != std::string::npos);
  // Tied names collapse: 6 distinct parameters (fc w/b, embed, ln w/b, scale).
  CHECK(m.reg.parameters().size() == 6);
  CHECK(m.reg.state_dict().size() == 8);
}

TEST_CASE("core.registry: bind shares storage, ties, requires_grad") {
  TinyModel m;
  TensorMap ck = good_checkpoint();
  BindOptions train;
  train.requires_grad = true;
  m.reg.bind(ck, train);
  CHECK(m.embed.raw_data() == ck["decoder.embed_tokens.weight"].raw_data());  // zero-copy
  CHECK(m.embed.at({4, 2}) == 14);
  CHECK(m.fc.bias.at({5}) == -1);
  CHECK(m.pos_ids.to_vector<int64_t>() == std::vector<int64_t>{0, 1, 2, 3});
  CHECK(m.fc.weight.requires_grad());
  CHECK_FALSE(m.pos_ids.requires_grad());
  CHECK_FALSE(ck["decoder.layers.0.fc.weight"].requires_grad());  // the caller's entry untouched
  CHECK(m.scale.item() == 0);  // optional, absent: keeps its initial value
  // parameters() hands out the model's own tensors: an in-place update shows in the member.
  auto ps = m.reg.parameters();
  REQUIRE(ps.size() == 6);
  CHECK(ps[0].impl() == m.fc.weight.impl());
  ps[0].data<float>()[0] = 42;
  CHECK(m.fc.weight.at({0, 0}) == 42);
  auto named = m.reg.named_parameters();
  CHECK(named[2].first == "decoder.embed_tokens.weight");
}

TEST_CASE("core.registry: one error lists every missing, unexpected and wrong entry") {
  TinyModel m;
  TensorMap ck = good_checkpoint();
  ck.erase("decoder.layers.0.ln.bias");
  ck.erase("decoder.layers.0.fc.bias");
  ck["decoder.layers.0.fc.weight"] = zeros({3, 6});
  ck["decoder.position_ids"] = zeros({1, 4});  // f32 where i64 is expected
  ck["decoder.layers.0.extra"] = ones({2});
  ck["encoder.query"] = ones({7, 3});
  std::string msg;
  try {
    m.reg.bind(ck);
  } catch (const Error& e) {
    msg = e.what();
  }
  INFO(msg);
  CHECK(msg.find("[ParamRegistry::bind] TinyModel: checkpoint does not match the model "
                 "(2 missing, 2 unexpected, 2 wrong shape/dtype)") == 0);
  CHECK(msg.find("missing     decoder.layers.0.fc.bias  expected f32[6]") != std::string::npos);
  CHECK(msg.find("missing     decoder.layers.0.ln.bias  expected f32[3]") != std::string::npos);
  CHECK(msg.find("unexpected  decoder.layers.0.extra  got f32[2]") != std::string::npos);
  CHECK(msg.find("unexpected  encoder.query  got f32[7, 3]") != std::string::npos);
  CHECK(msg.find("wrong shape  decoder.layers.0.fc.weight: got f32[3, 6], expected f32[6, 3]") !=
        std::string::npos);
  CHECK(msg.find("wrong dtype  decoder.position_ids: got f32[1, 4], expected i64[1, 4]") != std::string::npos);
  // Nothing was bound.
  CHECK(sum(abs(m.embed)).item() == 0);
}

TEST_CASE("core.registry: ignore lists, prefixes and allow_unexpected") {
  TensorMap ck = good_checkpoint();
  ck["encoder.a"] = ones({1});
  ck["encoder.b"] = ones({1});
  ck["num_batches_tracked"] = scalar(3, DType::I64);
  {
    TinyModel m;
    CHECK_THROWS_WITH(m.reg.bind(ck, opts({"num_batches_tracked"}, {})),
                      Catch::Contains("(0 missing, 2 unexpected"));
  }
  {
    TinyModel m;
    CHECK_THROWS_WITH(m.reg.bind(ck, opts({}, {"encoder."})),
                      Catch::Contains("unexpected  num_batches_tracked  got i64[]"));
  }
  {
    TinyModel m;
    m.reg.bind(ck, opts({"num_batches_tracked"}, {"encoder."}));
    CHECK(m.embed.at({1, 0}) == 3);
  }
  {
    TinyModel m;
    BindOptions any;
    any.allow_unexpected = true;
    m.reg.bind(ck, any);
    CHECK(m.fc.weight.at({0, 0}) == 0.5);
  }
}

TEST_CASE("core.registry: floating dtypes convert to the slot dtype") {
  TensorMap ck = good_checkpoint();
  ck["decoder.layers.0.fc.bias"] = from_vector<float>({1.5f, -2, 3, 0.25f, 8, 9}, {6}, DType::BF16);
  ck["decoder.layers.0.ln.weight"] = from_vector<double>({0.1, 0.2, 0.3}, {3}, DType::F64);
  TinyModel m;
  m.reg.bind(ck);
  CHECK(m.fc.bias.dtype() == DType::F32);
  CHECK(m.fc.bias.to_vector<float>() == std::vector<float>{1.5f, -2, 3, 0.25f, 8, 9});
  CHECK(m.ln_w.dtype() == DType::F32);
  CHECK(m.ln_w.at({1}) == Approx(0.2));
  TinyModel strict;
  BindOptions exact;
  exact.convert_float = false;
  CHECK_THROWS_WITH(strict.reg.bind(ck, exact),
                    Catch::Contains("wrong dtype  decoder.layers.0.fc.bias: got bf16[6], expected f32[6]"));
  // Integer -> float is never a silent conversion.
  ck["decoder.layers.0.ln.weight"] = from_vector<int64_t>({1, 2, 3}, {3});
  TinyModel m2;
  CHECK_THROWS_WITH(m2.reg.bind(ck), Catch::Contains("wrong dtype  decoder.layers.0.ln.weight: got i64[3]"));
}

TEST_CASE("core.registry: wildcard shapes, tied mismatch, registration errors") {
  {
    ParamRegistry reg("W");
    Tensor w;
    reg.param("w", &w, {-1, 4});
    CHECK_FALSE(w.defined());  // size unknown until bound
    CHECK_THROWS_WITH(reg.bind({{"w", zeros({3, 5})}}), Catch::Contains("got f32[3, 5], expected f32[-1, 4]"));
    reg.bind({{"w", ones({7, 4})}});
    CHECK(w.shape() == Shape{7, 4});
  }
  {
    ParamRegistry reg("T");
    Tensor w;
    reg.param("a", &w, {-1});
    reg.param("b", &w, {-1});
    CHECK_THROWS_WITH(reg.bind({{"a", ones({2})}, {"b", ones({3})}}),
                      Catch::Contains("tied  b: got f32[3], expected f32[2] as its tie 'a'"));
  }
  ParamRegistry reg("R");
  Tensor a, b, c = ones({2});
  reg.param("a", &a, {2});
  CHECK_THROWS_WITH(reg.param("a", &b, {2}), "[ParamRegistry::add] R: 'a' registered twice");
  CHECK_THROWS_WITH(reg.param("a2", &a, {3}), Catch::Contains("'a2' ties to 'a' but declares f32[3]"));
  CHECK_THROWS_WITH(reg.param("c", &c, {3}), Catch::Contains("'c' initial value: got f32[2], expected f32[3]"));
  CHECK_THROWS_WITH(reg.param("d", &b, {-2}), Catch::Contains("shape: got [-2]"));
  CHECK_THROWS_WITH(reg.param("e", nullptr, {1}), Catch::Contains("null slot"));
}

TEST_CASE("core.registry: state_dict binds back into a fresh model") {
  TinyModel a;
  a.reg.bind(good_checkpoint());
  a.fc.weight.data<float>()[3] = -7;
  TensorMap sd;
  for (auto& [n, t] : a.reg.state_dict()) sd[n] = t;
  TinyModel b;
  b.reg.bind(sd);  // the optional scale is present now too
  CHECK(b.fc.weight.at({1, 0}) == -7);
  CHECK(b.embed.to_vector<float>() == a.embed.to_vector<float>());
}
