// AVX-512 instantiation of the float GEMM leaf kernels. Compiled with a target pragma instead of
// -march flags so the rest of the build stays baseline x86-64; gemm.cpp calls in here only after
// CPUID reported AVX-512F.
#include <immintrin.h>

#include <algorithm>
#include <cstdint>

#include "core/kernels/gemm_kernels.h"

#pragma GCC push_options
#pragma GCC target("avx512f,avx2,fma")

namespace pup::kernels::detail {
namespace {

struct V512 {
  using R = __m512;
  static constexpr int kRegs = 32;
  static constexpr int W = 16;
  static R zero() { return _mm512_setzero_ps(); }
  static R set1(float x) { return _mm512_set1_ps(x); }
  static R loadu(const float* p) { return _mm512_loadu_ps(p); }
  static void storeu(float* p, R v) { _mm512_storeu_ps(p, v); }
  static __mmask16 mask(int cnt) { return __mmask16((1u << cnt) - 1u); }
  static R load_n(const float* p, int cnt) { return _mm512_maskz_loadu_ps(mask(cnt), p); }
  static void store_n(float* p, R v, int cnt) { _mm512_mask_storeu_ps(p, mask(cnt), v); }
  static R fmadd(R a, R b, R c) { return _mm512_fmadd_ps(a, b, c); }
  static R add(R a, R b) { return _mm512_add_ps(a, b); }
  static R mul(R a, R b) { return _mm512_mul_ps(a, b); }
  // By hand, with masked forms only: GCC 12 expands _mm512_reduce_add_ps, the casts and the
  // unmasked shuffles with an "undefined" operand that trips -Wuninitialized.
  static float hsum(R v) {
    v = _mm512_add_ps(v, _mm512_maskz_shuffle_f32x4(0xFFFF, v, v, _MM_SHUFFLE(1, 0, 3, 2)));
    v = _mm512_add_ps(v, _mm512_maskz_shuffle_f32x4(0xFFFF, v, v, _MM_SHUFFLE(2, 3, 0, 1)));
    __m128 q = _mm512_mask_extractf32x4_ps(_mm_setzero_ps(), 0xF, v, 0);
    q = _mm_add_ps(q, _mm_movehl_ps(q, q));
    q = _mm_add_ss(q, _mm_movehdup_ps(q));
    return _mm_cvtss_f32(q);
  }
};

}  // namespace
}  // namespace pup::kernels::detail

#include "core/kernels/gemm_tiles.h"

namespace pup::kernels::detail {
namespace {

// 14 x 32: 28 accumulators + 2 B vectors + 1 broadcast of the 32 zmm registers.
constexpr int kMR = 14, kNV = 2, kNR = kNV * V512::W;

constexpr int kPrefetchLines = 6;

// In-register 16 x 16 transpose: r[i] holds row i on entry, column i on exit.
inline void transpose16(__m512 r[16]) {
  constexpr __mmask16 all = 0xFFFF;
  __m512 t[16], u[16];
  for (int i = 0; i < 16; i += 2) {
    t[i] = _mm512_maskz_unpacklo_ps(all, r[i], r[i + 1]);
    t[i + 1] = _mm512_maskz_unpackhi_ps(all, r[i], r[i + 1]);
  }
  // u[4g + c], 128-bit lane L: rows 4g..4g+3 of column 4L + c.
  for (int g = 0; g < 4; ++g) {
    __m512 lo0 = t[4 * g], hi0 = t[4 * g + 1], lo1 = t[4 * g + 2], hi1 = t[4 * g + 3];
    u[4 * g + 0] = _mm512_maskz_shuffle_ps(all, lo0, lo1, 0x44);
    u[4 * g + 1] = _mm512_maskz_shuffle_ps(all, lo0, lo1, 0xEE);
    u[4 * g + 2] = _mm512_maskz_shuffle_ps(all, hi0, hi1, 0x44);
    u[4 * g + 3] = _mm512_maskz_shuffle_ps(all, hi0, hi1, 0xEE);
  }
  // Gather lane L of the four row groups into column 4L + c.
  for (int c = 0; c < 4; ++c) {
    __m512 va = _mm512_maskz_shuffle_f32x4(all, u[c], u[4 + c], 0x88);
    __m512 vb = _mm512_maskz_shuffle_f32x4(all, u[c], u[4 + c], 0xDD);
    __m512 wa = _mm512_maskz_shuffle_f32x4(all, u[8 + c], u[12 + c], 0x88);
    __m512 wb = _mm512_maskz_shuffle_f32x4(all, u[8 + c], u[12 + c], 0xDD);
    r[c] = _mm512_maskz_shuffle_f32x4(all, va, wa, 0x88);
    r[8 + c] = _mm512_maskz_shuffle_f32x4(all, va, wa, 0xDD);
    r[4 + c] = _mm512_maskz_shuffle_f32x4(all, vb, wb, 0x88);
    r[12 + c] = _mm512_maskz_shuffle_f32x4(all, vb, wb, 0xDD);
  }
}

// Loads rows [0, h) of a 16 x cnt block at src (row stride ld); missing rows and columns are zero.
// Each row is also prefetched a few lines ahead: the hardware prefetcher does not follow 16-32
// rows that are a large power of two apart.
inline void load_block(const float* src, int64_t ld, int h, int cnt, __m512 r[16]) {
  const __mmask16 m = V512::mask(cnt);
  for (int i = 0; i < 16; ++i) {
    if (i < h) {
      _mm_prefetch(reinterpret_cast<const char*>(src + i * ld + 16 * kPrefetchLines), _MM_HINT_T0);
      r[i] = _mm512_maskz_loadu_ps(m, src + i * ld);
    } else {
      r[i] = _mm512_setzero_ps();
    }
  }
}

// The generic packers read op(A) / op(B) across rows one element at a time, and rows a power-of-two
// stride apart all land in the same L1 set, so they thrash. These read whole 64-byte row segments
// and transpose 16 x 16 blocks in registers instead; the other layouts are plain copies.
void pack_a_512(bool ta, const float* a, int64_t lda, int h, int64_t kc, float* dst) {
  if (ta) return pack_a<kMR>(ta, a, lda, h, kc, dst);
  constexpr __mmask16 row = (1u << kMR) - 1u;
  for (int64_t p0 = 0; p0 < kc; p0 += 16) {
    const int cnt = int(std::min<int64_t>(16, kc - p0));
    __m512 r[16];
    load_block(a + p0, lda, h, cnt, r);
    transpose16(r);
    for (int q = 0; q < cnt; ++q) _mm512_mask_storeu_ps(dst + (p0 + q) * kMR, row, r[q]);
  }
}

void pack_b_512(bool tb, const float* b, int64_t ldb, int64_t kc, int w, float* dst) {
  if (!tb) return pack_b<kNR>(tb, b, ldb, kc, w, dst);
  for (int64_t p0 = 0; p0 < kc; p0 += 16) {
    const int cnt = int(std::min<int64_t>(16, kc - p0));
    for (int j0 = 0; j0 < kNR; j0 += 16) {
      __m512 r[16];
      load_block(b + j0 * ldb + p0, ldb, std::max(0, std::min(16, w - j0)), cnt, r);
      transpose16(r);
      for (int q = 0; q < cnt; ++q) _mm512_storeu_ps(dst + (p0 + q) * kNR + j0, r[q]);
    }
  }
}

}  // namespace
}  // namespace pup::kernels::detail

#pragma GCC pop_options

namespace pup::kernels::detail {

const SgemmKernels& sgemm_avx512() {
  static const SgemmKernels k{"avx512", kMR, kNR, 14 * 18, 256, 4096, 2048,
                              &ukr<V512, kMR, kNV>, &pack_a_512, &pack_b_512,
                              &small_t<V512>, &small_n<V512, 2048>};
  return k;
}

}  // namespace pup::kernels::detail
