// AVX2 + FMA leaves of the reduced-precision weight GEMM (bf16 widened by a shift, int8 by sign
// extension). Target pragmas keep the rest of the build baseline; gemm_lowp.cpp calls in only after
// CPUID reported AVX2 and FMA.
#include <immintrin.h>

#include <cstdint>

#include "core/kernels/gemm_lowp_kernels.h"

#pragma GCC push_options
#pragma GCC target("avx2,fma")

namespace pup::kernels::detail {
namespace {

// 2 rows x up to 4 x rows = 8 accumulators, 4 widened weight vectors and one x vector: 13 of the
// 16 ymm registers.
constexpr int kRows = 2;
constexpr int kAheadBytes = 1024;

inline __m256i mask8(int64_t cnt) {
  const int c = cnt >= 8 ? 8 : cnt <= 0 ? 0 : int(cnt);
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(c), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

inline __m256 widen8(const uint16_t* p) {
  const __m128i h = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
  return _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_cvtepu16_epi32(h), 16));
}

inline __m256 widen8(const int8_t* p) {
  const __m128i q = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(p));
  return _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(q));
}

inline float hsum(__m256 v) {
  __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  s = _mm_add_ps(s, _mm_movehl_ps(s, s));
  s = _mm_add_ss(s, _mm_movehdup_ps(s));
  return _mm_cvtss_f32(s);
}

inline void put(float* y, float v, float beta) { *y = beta == 0.f ? v : v + beta * *y; }

// 16 elements per step (two 8-lane halves in sequence); x tails masked, weight tails are padding.
template <int M, int R, class W>
void dots(int64_t k, const float* x, int64_t ldx, const W* w, int64_t ld, float out[M][R]) {
  __m256 acc[M][R];
  for (int i = 0; i < M; ++i)
    for (int r = 0; r < R; ++r) acc[i][r] = _mm256_setzero_ps();
  for (int64_t p = 0; p < k; p += 16) {
    __m256 w0[R], w1[R];
    for (int r = 0; r < R; ++r) {
      const W* wr = w + r * ld + p;
      _mm_prefetch(reinterpret_cast<const char*>(wr) + kAheadBytes, _MM_HINT_T0);
      w0[r] = widen8(wr);
      w1[r] = widen8(wr + 8);
    }
    const bool full = p + 16 <= k;
    const __m256i m0 = mask8(k - p), m1 = mask8(k - p - 8);
    for (int i = 0; i < M; ++i) {
      const float* xi = x + i * ldx + p;
      const __m256 x0 = full ? _mm256_loadu_ps(xi) : _mm256_maskload_ps(xi, m0);
      for (int r = 0; r < R; ++r) acc[i][r] = _mm256_fmadd_ps(x0, w0[r], acc[i][r]);
      const __m256 x1 = full ? _mm256_loadu_ps(xi + 8) : _mm256_maskload_ps(xi + 8, m1);
      for (int r = 0; r < R; ++r) acc[i][r] = _mm256_fmadd_ps(x1, w1[r], acc[i][r]);
    }
  }
  for (int i = 0; i < M; ++i)
    for (int r = 0; r < R; ++r) out[i][r] = hsum(acc[i][r]);
}

template <int M, class W>
void gemv_m(int64_t n, int64_t k, const float* x, int64_t ldx, const W* w, int64_t ld, const float* scale,
            float beta, float* y, int64_t ldy) {
  int64_t j = 0;
  for (; j + kRows <= n; j += kRows) {
    float out[M][kRows];
    dots<M, kRows>(k, x, ldx, w + j * ld, ld, out);
    for (int i = 0; i < M; ++i)
      for (int r = 0; r < kRows; ++r) put(y + i * ldy + j + r, scale ? scale[j + r] * out[i][r] : out[i][r], beta);
  }
  for (; j < n; ++j) {
    float out[M][1];
    dots<M, 1>(k, x, ldx, w + j * ld, ld, out);
    for (int i = 0; i < M; ++i) put(y + i * ldy + j, scale ? scale[j] * out[i][0] : out[i][0], beta);
  }
}

template <class W>
void gemv_any(int m, int64_t n, int64_t k, const float* x, int64_t ldx, const W* w, int64_t ld, const float* scale,
              float beta, float* y, int64_t ldy) {
  switch (m) {
    case 1: return gemv_m<1>(n, k, x, ldx, w, ld, scale, beta, y, ldy);
    case 2: return gemv_m<2>(n, k, x, ldx, w, ld, scale, beta, y, ldy);
    case 3: return gemv_m<3>(n, k, x, ldx, w, ld, scale, beta, y, ldy);
    default: return gemv_m<4>(n, k, x, ldx, w, ld, scale, beta, y, ldy);
  }
}

void gemv_bf16_256(int m, int64_t n, int64_t k, const float* x, int64_t ldx, const uint16_t*, const uint16_t* w,
                   int64_t ld, float beta, float* y, int64_t ldy) {
  gemv_any(m, n, k, x, ldx, w, ld, nullptr, beta, y, ldy);
}

void gemv_int8_256(int m, int64_t n, int64_t k, const float* x, int64_t ldx, const int8_t* w, int64_t ld,
                   const float* scale, float beta, float* y, int64_t ldy) {
  gemv_any(m, n, k, x, ldx, w, ld, scale, beta, y, ldy);
}

void widen_bf16_256(const uint16_t* w, int64_t k, float* out) {
  int64_t p = 0;
  for (; p + 8 <= k; p += 8) _mm256_storeu_ps(out + p, widen8(w + p));
  if (p < k) _mm256_maskstore_ps(out + p, mask8(k - p), widen8(w + p));  // padding is readable
}

void widen_int8_256(const int8_t* w, int64_t k, float s, float* out) {
  const __m256 sv = _mm256_set1_ps(s);
  int64_t p = 0;
  for (; p + 8 <= k; p += 8) _mm256_storeu_ps(out + p, _mm256_mul_ps(widen8(w + p), sv));
  if (p < k) _mm256_maskstore_ps(out + p, mask8(k - p), _mm256_mul_ps(widen8(w + p), sv));
}

}  // namespace
}  // namespace pup::kernels::detail

#pragma GCC pop_options

namespace pup::kernels::detail {

const LowpKernels& lowp_avx2() {
  static const LowpKernels t{"avx2", &gemv_bf16_256, &gemv_int8_256, nullptr, &widen_bf16_256, &widen_int8_256,
                             nullptr, nullptr};
  return t;
}

}  // namespace pup::kernels::detail
