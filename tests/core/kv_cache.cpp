#include <catch2/catch.hpp>

#include <cmath>
#include <functional>
#include <string>

#include "core/kv_cache.h"
#include "core/ops/attention.h"
#include "core/pup.h"
#include "test_util.h"

using namespace pup;
using pup::test::max_abs_diff;

namespace {


Tensor rnd(const Shape& s, uint64_t seed, DType t = DType::F32) {
  Generator g(seed);
  return uniform(s, -1, 1, g, t);
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

}  // namespace

TEST_CASE("core.kv_cache: token-by-token decoding equals full causal attention") {
  const int64_t B = 2, H = 3, L = 7, D = 5, Dv = 4, layers = 2;
  for (DType t : {DType::F32, DType::F64}) {
    INFO(dtype_name(t));
    double tol = t == DType::F32 ? 1e-6 : 1e-13;
    KVCache cache(layers, B, H, 10, D, t, Dv);
    std::vector<Tensor> q, k, v, full;
    for (int64_t l = 0; l < layers; ++l) {
      q.push_back(rnd({B, H, L, D}, 10 * l + 1, t));
      k.push_back(rnd({B, H, L, D}, 10 * l + 2, t));
      v.push_back(rnd({B, H, L, Dv}, 10 * l + 3, t));
      full.push_back(attention(q[l], k[l], v[l], Tensor(), Tensor(), Tensor(), true));
    }
    const void* storage = cache.keys(0).storage()->data;
    // Prefill three positions as one chunk, then decode one position at a time; layers interleave
    // as in a decoder step.
    for (int64_t pos = 0; pos < L;) {
      int64_t n = pos == 0 ? 3 : 1;
      for (int64_t l = 0; l < layers; ++l) {
        cache.append(l, narrow(k[l], 2, pos, n), narrow(v[l], 2, pos, n));
        Tensor o = cache.attend(l, narrow(q[l], 2, pos, n));
        CHECK(max_abs_diff(o, narrow(full[l], 2, pos, n)) < tol);
      }
      pos += n;
      CHECK(cache.length() == pos);
    }
    CHECK(cache.keys(1).storage()->data == storage);  // one allocation for all layers, never grown
    CHECK(max_abs_diff(cache.keys(1), k[1]) == 0);
    CHECK(max_abs_diff(cache.values(0), v[0]) == 0);

    // After reset the same storage serves a new sequence.
    cache.reset();
    CHECK(cache.length() == 0);
    cache.append(0, narrow(k[1], 2, 0, 2), narrow(v[1], 2, 0, 2));
    CHECK(cache.length(0) == 2);
    CHECK(cache.length() == 0);  // layer 1 holds nothing yet
    Tensor o = cache.attend(0, narrow(q[1], 2, 1, 1));
    CHECK(max_abs_diff(o, narrow(full[1], 2, 1, 1)) < tol);
  }
}

TEST_CASE("core.kv_cache: key masks and strided inputs pass through") {
  const int64_t B = 2, H = 2, L = 5, D = 3;
  KVCache cache(1, B, H, 8, D);
  // Keys and values in [B,L,H,D] layout, appended through permuted views.
  Tensor k = rnd({B, L, H, D}, 21), v = rnd({B, L, H, D}, 22), q = rnd({B, H, 1, D}, 23);
  cache.append(0, permute(k, {0, 2, 1, 3}), permute(v, {0, 2, 1, 3}));
  Tensor mask = empty({B, 8}, DType::Bool);
  for (int64_t i = 0; i < 16; ++i) mask.data<uint8_t>()[i] = (i % 8) != 0;  // left padding of one
  Tensor want = attention(q, permute(k, {0, 2, 1, 3}), permute(v, {0, 2, 1, 3}), Tensor(),
                          narrow(mask, 1, 0, L), Tensor(), true);
  CHECK(max_abs_diff(cache.attend(0, q, mask), want) < 1e-6);
  CHECK(max_abs_diff(cache.attend(0, q, narrow(mask, 1, 0, L)), want) < 1e-6);
  // The mask matters: without it key 0 takes part.
  CHECK(max_abs_diff(cache.attend(0, q), want) > 1e-4);
}

TEST_CASE("core.kv_cache: overflow and shape errors leave the cache unchanged") {
  KVCache cache(2, 1, 2, 4, 3);
  cache.append(1, zeros({1, 2, 3, 3}), zeros({1, 2, 3, 3}));
  CHECK_THAT(error_of([&] { cache.append(1, zeros({1, 2, 2, 3}), zeros({1, 2, 2, 3})); }),
             Catch::Contains("[KVCache::append] overflow: got 3 cached + 2 new positions, expected <= max_len 4"));
  CHECK(cache.length(1) == 3);
  cache.append(1, ones({1, 2, 1, 3}), ones({1, 2, 1, 3}));  // exactly full is fine
  CHECK(cache.length(1) == 4);
  CHECK_THAT(error_of([&] { cache.append(0, zeros({1, 3, 1, 3}), zeros({1, 3, 1, 3})); }),
             Catch::Contains("keys shape: got [1, 3, 1, 3], expected [1, 2, T, 3]"));
  CHECK_THAT(error_of([&] { cache.append(0, zeros({1, 2, 1, 3}), zeros({1, 2, 2, 3})); }),
             Catch::Contains("values shape"));
  CHECK_THAT(error_of([&] { cache.append(2, zeros({1, 2, 1, 3}), zeros({1, 2, 1, 3})); }),
             Catch::Contains("layer: got 2, expected in [0, 2)"));
  CHECK_THAT(error_of([&] { cache.append(0, zeros({1, 2, 1, 3}, DType::F64), zeros({1, 2, 1, 3}, DType::F64)); }),
             Catch::Contains("dtype"));
  CHECK_THAT(error_of([&] { cache.attend(0, zeros({1, 2, 1, 3})); }), Catch::Contains("T <= the cached length"));
  CHECK(cache.length(0) == 0);
}
