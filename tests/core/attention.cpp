#include <catch2/catch.hpp>

#include <omp.h>

#include <cmath>

#include "core/ops/attention.h"
#include "core/pup.h"
#include "gradcheck.h"
#include "test_util.h"

using namespace pup;
using pup::test::max_abs_diff;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {


bool all_finite(const Tensor& t) {
  for (double v : t.to_vector<double>())
    if (!std::isfinite(v)) return false;
  return true;
}

Tensor bool_mask(const std::vector<int>& bits, const Shape& s) {
  Tensor m = empty(s, DType::Bool);
  for (size_t i = 0; i < bits.size(); ++i) m.data<uint8_t>()[i] = uint8_t(bits[i]);
  return m;
}

Tensor rand_t(const Shape& s, uint64_t seed, DType t, bool grad = true) {
  Generator g(seed);
  Tensor x = uniform(s, -1, 1, g, t);
  if (grad) x.requires_grad_();
  return x;
}

// One attention configuration: shapes, optional bias / masks, causal, layout.
struct Case {
  const char* name = "";
  int64_t B = 2, H = 3, Lq = 4, Lk = 5, D = 6, Dv = 4;
  Shape bias_shape;  // empty: no bias
  bool key_mask = false, query_mask = false, causal = false, noncontig = false;
  bool kv_head_broadcast = false;  // k, v with H = 1
};

struct Result {
  Tensor out, dq, dk, dv, dbias;
};

template <class F>
Result run(const Case& c, DType t, F&& op) {
  Tensor q0 = rand_t({c.B, c.Lq, c.H, c.D}, 1, t);  // [B,L,H,D] so the permuted view is strided
  int64_t hk = c.kv_head_broadcast ? 1 : c.H;
  Tensor k0 = rand_t({c.B, c.Lk, hk, c.D}, 2, t);
  Tensor v0 = rand_t({c.B, c.Lk, hk, c.Dv}, 3, t);
  Tensor bias = c.bias_shape.empty() ? Tensor() : rand_t(c.bias_shape, 4, t);
  if (bias.defined()) {
    NoGrad ng;  // larger bias values exercise the stable softmax
    bias = mul(bias, 3.0).detach().requires_grad_();
  }
  Tensor km, qm;
  if (c.key_mask) {
    std::vector<int> bits(size_t(c.B * c.Lk), 1);
    bits[1] = 0;
    bits[size_t(c.Lk + c.Lk - 1)] = 0;
    km = bool_mask(bits, {c.B, c.Lk});
  }
  if (c.query_mask) {
    std::vector<int> bits(size_t(c.B * c.Lq), 1);
    bits[size_t(c.Lq - 1)] = 0;
    qm = bool_mask(bits, {c.B, c.Lq});
  }
  auto layout = [&](const Tensor& x) {
    if (c.noncontig) return permute(x, {0, 2, 1, 3});
    NoGrad ng;
    Tensor y = permute(x, {0, 2, 1, 3}).contiguous().detach().requires_grad_();
    return y;
  };
  Tensor q = layout(q0), k = layout(k0), v = layout(v0);
  Tensor out = op(q, k, v, bias, km, qm, c.causal);
  Generator g(9);
  Tensor cot = uniform(out.shape(), -1, 1, g, t);
  sum(mul(out, cot)).backward();
  Result r;
  r.out = out.detach();
  Tensor gq = c.noncontig ? q0.grad() : q.grad(), gk = c.noncontig ? k0.grad() : k.grad(),
         gv = c.noncontig ? v0.grad() : v.grad();
  r.dq = gq;
  r.dk = gk;
  r.dv = gv;
  if (bias.defined()) r.dbias = bias.grad();
  return r;
}

Tensor fused(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& b, const Tensor& km,
             const Tensor& qm, bool causal) {
  return attention(q, k, v, b, km, qm, causal);
}
Tensor composite(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& b, const Tensor& km,
                 const Tensor& qm, bool causal) {
  return attention_reference(q, k, v, b, km, qm, causal);
}

}  // namespace

TEST_CASE("core.attention: hand-computed values") {
  // One query, two keys, D = 1, scale 1: scores (0, ln 2) -> weights (1/3, 2/3).
  Tensor q = from_vector<double>({1.0}, {1, 1, 1, 1});
  Tensor k = from_vector<double>({0.0, std::log(2.0)}, {1, 1, 2, 1});
  Tensor v = from_vector<double>({3.0, 6.0}, {1, 1, 2, 1});
  CHECK(attention(q, k, v, Tensor(), Tensor(), Tensor(), false, 1.0).item() == Approx(5.0));
  // The default scale is 1/sqrt(D): D = 4 and q.k = 2 ln 3 give scores (0, ln 3) -> (1/4, 3/4).
  Tensor q4 = from_vector<double>({1, 1, 1, 1}, {1, 1, 1, 4});
  double a = std::log(3.0) / 2;
  Tensor k4 = from_vector<double>({0, 0, 0, 0, a, a, a, a}, {1, 1, 2, 4});
  CHECK(attention(q4, k4, v).item() == Approx(0.25 * 3 + 0.75 * 6));
  // A bias is added after scaling: bias (ln 2, 0) on scores (0, ln 2) gives equal weights.
  Tensor bias = from_vector<double>({std::log(2.0), 0.0}, {1, 1, 1, 2});
  CHECK(attention(q, k, v, bias, Tensor(), Tensor(), false, 1.0).item() == Approx(4.5));

  // Causal with Lq = 2 < Lk = 3 lines the last query up with the last key: with equal scores,
  // query 0 averages keys 0..1 and query 1 averages keys 0..2.
  Tensor qz = zeros({1, 1, 2, 2}, DType::F64), kz = zeros({1, 1, 3, 2}, DType::F64);
  Tensor vz = from_vector<double>({1, 10, 2, 20, 6, 60}, {1, 1, 3, 2});
  Tensor o = attention(qz, kz, vz, Tensor(), Tensor(), Tensor(), true);
  CHECK(o.to_vector<double>() == std::vector<double>{1.5, 15, 3, 30});
  // A key mask drops key 0; a query mask zeroes query 1.
  Tensor km = bool_mask({0, 1, 1}, {1, 3}), qm = bool_mask({1, 0}, {1, 2});
  Tensor o2 = attention(qz, kz, vz, Tensor(), km, qm);
  CHECK(o2.to_vector<double>() == std::vector<double>{4, 40, 0, 0});
}

TEST_CASE("core.attention: fused op matches the composite reference in values and gradients") {
  auto named = [](const char* n) {
    Case c;
    c.name = n;
    return c;
  };
  std::vector<Case> cases{named("plain")};
  Case c = named("bias per head");
  c.bias_shape = {1, 3, 4, 5};
  cases.push_back(c);
  c = named("bias per batch, strided inputs");
  c.bias_shape = {2, 1, 4, 5};
  c.noncontig = true;
  cases.push_back(c);
  c = named("full bias and masks");
  c.bias_shape = {2, 3, 4, 5};
  c.key_mask = c.query_mask = true;
  cases.push_back(c);
  c = named("causal decode alignment with bias");
  c.Lq = 3;
  c.causal = true;
  c.bias_shape = {3, 3, 5};  // rank 3, broadcast over B
  cases.push_back(c);
  c = named("causal square with masks, strided");
  c.Lq = c.Lk = 5;
  c.causal = c.key_mask = c.query_mask = c.noncontig = true;
  cases.push_back(c);
  c = named("shared key/value head");
  c.kv_head_broadcast = true;
  c.bias_shape = {5};
  cases.push_back(c);
  for (DType t : {DType::F64, DType::F32}) {
    double tol = t == DType::F64 ? 1e-12 : 2e-5;
    for (const Case& cs : cases) {
      INFO(cs.name << " " << dtype_name(t));
      Result a = run(cs, t, fused), b = run(cs, t, composite);
      CHECK(max_abs_diff(a.out, b.out) < tol);
      CHECK(max_abs_diff(a.dq, b.dq) < tol);
      CHECK(max_abs_diff(a.dk, b.dk) < tol);
      CHECK(max_abs_diff(a.dv, b.dv) < tol);
      if (b.dbias.defined()) CHECK(max_abs_diff(a.dbias, b.dbias) < tol);
      CHECK(max_abs_diff(a.out, zeros_like(a.out)) > 0.05);  // not a trivially zero output
    }
  }
}

TEST_CASE("core.attention: fully masked rows give zeros and zero gradients, never NaN") {
  for (bool use_ref : {false, true}) {
    INFO((use_ref ? "reference" : "fused"));
    Tensor q = rand64({2, 2, 3, 4}, 31), k = rand64({2, 2, 5, 4}, 32), v = rand64({2, 2, 5, 3}, 33);
    Tensor bias = rand64({1, 2, 3, 5}, 34);
    // Batch 0 has no key at all; batch 1 keeps everything but masks query 2.
    Tensor km = bool_mask({0, 0, 0, 0, 0, 1, 1, 1, 1, 1}, {2, 5});
    Tensor qm = bool_mask({1, 1, 1, 1, 1, 0}, {2, 3});
    Tensor o = use_ref ? attention_reference(q, k, v, bias, km, qm) : attention(q, k, v, bias, km, qm);
    REQUIRE(all_finite(o));
    CHECK(max_abs_diff(select(o, 0, 0), zeros({2, 3, 3}, DType::F64)) == 0);
    CHECK(max_abs_diff(select(select(o, 0, 1), 1, 2), zeros({2, 3}, DType::F64)) == 0);
    CHECK(max_abs_diff(select(o, 0, 1), zeros({2, 3, 3}, DType::F64)) > 0.01);
    sum(mul(o, o)).backward();
    for (const Tensor& x : {q, k, v, bias}) REQUIRE(all_finite(x.grad()));
    CHECK(max_abs_diff(select(q.grad(), 0, 0), zeros({2, 3, 4}, DType::F64)) == 0);
    CHECK(max_abs_diff(select(k.grad(), 0, 0), zeros({2, 5, 4}, DType::F64)) == 0);
    CHECK(max_abs_diff(select(select(q.grad(), 0, 1), 1, 2), zeros({2, 4}, DType::F64)) == 0);
    CHECK(max_abs_diff(select(q.grad(), 0, 1), zeros({2, 3, 4}, DType::F64)) > 1e-3);
  }
  // Lk = 0: nothing to attend anywhere.
  Tensor o = attention(zeros({1, 1, 2, 3}), zeros({1, 1, 0, 3}), zeros({1, 1, 0, 2}));
  CHECK(o.shape() == Shape{1, 1, 2, 2});
  CHECK(o.to_vector<float>() == std::vector<float>(4, 0.0f));
}

TEST_CASE("core.attention: gradient checks of the fused op") {
  Tensor km = bool_mask({1, 0, 1, 1, 1, 1, 1, 0}, {2, 4});
  Tensor qm = bool_mask({1, 1, 0, 1, 1, 1}, {2, 3});
  SECTION("bias broadcast over batch, masks") {
    Tensor q = rand64({2, 2, 3, 3}, 41), k = rand64({2, 2, 4, 3}, 42), v = rand64({2, 2, 4, 2}, 43);
    Tensor b = rand64({1, 2, 3, 4}, 44, -2, 2);
    CHECK_GRAD([&](const V& a) { return attention(a[0], a[1], a[2], a[3], km, qm); }, {q, k, v, b});
  }
  SECTION("causal, strided inputs, explicit scale") {
    // [B,L,H,D] leaves read through a permuted view, as after a head split.
    Tensor q = rand64({2, 3, 2, 3}, 45), k = rand64({2, 4, 2, 3}, 46), v = rand64({2, 4, 2, 2}, 47);
    Tensor b = rand64({3, 1}, 48);  // broadcast over B, H and keys
    CHECK_GRAD(
        [&](const V& a) {
          auto hs = [](const Tensor& x) { return permute(x, {0, 2, 1, 3}); };
          return attention(hs(a[0]), hs(a[1]), hs(a[2]), a[3], km, Tensor(), true, 0.7);
        },
        {q, k, v, b});
  }
  SECTION("shared key and value across heads and batch") {
    Tensor q = rand64({2, 2, 3, 3}, 49), k = rand64({1, 1, 4, 3}, 50), v = rand64({1, 1, 4, 2}, 51);
    CHECK_GRAD([&](const V& a) { return attention(a[0], a[1], a[2]); }, {q, k, v});
  }
}

TEST_CASE("core.attention: result does not depend on the thread count") {
  Tensor q = rand_t({2, 4, 40, 16}, 61, DType::F32), k = rand_t({2, 4, 50, 16}, 62, DType::F32);
  Tensor v = rand_t({2, 4, 50, 16}, 63, DType::F32), b = rand_t({2, 4, 40, 50}, 64, DType::F32);
  auto go = [&]() {
    for (const Tensor& x : {q, k, v, b}) x.zero_grad();
    Tensor o = attention(q, k, v, b, Tensor(), Tensor(), true);
    sum(mul(o, o)).backward();
    return std::vector<Tensor>{o.detach(), q.grad(), k.grad(), v.grad(), b.grad()};
  };
  int keep = omp_get_max_threads();
  omp_set_num_threads(1);
  auto one = go();
  omp_set_num_threads(std::max(2, keep));
  auto many = go();
  omp_set_num_threads(keep);
  for (size_t i = 0; i < one.size(); ++i) CHECK(max_abs_diff(one[i], many[i]) == 0);
}

TEST_CASE("core.attention: errors name the offending argument") {
  Tensor q = zeros({1, 2, 3, 4}), k = zeros({1, 2, 5, 4}), v = zeros({1, 2, 5, 4});
  auto msg = [](auto f) {
    try {
      f();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK_THAT(msg([&] { attention(zeros({2, 3, 4}), k, v); }),
             Catch::Contains("[attention] q shape: got [2, 3, 4], expected [B,H,Lq,D]"));
  CHECK_THAT(msg([&] { attention(q, zeros({1, 2, 5, 3}), v); }), Catch::Contains("key width"));
  CHECK_THAT(msg([&] { attention(q, k, zeros({1, 2, 4, 4})); }), Catch::Contains("value length"));
  CHECK_THAT(msg([&] { attention(q, k, v, zeros({1, 2, 3, 4})); }), Catch::Contains("bias shape"));
  CHECK_THAT(msg([&] { attention(q, k, v, Tensor(), zeros({1, 5})); }),
             Catch::Contains("key_mask dtype: got f32, expected bool"));
  CHECK_THAT(msg([&] { attention(q, k, v, Tensor(), Tensor(), bool_mask({1, 1}, {1, 2})); }),
             Catch::Contains("query_mask shape"));
  CHECK_THAT(msg([&] { attention(zeros({1, 2, 6, 4}), k, v, Tensor(), Tensor(), Tensor(), true); }),
             Catch::Contains("causal needs Lq <= Lk"));
  CHECK_THAT(msg([&] { attention(q, k.to(DType::F64), v); }), Catch::Contains("dtype mismatch"));
}
