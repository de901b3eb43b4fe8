#include <catch2/catch.hpp>
#include <omp.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "core/kernels/gemm.h"
#include "core/kernels/gemm_lowp.h"

using namespace pup::kernels;

namespace {

std::vector<float> randoms(size_t n, uint32_t seed) {
  std::vector<float> v(n);
  for (float& x : v) {
    seed = seed * 1664525u + 1013904223u;
    x = float(int32_t(seed)) * (1.0f / 2147483648.0f);
  }
  return v;
}

uint32_t bits(float f) {
  uint32_t u;
  std::memcpy(&u, &f, 4);
  return u;
}

float from_bits(uint32_t u) {
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

const LowpIsa kPaths[] = {LowpIsa::Scalar, LowpIsa::Avx2, LowpIsa::Avx512, LowpIsa::Avx512Bf16};

// |fast - naive| bounded by rel * sum_p |x_ip| |w_jp| (+ the beta term's own size): the error
// scale of a reordered f32 dot product.
void check_against_naive(LowpIsa isa, WeightFormat fmt, int64_t m, int64_t n, int64_t k, float beta) {
  const int64_t ldx = k + 3, ldy = n + 5, ldw = k + 1;
  const std::vector<float> w = randoms(size_t(n * ldw), 7), x = randoms(size_t(m * ldx), 11);
  const LowpWeight pw(fmt, w.data(), n, k, ldw);
  std::vector<float> y0 = randoms(size_t(m * ldy), 13);
  if (beta == 0.f) y0.assign(y0.size(), std::numeric_limits<float>::quiet_NaN());  // must not leak
  std::vector<float> got = y0, want = y0;
  gemm_lowp_on(isa, m, x.data(), ldx, pw, beta, got.data(), ldy);
  // The dpbf16ps paths see x as PUP_LOWP_X says: compare them with the twin that models it (the
  // products are then the same and only the summation order differs).
  if (lowp_uses_dpbf16(isa, m, pw)) gemm_lowp_naive(lowp_x(), m, x.data(), ldx, pw, beta, want.data(), ldy);
  else gemm_lowp_naive(m, x.data(), ldx, pw, beta, want.data(), ldy);
  const double rel = 2e-6;
  std::vector<float> row(static_cast<size_t>(k));
  double worst = 0;
  for (int64_t j = 0; j < n; ++j) {
    pw.dequantize_row(j, row.data());
    for (int64_t i = 0; i < m; ++i) {
      double mag = 0;
      for (int64_t p = 0; p < k; ++p) mag += std::abs(double(x[size_t(i * ldx + p)]) * row[size_t(p)]);
      const size_t at = size_t(i * ldy + j);
      const double tol = rel * (mag + std::abs(double(y0[at]) * beta)) + 1e-30;
      worst = std::max(worst, std::abs(double(got[at]) - double(want[at])) / tol);
    }
  }
  INFO(lowp_isa_name(isa) << " " << weight_format_name(fmt) << " m " << m << " n " << n << " k " << k << " beta "
                          << beta);
  CHECK(worst <= 1.0);
  // Padding columns of y (between n and ldy) are never touched.
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = n; j < ldy && i * ldy + j < int64_t(got.size()); ++j) {
      const size_t at = size_t(i * ldy + j);
      CHECK((std::isnan(y0[at]) ? std::isnan(got[at]) : got[at] == y0[at]));
    }
}

}  // namespace

TEST_CASE("kernels.gemm_lowp: bf16 rounding is round-to-nearest-even with NaN kept") {
  CHECK(f32_to_bf16(1.0f) == 0x3F80);
  CHECK(f32_to_bf16(-2.0f) == 0xC000);
  CHECK(f32_to_bf16(from_bits(0x3F808000u)) == 0x3F80);  // 1 + 2^-8: tie, even stays
  CHECK(f32_to_bf16(from_bits(0x3F818000u)) == 0x3F82);  // 1 + 3 * 2^-8: tie, rounds up to even
  CHECK(f32_to_bf16(from_bits(0x3F808001u)) == 0x3F81);  // just above the tie
  CHECK(f32_to_bf16(std::numeric_limits<float>::infinity()) == 0x7F80);
  CHECK(f32_to_bf16(std::numeric_limits<float>::max()) == 0x7F80);  // overflows to +inf
  CHECK(f32_to_bf16(-0.0f) == 0x8000);
  CHECK(std::isnan(bf16_to_f32(f32_to_bf16(std::numeric_limits<float>::quiet_NaN()))));
  CHECK(std::isnan(bf16_to_f32(f32_to_bf16(from_bits(0x7F800001u)))));  // signalling NaN payload in low bits
  CHECK(bf16_to_f32(0x3FC0) == 1.5f);
  CHECK(bits(bf16_to_f32(0x8000)) == 0x80000000u);
}

TEST_CASE("kernels.gemm_lowp: int8 scales are per output row and round half to even") {
  const std::vector<float> w = {0.5f, -1.27f, 0.f, 0.005f,  //
                                0.f, 0.f, 0.f, 0.f,         //
                                2.54f, 0.01f, -0.03f, 0.03f};
  const LowpWeight q(WeightFormat::INT8, w.data(), 3, 4, 4);
  CHECK(q.ld() == 64);
  CHECK(q.scales()[0] == Approx(0.01f));
  CHECK(q.scales()[1] == 1.f);  // all-zero row
  CHECK(q.scales()[2] == Approx(0.02f));
  const int8_t* r0 = q.int8();
  CHECK(int(r0[0]) == 50);
  CHECK(int(r0[1]) == -127);
  CHECK(int(r0[2]) == 0);
  CHECK(int(r0[3]) == 0);  // 0.005 / 0.01 = 0.5: half to even
  const int8_t* r2 = q.int8() + 2 * q.ld();
  CHECK(int(r2[0]) == 127);
  CHECK(int(r2[1]) == 0);   // 0.5 again
  CHECK(int(r2[2]) == -2);  // -1.5: to even
  CHECK(int(r2[3]) == 2);   // 1.5
  for (int p = 4; p < 64; ++p) CHECK(int(r0[p]) == 0);  // zero padding
  std::vector<float> back(4);
  q.dequantize_row(2, back.data());
  CHECK(back[0] == Approx(2.54f));
  CHECK(back[2] == Approx(-0.04f));
  CHECK(q.bytes() == size_t(3 * 64 + 3 * 4));
  const std::vector<float> bad = {1.f, std::numeric_limits<float>::infinity()};
  CHECK_THROWS_WITH(LowpWeight(WeightFormat::INT8, bad.data(), 1, 2, 2), Catch::Contains("expected finite"));
}

TEST_CASE("kernels.gemm_lowp: the bf16 naive twin agrees with the f32 naive GEMM on widened weights") {
  const int64_t m = 3, n = 9, k = 70;
  const std::vector<float> w = randoms(size_t(n * k), 3), x = randoms(size_t(m * k), 5);
  const LowpWeight pw(WeightFormat::BF16, w.data(), n, k, k);
  std::vector<float> wide(size_t(n * k));
  for (int64_t j = 0; j < n; ++j) pw.dequantize_row(j, wide.data() + j * k);
  for (int64_t j = 0; j < n * k; ++j) CHECK(wide[size_t(j)] == bf16_to_f32(f32_to_bf16(w[size_t(j)])));
  std::vector<float> a(size_t(m * n)), b(size_t(m * n));
  gemm_lowp_naive(m, x.data(), k, pw, 0.f, a.data(), n);
  gemm_naive<float>(false, true, m, n, k, 1.f, x.data(), k, wide.data(), k, 0.f, b.data(), n);
  // Equal up to FMA contraction, which the compiler may apply to one loop and not the other.
  for (size_t i = 0; i < a.size(); ++i) CHECK(a[i] == Approx(b[i]).epsilon(1e-6).margin(1e-6));
}

TEST_CASE("kernels.gemm_lowp: every ISA path matches the naive twin") {
  for (LowpIsa isa : kPaths) {
    if (!lowp_isa_supported(isa)) {
      WARN("skipping " << lowp_isa_name(isa) << ": not supported by this CPU");
      continue;
    }
    for (WeightFormat fmt : {WeightFormat::BF16, WeightFormat::INT8})
      for (int64_t m : {1, 2, 3, 4, 5, 19})
        for (int64_t k : {1, 31, 64, 100, 1030})
          for (int64_t n : {1, 6, 67, 130}) check_against_naive(isa, fmt, m, n, k, (m + k) % 2 ? 0.f : 1.f);
  }
}

TEST_CASE("kernels.gemm_lowp: results are bitwise the same for 1 and 2 threads") {
  const int saved = omp_get_max_threads();
  for (WeightFormat fmt : {WeightFormat::BF16, WeightFormat::INT8})
    for (int64_t m : {1, 3, 40}) {
      const int64_t n = 1000, k = 1030;
      const std::vector<float> w = randoms(size_t(n * k), 17), x = randoms(size_t(m * k), 19);
      const LowpWeight pw(fmt, w.data(), n, k, k);
      std::vector<float> y1(size_t(m * n)), y2(size_t(m * n));
      omp_set_num_threads(1);
      gemm_lowp(m, x.data(), k, pw, 0.f, y1.data(), n);
      omp_set_num_threads(2);
      gemm_lowp(m, x.data(), k, pw, 0.f, y2.data(), n);
      INFO(weight_format_name(fmt) << " m " << m);
      CHECK(y1 == y2);
    }
  omp_set_num_threads(saved);
}

TEST_CASE("kernels.gemm_lowp: argument errors name the problem") {
  const std::vector<float> w = randoms(8 * 4, 1), x = randoms(16, 2);
  const LowpWeight pw(WeightFormat::BF16, w.data(), 8, 4, 4);
  std::vector<float> y(64);
  CHECK_THROWS_WITH(gemm_lowp(2, x.data(), 3, pw, 0.f, y.data(), 8), Catch::Contains("strides"));
  CHECK_THROWS_WITH(gemm_lowp(-1, x.data(), 4, pw, 0.f, y.data(), 8), Catch::Contains("expected >= 0"));
  CHECK_THROWS_WITH(LowpWeight(WeightFormat::BF16, w.data(), 2, 5, 4), Catch::Contains("ldw >= cols"));
  CHECK(lowp_isa_supported(LowpIsa::Scalar));
  CHECK(lowp_isa() != LowpIsa::Auto);
}
