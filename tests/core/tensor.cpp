#include <catch2/catch.hpp>

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "core/allocator.h"
#include "core/pup.h"

using namespace pup;

TEST_CASE("core.tensor: creation, dtype conversion and element access") {
  Tensor a = arange(6, DType::F32);
  REQUIRE(a.shape() == Shape{6});
  CHECK(a.at({5}) == 5.0);
  Tensor b = reshape(a, {2, 3});
  CHECK(b.at({1, 0}) == 3.0);
  CHECK(b.storage() == a.storage());  // a view
  Tensor h = b.to(DType::F16).to(DType::F32);
  CHECK(h.to_vector<float>() == a.to_vector<float>());
  Tensor bf = full({2}, 1.00390625, DType::BF16);  // 1 + 2^-8 rounds to even: 1.0
  CHECK(bf.to(DType::F32).at({0}) == 1.0);
  CHECK(full({}, 3.5, DType::I64).item() == 3.0);
  CHECK(zeros({0, 4}).numel() == 0);
}

TEST_CASE("core.tensor: f16 conversion matches IEEE rounding") {
  CHECK(f16_to_f32(f32_to_f16(65504.f)) == 65504.f);
  CHECK(std::isinf(f16_to_f32(f32_to_f16(65520.f))));
  CHECK(f16_to_f32(f32_to_f16(1e-7f)) == Approx(1.1920929e-07).epsilon(1e-6));  // 2 subnormal steps
  CHECK(f16_to_f32(f32_to_f16(0.1f)) == 0.0999755859375f);
  CHECK(std::isnan(f16_to_f32(f32_to_f16(NAN))));
  for (uint32_t h = 0; h < 0x7c00; ++h) CHECK(f32_to_f16(f16_to_f32(uint16_t(h))) == h);
}

TEST_CASE("core.tensor: mixing dtypes is an error naming the op and both dtypes") {
  Tensor a = ones({2}, DType::F32), b = ones({2}, DType::F64);
  CHECK_THROWS_WITH(add(a, b), Catch::Contains("[add]") && Catch::Contains("f32") && Catch::Contains("f64"));
  CHECK_THROWS_WITH(exp(ones({2}, DType::I64)), Catch::Contains("[exp] dtype: got i64"));
}

TEST_CASE("core.tensor: views share storage, reshape copies only when it must") {
  Tensor a = reshape(arange(24, DType::F32), {2, 3, 4});
  Tensor p = permute(a, {2, 0, 1});
  CHECK(p.shape() == Shape{4, 2, 3});
  CHECK(!p.is_contiguous());
  CHECK(p.at({3, 1, 2}) == a.at({1, 2, 3}));
  Tensor f = reshape(p, {4, 6});  // axes 0,1 of p chain: still a view
  CHECK(f.storage() == a.storage());
  CHECK(f.at({3, 5}) == a.at({1, 2, 3}));
  Tensor g = reshape(p, {24});  // needs a copy
  CHECK(g.storage() != a.storage());
  CHECK(g.at({23}) == a.at({1, 2, 3}));
  Tensor s = slice(a, 2, 1, 4, 2);  // [2,3,2]
  CHECK(s.shape() == Shape{2, 3, 2});
  CHECK(s.at({1, 1, 1}) == a.at({1, 1, 3}));
  Tensor m = reshape(slice(a, 0, 1, 2), {12});  // contiguous slab: still a view
  CHECK(m.storage() == a.storage());
  CHECK(m.at({0}) == 12.0);
  Tensor e = expand(reshape(arange(3, DType::F32), {3, 1}), {2, 3, 4});
  CHECK(e.strides()[0] == 0);
  CHECK(e.at({1, 2, 3}) == 2.0);
  CHECK(select(a, 1, -1).at({0, 0}) == 8.0);
  CHECK(slice(a, 1, -2, 100).shape() == Shape{2, 2, 4});
  CHECK_THROWS_WITH(reshape(a, {5, -1}), Catch::Contains("[reshape]"));
}

TEST_CASE("core.tensor: broadcasting over non-contiguous operands") {
  Tensor a = transpose(reshape(arange(6, DType::F64), {2, 3}), 0, 1);  // [3,2]
  Tensor b = reshape(from_vector<double>({10, 20}, {2}), {1, 2});
  Tensor c = a + b;
  CHECK(c.shape() == Shape{3, 2});
  CHECK(c.at({2, 1}) == 5 + 20);
  CHECK_THROWS_WITH(add(ones({2, 3}), ones({4})), Catch::Contains("do not broadcast"));
}

TEST_CASE("core.tensor: seeded RNG is deterministic across thread counts") {
  Generator g1(42), g2(42);
  Tensor a = normal({300000}, 0, 1, g1);
  Tensor b;
  {
    int prev = omp_get_max_threads();
    omp_set_num_threads(1);
    b = normal({300000}, 0, 1, g2);
    omp_set_num_threads(prev);
  }
  CHECK(std::memcmp(a.raw_data(), b.raw_data(), 300000 * 4) == 0);
  CHECK(mean(a).item() == Approx(0).margin(0.01));
  CHECK(var(a).item() == Approx(1).epsilon(0.01));
  Tensor p = randperm(100, g1);
  auto v = p.to_vector<int64_t>();
  std::sort(v.begin(), v.end());
  for (int i = 0; i < 100; ++i) CHECK(v[i] == i);
}

TEST_CASE("core.tensor: large blocks are reused after release and come back zeroed") {
  allocator_trim();
  void* first;
  {
    Tensor a = ones({4 << 20}, DType::F32);  // 16 MiB
    first = a.raw_data();
  }
  AllocatorStats s0 = allocator_stats();
  CHECK(s0.cached_bytes >= (16u << 20));
  Tensor b = zeros({4 << 20}, DType::F32);
  CHECK(b.raw_data() == first);
  CHECK(sum(b).item() == 0.0);  // the reused block was cleared
  CHECK(allocator_stats().hits == s0.hits + 1);
}
