// AVX-512 leaves of the reduced-precision weight GEMM: bf16 widened by a 16-bit shift, int8 by
// sign extension, and (second table) bf16 dot products with dpbf16ps. Target pragmas keep the rest
// of the build baseline; gemm_lowp.cpp calls in only after CPUID reported the features.
// GCC 12 flags the "undefined" operands inside its own AVX-512 intrinsics; nothing here is uninitialised.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <immintrin.h>

#include <algorithm>
#include <cstdint>

#include "core/kernels/gemm_lowp_kernels.h"

#pragma GCC push_options
#pragma GCC target("avx512f,avx512bw,avx512vl,avx512bf16,avx2,fma")

namespace pup::kernels::detail {
namespace {

// Rows are read 4 at a time: 4 weight streams keep enough loads in flight, and with M <= 4 x rows
// the 16 accumulators, 8 widened weight vectors and one x vector fit the 32 registers.
constexpr int kRows = 4;
// Software prefetch distance: the hardware prefetcher does not reliably follow several streams that
// lie a power of two apart (rows of 1024 or 4096 elements).
constexpr int kAheadBytes = 1024;

inline __mmask16 mask16(int64_t cnt) {
  return cnt >= 16 ? __mmask16(0xFFFF) : cnt <= 0 ? __mmask16(0) : __mmask16((1u << cnt) - 1u);
}

inline __m512 widen16(const uint16_t* p) {
  const __m256i h = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p));
  return _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(h), 16));
}

inline __m512 widen16(const int8_t* p) {
  const __m128i q = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
  return _mm512_cvtepi32_ps(_mm512_cvtepi8_epi32(q));
}

inline void prefetch(const void* p) { _mm_prefetch(static_cast<const char*>(p) + kAheadBytes, _MM_HINT_T0); }

inline void put(float* y, float v, float beta) { *y = beta == 0.f ? v : v + beta * *y; }

// acc[i][r] += x_i . w_r over k, 32 elements per step (two 16-lane halves in sequence); x tails
// are masked, weight tails are the zero padding.
template <int M, int R, class W>
void dots(int64_t k, const float* x, int64_t ldx, const W* w, int64_t ld, float out[M][R]) {
  __m512 acc[M][R];
  for (int i = 0; i < M; ++i)
    for (int r = 0; r < R; ++r) acc[i][r] = _mm512_setzero_ps();
  for (int64_t p = 0; p < k; p += 32) {
    __m512 w0[R], w1[R];
    for (int r = 0; r < R; ++r) {
      const W* wr = w + r * ld + p;
      prefetch(wr);
      w0[r] = widen16(wr);
      w1[r] = widen16(wr + 16);
    }
    const __mmask16 m0 = mask16(k - p), m1 = mask16(k - p - 16);
    for (int i = 0; i < M; ++i) {
      const __m512 x0 = _mm512_maskz_loadu_ps(m0, x + i * ldx + p);
      for (int r = 0; r < R; ++r) acc[i][r] = _mm512_fmadd_ps(x0, w0[r], acc[i][r]);
      const __m512 x1 = _mm512_maskz_loadu_ps(m1, x + i * ldx + p + 16);
      for (int r = 0; r < R; ++r) acc[i][r] = _mm512_fmadd_ps(x1, w1[r], acc[i][r]);
    }
  }
  for (int i = 0; i < M; ++i)
    for (int r = 0; r < R; ++r) out[i][r] = _mm512_reduce_add_ps(acc[i][r]);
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

// bf16 without shuffles: a 32-element weight chunk is one load, whose even elements are its
// 32-bit lanes shifted left by 16 and whose odd elements are the lanes with the low half cleared.
// x is staged to match: per 32-chunk its 16 even elements, then its 16 odd ones (zero past k).
void prep_x_evenodd(int m, int64_t k, const float* x, int64_t ldx, int64_t ld, uint16_t* out) {
  for (int i = 0; i < m; ++i) {
    float* d = reinterpret_cast<float*>(out + int64_t(i) * 2 * ld);  // ld floats fit in 2 * ld uint16
    const float* xi = x + i * ldx;
    for (int64_t c = 0; c < ld; c += 32)
      for (int t = 0; t < 16; ++t) {
        const int64_t e = c + 2 * t;
        d[c + t] = e < k ? xi[e] : 0.f;
        d[c + 16 + t] = e + 1 < k ? xi[e + 1] : 0.f;
      }
  }
}

template <int M, int R>
void dots_eo(int64_t k, const float* xs, int64_t ldxs, const uint16_t* w, int64_t ld, float out[M][R]) {
  const __m512i hi = _mm512_set1_epi32(int(0xFFFF0000u));
  __m512 acc[M][R];
  for (int i = 0; i < M; ++i)
    for (int r = 0; r < R; ++r) acc[i][r] = _mm512_setzero_ps();
  for (int64_t p = 0; p < k; p += 32) {  // weights and staged x are zero-padded to ld
    __m512 we[R], wo[R];
    for (int r = 0; r < R; ++r) {
      const uint16_t* wr = w + r * ld + p;
      prefetch(wr);
      const __m512i v = _mm512_loadu_si512(wr);
      we[r] = _mm512_castsi512_ps(_mm512_slli_epi32(v, 16));
      wo[r] = _mm512_castsi512_ps(_mm512_and_si512(v, hi));
    }
    for (int i = 0; i < M; ++i) {
      const __m512 xe = _mm512_loadu_ps(xs + i * ldxs + p), xo = _mm512_loadu_ps(xs + i * ldxs + p + 16);
      for (int r = 0; r < R; ++r) acc[i][r] = _mm512_fmadd_ps(xe, we[r], acc[i][r]);
      for (int r = 0; r < R; ++r) acc[i][r] = _mm512_fmadd_ps(xo, wo[r], acc[i][r]);
    }
  }
  for (int i = 0; i < M; ++i)
    for (int r = 0; r < R; ++r) out[i][r] = _mm512_reduce_add_ps(acc[i][r]);
}

template <int M>
void gemv_eo_m(int64_t n, int64_t k, const float* xs, int64_t ldxs, const uint16_t* w, int64_t ld, float beta,
               float* y, int64_t ldy) {
  constexpr int R = kRows;  // 8 rows for M = 1 measured no faster (more streams, same bandwidth)
  int64_t j = 0;
  for (; j + R <= n; j += R) {
    float out[M][R];
    dots_eo<M, R>(k, xs, ldxs, w + j * ld, ld, out);
    for (int i = 0; i < M; ++i)
      for (int r = 0; r < R; ++r) put(y + i * ldy + j + r, out[i][r], beta);
  }
  for (; j < n; ++j) {
    float out[M][1];
    dots_eo<M, 1>(k, xs, ldxs, w + j * ld, ld, out);
    for (int i = 0; i < M; ++i) put(y + i * ldy + j, out[i][0], beta);
  }
}

void gemv_bf16_512(int m, int64_t n, int64_t k, const float*, int64_t, const uint16_t* xs, const uint16_t* w,
                   int64_t ld, float beta, float* y, int64_t ldy) {
  const float* xf = reinterpret_cast<const float*>(xs);
  const int64_t ldxs = ld;  // floats per staged row (2 * ld uint16)
  switch (m) {
    case 1: return gemv_eo_m<1>(n, k, xf, ldxs, w, ld, beta, y, ldy);
    case 2: return gemv_eo_m<2>(n, k, xf, ldxs, w, ld, beta, y, ldy);
    case 3: return gemv_eo_m<3>(n, k, xf, ldxs, w, ld, beta, y, ldy);
    default: return gemv_eo_m<4>(n, k, xf, ldxs, w, ld, beta, y, ldy);
  }
}

void gemv_int8_512(int m, int64_t n, int64_t k, const float* x, int64_t ldx, const int8_t* w, int64_t ld,
                   const float* scale, float beta, float* y, int64_t ldy) {
  gemv_any(m, n, k, x, ldx, w, ld, scale, beta, y, ldy);
}

void widen_bf16_512(const uint16_t* w, int64_t k, float* out) {
  int64_t p = 0;
  for (; p + 16 <= k; p += 16) _mm512_storeu_ps(out + p, widen16(w + p));
  if (p < k) _mm512_mask_storeu_ps(out + p, mask16(k - p), widen16(w + p));  // padding is readable
}

void widen_int8_512(const int8_t* w, int64_t k, float s, float* out) {
  const __m512 sv = _mm512_set1_ps(s);
  int64_t p = 0;
  for (; p + 16 <= k; p += 16) _mm512_storeu_ps(out + p, _mm512_mul_ps(widen16(w + p), sv));
  if (p < k) _mm512_mask_storeu_ps(out + p, mask16(k - p), _mm512_mul_ps(widen16(w + p), sv));
}

// ---- dpbf16ps ---------------------------------------------------------------------------------

inline uint16_t to_bf16(float v) {
  uint32_t u;
  __builtin_memcpy(&u, &v, 4);
  if ((u & 0x7FFFFFFFu) > 0x7F800000u) return uint16_t((u >> 16) | 0x0040u);
  u += 0x7FFFu + ((u >> 16) & 1u);
  return uint16_t(u >> 16);
}

// x = hi + lo with both parts bf16: the products against bf16 weights are exact in f32, so the
// pair carries ~16 bits of x where a single bf16 copy would carry 8.
void prep_x_bf16(int m, int64_t k, const float* x, int64_t ldx, int64_t ld, uint16_t* out) {
  for (int i = 0; i < m; ++i) {
    uint16_t* hi = out + int64_t(i) * 2 * ld;
    uint16_t* lo = hi + ld;
    for (int64_t p = 0; p < k; ++p) {
      const float v = x[i * ldx + p];
      hi[p] = to_bf16(v);
      lo[p] = to_bf16(v - bf16_bits_to_f32(hi[p]));
    }
    std::fill(hi + k, hi + ld, uint16_t(0));
    std::fill(lo + k, lo + ld, uint16_t(0));
  }
}

inline __m512bh load_bh(const uint16_t* p) { return (__m512bh)_mm512_loadu_si512(p); }

// Round: x rounded to bf16 once, one dpbf16ps per weight vector (the lo half of the staging is unused).
void prep_x_bf16_round(int m, int64_t k, const float* x, int64_t ldx, int64_t ld, uint16_t* out) {
  for (int i = 0; i < m; ++i) {
    uint16_t* hi = out + int64_t(i) * 2 * ld;
    for (int64_t p = 0; p < k; ++p) hi[p] = to_bf16(x[i * ldx + p]);
    std::fill(hi + k, hi + ld, uint16_t(0));
  }
}

// One weight row at a time, one sequential stream, no software prefetch: measured against 4
// interleaved rows with a 1 KB prefetch (the widening paths' scheme) at 1 thread, median CPU time
// of 5 runs on the loaded machine: 1x4096x1024 0.27-0.31 vs 0.46-0.52 ms, 1x1024x4096 0.31 vs
// 0.38 ms. The hardware prefetcher follows one stream per row better than four 2-8 KB apart.
template <int M, bool Split>
void dots_bh1(int64_t k, const uint16_t* xs, int64_t ld, const uint16_t* w, float out[M]) {
  __m512 a0[M], a1[M];
  for (int i = 0; i < M; ++i) a0[i] = a1[i] = _mm512_setzero_ps();
  for (int64_t p = 0; p < k; p += 64) {  // both operands are zero-padded to ld >= round_up(k, 64)
    const __m512bh w0 = load_bh(w + p), w1 = load_bh(w + p + 32);
    for (int i = 0; i < M; ++i) {
      const uint16_t* xi = xs + i * 2 * ld + p;
      a0[i] = _mm512_dpbf16_ps(a0[i], load_bh(xi), w0);
      a1[i] = _mm512_dpbf16_ps(a1[i], load_bh(xi + 32), w1);
      if constexpr (Split) {
        a0[i] = _mm512_dpbf16_ps(a0[i], load_bh(xi + ld), w0);
        a1[i] = _mm512_dpbf16_ps(a1[i], load_bh(xi + ld + 32), w1);
      }
    }
  }
  for (int i = 0; i < M; ++i) out[i] = _mm512_reduce_add_ps(_mm512_add_ps(a0[i], a1[i]));
}

template <int M, bool Split>
void gemv_bh_m(int64_t n, int64_t k, const uint16_t* xs, const uint16_t* w, int64_t ld, float beta, float* y,
               int64_t ldy) {
  for (int64_t j = 0; j < n; ++j) {
    float out[M];
    dots_bh1<M, Split>(k, xs, ld, w + j * ld, out);
    for (int i = 0; i < M; ++i) put(y + i * ldy + j, out[i], beta);
  }
}

template <bool Split>
void gemv_bf16_dp(int m, int64_t n, int64_t k, const float*, int64_t, const uint16_t* xs, const uint16_t* w,
                  int64_t ld, float beta, float* y, int64_t ldy) {
  switch (m) {
    case 1: return gemv_bh_m<1, Split>(n, k, xs, w, ld, beta, y, ldy);
    case 2: return gemv_bh_m<2, Split>(n, k, xs, w, ld, beta, y, ldy);
    case 3: return gemv_bh_m<3, Split>(n, k, xs, w, ld, beta, y, ldy);
    default: return gemv_bh_m<4, Split>(n, k, xs, w, ld, beta, y, ldy);
  }
}

}  // namespace
}  // namespace pup::kernels::detail

#pragma GCC pop_options

namespace pup::kernels::detail {

const LowpKernels& lowp_avx512() {
  static const LowpKernels t{"avx512", &gemv_bf16_512, &gemv_int8_512, &prep_x_evenodd, &widen_bf16_512,
                             &widen_int8_512, nullptr, nullptr};
  return t;
}

const LowpKernels& lowp_avx512_bf16(bool split) {
  static const LowpKernels s{"avx512bf16", &gemv_bf16_dp<true>, &gemv_int8_512, &prep_x_bf16, &widen_bf16_512,
                             &widen_int8_512, &gemm_bf16_dp, &prep_x_pairs_dp};
  static const LowpKernels r{"avx512bf16", &gemv_bf16_dp<false>, &gemv_int8_512, &prep_x_bf16_round,
                             &widen_bf16_512, &widen_int8_512, &gemm_bf16_dp, &prep_x_pairs_dp};
  return split ? s : r;
}

}  // namespace pup::kernels::detail
