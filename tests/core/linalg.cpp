#include <catch2/catch.hpp>

#include <array>

#include "core/kernels/gemm.h"
#include "core/pup.h"
#include "gradcheck.h"

using namespace pup;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {
// Reference product from loops, for shapes [B?, M, K] x [B?, K, N].
Tensor naive_matmul(const Tensor& a, const Tensor& b) {
  int64_t M = a.size(-2), K = a.size(-1), N = b.size(-1);
  Tensor out = zeros({M, N}, DType::F64);
  for (int64_t i = 0; i < M; ++i)
    for (int64_t j = 0; j < N; ++j) {
      double s = 0;
      for (int64_t k = 0; k < K; ++k) s += a.at({i, k}) * b.at({k, j});
      out.data<double>()[i * N + j] = s;
    }
  return out;
}
}  // namespace

TEST_CASE("core.linalg: matmul agrees with loops for all layouts") {
  Tensor a = rand64({5, 7}, 1, -1, 1, false), b = rand64({7, 3}, 2, -1, 1, false);
  Tensor ref = naive_matmul(a, b);
  auto close = [](const Tensor& x, const Tensor& y) {
    return amax(abs(sub(x, y))).item() < 1e-12;
  };
  CHECK(close(matmul(a, b), ref));
  CHECK(close(matmul(t(t(a).contiguous()), b), ref));   // transposed view of A
  CHECK(close(matmul(a, t(t(b).contiguous())), ref));   // transposed view of B
  CHECK(close(matmul(slice(a, 1, 0, 7), b), ref));
  Tensor a3 = expand(unsqueeze(a, 0), {3, 5, 7}).contiguous();
  Tensor r3 = matmul(a3, b);  // shared right matrix: batch folded into M
  CHECK(r3.shape() == Shape{3, 5, 3});
  CHECK(close(select(r3, 0, 2), ref));
  Tensor b4 = expand(unsqueeze(unsqueeze(b, 0), 0), {2, 3, 7, 3});
  Tensor r4 = matmul(a3, b4);  // broadcast batch [3] against [2,3]
  CHECK(r4.shape() == Shape{2, 3, 5, 3});
  CHECK(close(select(select(r4, 0, 1), 0, 1), ref));
  Tensor v = rand64({7}, 3, -1, 1, false);
  CHECK(matmul(a, v).shape() == Shape{5});
  CHECK(matmul(v, b).shape() == Shape{3});
  CHECK(matmul(v, v).dim() == 0);
  CHECK_THROWS_WITH(matmul(a, a), Catch::Contains("[matmul] inner sizes"));
}

TEST_CASE("core.linalg: linear is x W^T + b") {
  Tensor x = rand64({2, 4, 3}, 5, -1, 1, false), w = rand64({6, 3}, 6, -1, 1, false);
  Tensor b = rand64({6}, 7, -1, 1, false);
  Tensor y = linear(x, w, b);
  Tensor ref = add(matmul(x, t(w)), b);
  CHECK(y.shape() == Shape{2, 4, 6});
  CHECK(amax(abs(sub(y, ref))).item() < 1e-12);
  CHECK_THROWS_WITH(linear(x, t(w)), Catch::Contains("[linear] input features"));
}

TEST_CASE("core.linalg: gradient checks") {
  Tensor a = rand64({4, 3}, 8), b = rand64({3, 5}, 9), c = rand64({2, 4, 3}, 10);
  Tensor w = rand64({5, 3}, 11), bias = rand64({5}, 12);
  CHECK_GRAD([](const V& v) { return matmul(v[0], v[1]); }, {a, b});
  CHECK_GRAD([](const V& v) { return matmul(v[0], v[1]); }, {c, b});
  CHECK_GRAD([](const V& v) { return matmul(transpose(v[1], 0, 1), transpose(v[0], -1, -2)); }, {c, b});
  CHECK_GRAD([](const V& v) { return bmm(v[0], expand(unsqueeze(v[1], 0), {2, 3, 5})); }, {c, b});
  CHECK_GRAD([](const V& v) { return linear(v[0], v[1], v[2]); }, {c, w, bias});
  CHECK_GRAD([](const V& v) { return matmul(select(v[0], 0, 1), v[1]); }, {a, b});
}

TEST_CASE("core.linalg: the gemm kernel matches its naive twin") {
  Generator g(3);
  for (auto [m, n, k] : std::vector<std::array<int64_t, 3>>{{1, 1, 1}, {17, 33, 65}, {64, 300, 7}, {3, 1, 500}}) {
    for (int ta = 0; ta < 2; ++ta)
      for (int tb = 0; tb < 2; ++tb) {
        Tensor A = uniform({m * k}, -1, 1, g), B = uniform({k * n}, -1, 1, g);
        Tensor C1 = uniform({m * n}, -1, 1, g);
        Tensor C2 = C1.clone();
        int64_t lda = ta ? m : k, ldb = tb ? k : n;
        kernels::gemm(ta, tb, m, n, k, 0.5f, A.data<float>(), lda, B.data<float>(), ldb, 2.0f,
                      C1.data<float>(), n);
        kernels::gemm_naive<float>(ta, tb, m, n, k, 0.5f, A.data<float>(), lda, B.data<float>(), ldb,
                                   2.0f, C2.data<float>(), n);
        INFO("m " << m << " n " << n << " k " << k << " ta " << ta << " tb " << tb);
        CHECK(amax(abs(sub(C1, C2))).item() < 1e-4);
      }
  }
}
