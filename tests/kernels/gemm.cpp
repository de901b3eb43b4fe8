#include <catch2/catch.hpp>
#include <omp.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "core/kernels/gemm.h"

using namespace pup::kernels;

namespace {

const std::vector<Isa> kAll = {Isa::Scalar, Isa::Avx2, Isa::Avx512};

std::vector<Isa> supported_isas() {
  std::vector<Isa> r;
  for (Isa i : kAll)
    if (gemm_isa_supported(i)) r.push_back(i);
  return r;
}

// Deterministic values in [-1, 1) without pulling in the tensor library.
struct Lcg {
  uint64_t s;
  explicit Lcg(uint64_t seed) : s(seed * 0x9E3779B97F4A7C15ull + 1) {}
  float next() {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return float(int32_t(s >> 32)) * (1.0f / 2147483648.0f);
  }
};

constexpr float kSentinel = 12345.0f;

// One problem in row-major storage with optional extra row stride, plus its reference computed by
// gemm_naive in double from the same float inputs.
struct Problem {
  bool ta, tb;
  int64_t m, n, k, lda, ldb, ldc;
  float alpha, beta;
  std::vector<float> a, b, c0;
  std::vector<double> ref, bound;

  Problem(bool ta_, bool tb_, int64_t m_, int64_t n_, int64_t k_, float alpha_, float beta_, int64_t pad,
          uint64_t seed)
      : ta(ta_), tb(tb_), m(m_), n(n_), k(k_), alpha(alpha_), beta(beta_) {
    lda = (ta ? m : k) + pad;
    ldb = (tb ? k : n) + pad;
    ldc = n + pad;
    Lcg g(seed);
    a.resize(size_t((ta ? k : m) * lda));
    b.resize(size_t((tb ? n : k) * ldb));
    for (float& x : a) x = g.next();
    for (float& x : b) x = g.next();
    // Padding of C is a sentinel that must survive; with beta = 0 the valid part is NaN, which
    // must not leak into the result.
    c0.assign(size_t(m * ldc), kSentinel);
    for (int64_t i = 0; i < m; ++i)
      for (int64_t j = 0; j < n; ++j)
        c0[size_t(i * ldc + j)] = beta == 0.f ? std::numeric_limits<float>::quiet_NaN() : g.next();
    std::vector<double> ad(a.begin(), a.end()), bd(b.begin(), b.end()), cd(c0.begin(), c0.end());
    ref = cd;
    gemm_naive<double>(ta, tb, m, n, k, alpha, ad.data(), lda, bd.data(), ldb, beta, ref.data(), ldc);
    // |alpha| sum |a||b| + |beta c|: the scale of the rounding error of any summation order.
    for (double& x : ad) x = std::fabs(x);
    for (double& x : bd) x = std::fabs(x);
    for (double& x : cd) x = std::isnan(x) ? 0.0 : std::fabs(x);
    bound = cd;
    gemm_naive<double>(ta, tb, m, n, k, std::fabs(double(alpha)), ad.data(), lda, bd.data(), ldb,
                       std::fabs(double(beta)), bound.data(), ldc);
  }

  std::vector<float> run(Isa isa) const {
    std::vector<float> c = c0;
    gemm_on(isa, ta, tb, m, n, k, alpha, a.data(), lda, b.data(), ldb, beta, c.data(), ldc);
    return c;
  }

  // Number of wrong elements (valid part off by more than the float error bound, or padding touched).
  int64_t errors(const std::vector<float>& c) const {
    const double tol = double(k + 4) * std::ldexp(1.0, -23);
    int64_t bad = 0;
    for (int64_t i = 0; i < m; ++i)
      for (int64_t j = 0; j < ldc; ++j) {
        size_t o = size_t(i * ldc + j);
        if (j >= n) bad += c[o] != kSentinel;
        else bad += !(std::fabs(double(c[o]) - ref[o]) <= tol * bound[o] + 1e-30);
      }
    return bad;
  }
};

struct Shape {
  int64_t m, n, k;
};

// Odd sizes around every tile and block edge (MR 4/6/14, NR 8/16/32, KC 256, MC 128..252,
// NC 2048/4096), primes and powers of two, and each special path (M <= 4, N <= 4).
const std::vector<Shape> kShapes = {
    {1, 1, 1},     {1, 7, 5},      {1, 300, 257},  {1, 33, 300},   {2, 16, 16},   {2, 100, 31},
    {3, 1, 500},   {3, 97, 64},    {4, 257, 17},   {4, 31, 1},     {1, 515, 40},  {5, 1, 7},
    {64, 2, 300},  {300, 3, 255},  {97, 4, 16},    {5, 5, 5},      {6, 16, 256},  {7, 17, 257},
    {13, 31, 2},   {14, 32, 64},   {15, 33, 100},  {28, 64, 1},    {29, 65, 3},   {16, 48, 299},
    {17, 33, 65},  {64, 300, 7},   {97, 101, 103}, {128, 128, 128}, {255, 37, 41}, {257, 64, 33},
    {300, 300, 13}, {31, 257, 300}, {600, 40, 20},  {37, 45, 700},  {5, 4100, 3},  {253, 8, 9},
    {199, 211, 223}, {100, 5, 64},
};

struct AlphaBeta {
  float alpha, beta;
};
const std::vector<AlphaBeta> kAlphaBeta = {{1, 0}, {0.5f, 2}, {-1.5f, 1}, {1, -0.5f}, {2, 0}};

}  // namespace

TEST_CASE("kernels.gemm: every ISA path matches gemm_naive on odd shapes, transposes and strides") {
  const std::vector<Isa> isas = supported_isas();
  for (Isa isa : kAll)
    if (!gemm_isa_supported(isa)) WARN("skipped ISA not on this CPU: " << isa_name(isa));
  uint64_t seed = 1;
  for (size_t s = 0; s < kShapes.size(); ++s) {
    const Shape sh = kShapes[s];
    for (int t = 0; t < 4; ++t) {
      const AlphaBeta ab = kAlphaBeta[(s + size_t(t)) % kAlphaBeta.size()];
      const int64_t pad = (s + size_t(t)) % 3 == 0 ? 0 : 3;
      Problem p(t & 1, t & 2, sh.m, sh.n, sh.k, ab.alpha, ab.beta, pad, seed++);
      for (Isa isa : isas) {
        INFO(isa_name(isa) << " m " << sh.m << " n " << sh.n << " k " << sh.k << " ta " << (t & 1)
                           << " tb " << ((t & 2) >> 1) << " alpha " << ab.alpha << " beta " << ab.beta
                           << " pad " << pad);
        CHECK(p.errors(p.run(isa)) == 0);
      }
    }
  }
}

TEST_CASE("kernels.gemm: the error check catches a wrong product") {
  // Guards the tolerance above: a single flipped input element must be detected.
  Problem p(false, true, 37, 45, 300, 1.f, 0.f, 3, 99);
  std::vector<float> c = p.run(Isa::Scalar);
  REQUIRE(p.errors(c) == 0);
  Problem q = p;
  q.a[5] = -q.a[5] + 0.25f;
  CHECK(p.errors(q.run(Isa::Scalar)) > 0);
  c[0] += 0.1f;
  CHECK(p.errors(c) == 1);
  c[0] = p.c0[0];
  c[size_t(p.n)] = 0.f;  // padding
  CHECK(p.errors(c) >= 1);
}

TEST_CASE("kernels.gemm: values of a hand-computed product") {
  // [1 2; 3 4] x [5 6; 7 8] = [19 22; 43 50], then alpha 2 and beta 1 on C = [1 1; 1 1].
  // 9 x 9 embeds it so the packed path (M > 4, N > 4) also sees it.
  for (Isa isa : supported_isas()) {
    const int64_t d = 9;
    std::vector<float> a(d * d, 0.f), b(d * d, 0.f), c(d * d, 1.f);
    a[0] = 1, a[1] = 2, a[d] = 3, a[d + 1] = 4;
    b[0] = 5, b[1] = 6, b[d] = 7, b[d + 1] = 8;
    gemm_on(isa, false, false, d, d, d, 2.f, a.data(), d, b.data(), d, 1.f, c.data(), d);
    INFO(isa_name(isa));
    CHECK(c[0] == 39.f);
    CHECK(c[1] == 45.f);
    CHECK(c[size_t(d)] == 87.f);
    CHECK(c[size_t(d + 1)] == 101.f);
    CHECK(c[2] == 1.f);
    CHECK(c[size_t(d * d - 1)] == 1.f);
    // The same 2 x 2 through the small-M path, with A transposed.
    std::vector<float> at = {1, 3, 2, 4}, b2 = {5, 6, 7, 8}, c2(4, std::nanf(""));
    gemm_on(isa, true, false, 2, 2, 2, 1.f, at.data(), 2, b2.data(), 2, 0.f, c2.data(), 2);
    CHECK(c2 == std::vector<float>{19, 22, 43, 50});
  }
}

TEST_CASE("kernels.gemm: degenerate sizes") {
  for (Isa isa : supported_isas()) {
    INFO(isa_name(isa));
    std::vector<float> a(12, 1.f), b(12, 1.f);
    std::vector<float> c(12, std::nanf(""));
    gemm_on(isa, false, false, 3, 4, 0, 1.f, a.data(), 1, b.data(), 4, 0.f, c.data(), 4);
    CHECK(c == std::vector<float>(12, 0.f));  // k = 0, beta = 0: zeros, NaN gone
    std::vector<float> c2(12, 3.f);
    gemm_on(isa, false, false, 3, 4, 0, 1.f, a.data(), 1, b.data(), 4, 0.5f, c2.data(), 4);
    CHECK(c2 == std::vector<float>(12, 1.5f));
    std::vector<float> c3(12, 7.f);
    gemm_on(isa, false, false, 0, 4, 3, 1.f, a.data(), 3, b.data(), 4, 0.f, c3.data(), 4);
    gemm_on(isa, false, false, 3, 0, 3, 1.f, a.data(), 3, b.data(), 4, 0.f, c3.data(), 4);
    CHECK(c3 == std::vector<float>(12, 7.f));
  }
  std::vector<float> x(4);
  CHECK_THROWS_WITH(gemm(false, false, -1, 2, 2, 1.f, x.data(), 2, x.data(), 2, 0.f, x.data(), 2),
                    Catch::Contains("[gemm] sizes"));
}

TEST_CASE("kernels.gemm: results are bitwise identical for 1 and 2 threads") {
  const int saved = omp_get_max_threads();
  // Each shape is big enough to start a team and covers one path: packed with several K and M
  // blocks, small M with B^T and with B, small N.
  const std::vector<std::array<int64_t, 5>> cases = {
      {257, 300, 300, 0, 1}, {300, 97, 600, 1, 0}, {3, 2000, 600, 0, 1}, {2, 1500, 700, 1, 0},
      {200, 3, 3000, 0, 0},  {500, 4, 1200, 0, 1}};
  for (auto [m, n, k, ta, tb] : cases) {
    Problem p(ta, tb, m, n, k, 1.25f, 0.75f, 1, uint64_t(m * 31 + n));
    for (Isa isa : supported_isas()) {
      omp_set_num_threads(1);
      std::vector<float> c1 = p.run(isa);
      omp_set_num_threads(2);
      std::vector<float> c2 = p.run(isa);
      INFO(isa_name(isa) << " m " << m << " n " << n << " k " << k << " ta " << ta << " tb " << tb);
      CHECK(p.errors(c1) == 0);
      CHECK(std::memcmp(c1.data(), c2.data(), c1.size() * sizeof(float)) == 0);
    }
  }
  omp_set_num_threads(saved);
}

TEST_CASE("kernels.gemm: the process-wide ISA choice") {
  const Isa saved = gemm_isa();
  CHECK(saved != Isa::Auto);
  CHECK(gemm_isa_supported(saved));
  gemm_set_isa(Isa::Auto);
  CHECK(gemm_isa() != Isa::Auto);
  CHECK(gemm_isa_supported(Isa::Scalar));
  Problem p(false, true, 40, 50, 60, 1.f, 0.f, 0, 5);
  for (Isa isa : kAll) {
    if (!gemm_isa_supported(isa)) {
      CHECK_THROWS_WITH(gemm_set_isa(isa), Catch::Contains("not supported"));
      continue;
    }
    gemm_set_isa(isa);
    CHECK(gemm_isa() == isa);
    // gemm() must now run exactly the kernels of `isa`.
    std::vector<float> c = p.c0;
    gemm(p.ta, p.tb, p.m, p.n, p.k, p.alpha, p.a.data(), p.lda, p.b.data(), p.ldb, p.beta, c.data(), p.ldc);
    std::vector<float> ref = p.run(isa);
    CHECK(std::memcmp(c.data(), ref.data(), c.size() * sizeof(float)) == 0);
  }
  gemm_set_isa(saved);
}

TEST_CASE("kernels.gemm: the double path matches gemm_naive") {
  Lcg g(7);
  for (auto [m, n, k] : std::vector<std::array<int64_t, 3>>{{1, 1, 1}, {5, 3, 7}, {33, 17, 300}}) {
    for (int t = 0; t < 4; ++t) {
      const bool ta = t & 1, tb = t & 2;
      std::vector<double> a(size_t(m * k)), b(size_t(k * n)), c1(size_t(m * n)), c2;
      for (double& x : a) x = g.next();
      for (double& x : b) x = g.next();
      for (double& x : c1) x = g.next();
      c2 = c1;
      gemm(ta, tb, m, n, k, 0.5, a.data(), ta ? m : k, b.data(), tb ? k : n, -2.0, c1.data(), n);
      gemm_naive<double>(ta, tb, m, n, k, 0.5, a.data(), ta ? m : k, b.data(), tb ? k : n, -2.0, c2.data(), n);
      INFO("m " << m << " n " << n << " k " << k << " t " << t);
      for (size_t i = 0; i < c1.size(); ++i) CHECK(c1[i] == Approx(c2[i]).margin(1e-12));
    }
  }
}
