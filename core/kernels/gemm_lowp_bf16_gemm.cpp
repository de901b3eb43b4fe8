// The dpbf16ps GEMM for m > 4 (prefill, encoders): y = x W^T with W already bf16 and x converted
// once per call to bf16 (or to a bf16 hi + lo pair). vdpbf16ps multiplies 16 lane pairs, so the
// weight panel is repacked "VNNI style": for each pair of k values, 16 output columns with their two
// weights side by side, and a 32-bit broadcast of x's pair meets them. Per instruction that is 32
// multiply-adds against 16 for an f32 FMA, hence the 2x ceiling over the f32 GEMM (no AMX here).
// Accumulation is f32 in a fixed order (k blocks of kBf16Kc, pairs in order inside), so the result
// depends neither on the thread count nor on how the driver splits m and n.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <immintrin.h>

#include <algorithm>
#include <cstdint>
#include <cstring>

#include "core/kernels/gemm_lowp_kernels.h"

#pragma GCC push_options
#pragma GCC target("avx512f,avx512bw,avx512vl,avx512dq,avx512bf16,avx2,fma")

namespace pup::kernels::detail {
namespace {

// 6 x 64 outputs: 24 accumulators + 4 weight vectors + 2 broadcasts of the 32 registers; 24
// independent chains cover the dpbf16ps latency at 2 per cycle.
constexpr int kMr = 6;
constexpr int kNr = 64;
constexpr int kNv = kNr / 16;

inline __mmask16 mask16(int64_t cnt) {
  return cnt >= 16 ? __mmask16(0xFFFF) : cnt <= 0 ? __mmask16(0) : __mmask16((1u << cnt) - 1u);
}

// 16 rows of 16 uint32 -> 16 columns (column q = pair q of the 16 rows), in place.
inline void transpose16(__m512i r[16]) {
  __m512i t[16], u[16];
  for (int i = 0; i < 8; ++i) {
    t[2 * i] = _mm512_unpacklo_epi32(r[2 * i], r[2 * i + 1]);
    t[2 * i + 1] = _mm512_unpackhi_epi32(r[2 * i], r[2 * i + 1]);
  }
  for (int g = 0; g < 4; ++g) {
    u[4 * g] = _mm512_unpacklo_epi64(t[4 * g], t[4 * g + 2]);
    u[4 * g + 1] = _mm512_unpackhi_epi64(t[4 * g], t[4 * g + 2]);
    u[4 * g + 2] = _mm512_unpacklo_epi64(t[4 * g + 1], t[4 * g + 3]);
    u[4 * g + 3] = _mm512_unpackhi_epi64(t[4 * g + 1], t[4 * g + 3]);
  }
  // u[4g + c], 128-bit lane L: rows 4g..4g+3 of column 4L + c; a 4 x 4 transpose of lanes remains.
  for (int c = 0; c < 4; ++c) {
    const __m512i v0 = _mm512_shuffle_i32x4(u[c], u[4 + c], 0x88), v1 = _mm512_shuffle_i32x4(u[c], u[4 + c], 0xDD);
    const __m512i v2 = _mm512_shuffle_i32x4(u[8 + c], u[12 + c], 0x88),
                  v3 = _mm512_shuffle_i32x4(u[8 + c], u[12 + c], 0xDD);
    r[c] = _mm512_shuffle_i32x4(v0, v2, 0x88);
    r[8 + c] = _mm512_shuffle_i32x4(v0, v2, 0xDD);
    r[4 + c] = _mm512_shuffle_i32x4(v1, v3, 0x88);
    r[12 + c] = _mm512_shuffle_i32x4(v1, v3, 0xDD);
  }
}

// Weight rows [0, n) (n <= kBf16Nc), pairs [p0, p0 + np) (np a multiple of 16, inside the rows'
// zero padding) -> out[strip][pair][64 columns] as uint32; columns past n are zero.
void pack_w(const uint16_t* w, int64_t ld, int64_t n, int64_t p0, int64_t np, uint32_t* out) {
  const int64_t strips = (n + kNr - 1) / kNr;
  for (int64_t s = 0; s < strips; ++s) {
    uint32_t* dst = out + s * np * kNr;
    for (int g = 0; g < kNv; ++g) {
      const int64_t c0 = s * kNr + g * 16;
      for (int64_t q = 0; q < np; q += 16) {
        __m512i r[16];
        for (int i = 0; i < 16; ++i)
          r[i] = c0 + i < n ? _mm512_load_si512(reinterpret_cast<const uint32_t*>(w + (c0 + i) * ld) + p0 + q)
                            : _mm512_setzero_si512();
        transpose16(r);
        for (int t = 0; t < 16; ++t) _mm512_store_si512(dst + (q + t) * kNr + g * 16, r[t]);
      }
    }
  }
}

// acc[i][v] over np pairs: a[i] points at row i's pairs (hi), al[i] at its residual when Split.
template <bool Split>
inline void micro(int64_t np, const uint32_t* const a[kMr], const uint32_t* const al[kMr], const uint32_t* b,
                  __m512 acc[kMr][kNv]) {
  for (int i = 0; i < kMr; ++i)
    for (int v = 0; v < kNv; ++v) acc[i][v] = _mm512_setzero_ps();
  for (int64_t p = 0; p < np; ++p) {
    __m512bh bv[kNv];
    for (int v = 0; v < kNv; ++v) bv[v] = (__m512bh)_mm512_load_si512(b + p * kNr + v * 16);
    for (int i = 0; i < kMr; ++i) {
      const __m512bh xa = (__m512bh)_mm512_set1_epi32(int(a[i][p]));
      for (int v = 0; v < kNv; ++v) acc[i][v] = _mm512_dpbf16_ps(acc[i][v], xa, bv[v]);
      if constexpr (Split) {
        const __m512bh xl = (__m512bh)_mm512_set1_epi32(int(al[i][p]));
        for (int v = 0; v < kNv; ++v) acc[i][v] = _mm512_dpbf16_ps(acc[i][v], xl, bv[v]);
      }
    }
  }
}

// first: this is k block 0, so y gets beta (0: not read); later blocks add to y.
inline void store_tile(__m512 acc[kMr][kNv], int mr, int64_t nr, bool first, float beta, float* y, int64_t ldy) {
  const __m512 bv = _mm512_set1_ps(first ? beta : 1.f);
  const bool read = !first || beta != 0.f;
  for (int i = 0; i < mr; ++i)
    for (int v = 0; v < kNv; ++v) {
      const __mmask16 mk = mask16(nr - 16 * v);
      if (!mk) break;
      float* yp = y + i * ldy + 16 * v;
      __m512 r = acc[i][v];
      if (read) r = _mm512_fmadd_ps(bv, _mm512_maskz_loadu_ps(mk, yp), r);
      _mm512_mask_storeu_ps(yp, mk, r);
    }
}

template <bool Split>
void gemm_impl(int64_t m, int64_t n, int64_t k, const uint16_t* xs, int64_t ldxs, const uint16_t* w, int64_t ld,
               float beta, float* y, int64_t ldy, uint16_t* bpack) {
  uint32_t* bp = reinterpret_cast<uint32_t*>(bpack);
  const int64_t ldp = ld / 2;  // pairs per x / weight row
  for (int64_t k0 = 0; k0 < k; k0 += kBf16Kc) {
    // Pairs up to a multiple of 16 past the block's k values: still inside the zero padding, as ld
    // is a multiple of 64 and k0 one of kBf16Kc.
    const int64_t kc = std::min(kBf16Kc, k - k0), np = ((kc + 31) / 32) * 16, p0 = k0 / 2;
    pack_w(w, ld, n, p0, np, bp);
    const bool first = k0 == 0;
    for (int64_t j0 = 0; j0 < n; j0 += kNr) {
      const uint32_t* b = bp + (j0 / kNr) * np * kNr;
      for (int64_t i0 = 0; i0 < m; i0 += kMr) {
        const int mr = int(std::min<int64_t>(kMr, m - i0));
        const uint32_t* a[kMr];
        const uint32_t* al[kMr];
        for (int i = 0; i < kMr; ++i) {  // rows past m repeat the last one and are not stored
          const uint32_t* row = reinterpret_cast<const uint32_t*>(xs + (i0 + std::min(i, mr - 1)) * ldxs);
          a[i] = row + p0;
          al[i] = row + ldp + p0;
        }
        __m512 acc[kMr][kNv];
        micro<Split>(np, a, al, b, acc);
        store_tile(acc, mr, std::min<int64_t>(kNr, n - j0), first, beta, y + i0 * ldy + j0, ldy);
      }
    }
  }
}

}  // namespace

void gemm_bf16_dp(int64_t m, int64_t n, int64_t k, const uint16_t* xs, int64_t ldxs, bool split, const uint16_t* w,
                  int64_t ld, float beta, float* y, int64_t ldy, uint16_t* bpack) {
  if (split) gemm_impl<true>(m, n, k, xs, ldxs, w, ld, beta, y, ldy, bpack);
  else gemm_impl<false>(m, n, k, xs, ldxs, w, ld, beta, y, ldy, bpack);
}

// vcvtneps2bf16 rounds to nearest even like f32_to_bf16, but treats denormal inputs as zero; x's
// denormals are far below what a bf16 product can resolve anyway.
void prep_x_pairs_dp(int64_t m, int64_t k, const float* x, int64_t ldx, int64_t ld, bool split, uint16_t* out) {
  const int64_t ldxs = (split ? 2 : 1) * ld;
  for (int64_t i = 0; i < m; ++i) {
    const float* xi = x + i * ldx;
    uint16_t* hi = out + i * ldxs;
    uint16_t* lo = hi + ld;
    for (int64_t p = 0; p < ld; p += 16) {
      const __mmask16 mk = mask16(k - p);
      const __m512 v = _mm512_maskz_loadu_ps(mk, xi + p);
      const __m256bh h = _mm512_cvtneps_pbh(v);
      _mm256_store_si256(reinterpret_cast<__m256i*>(hi + p), (__m256i)h);
      if (split) {
        const __m512 hv = _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32((__m256i)h), 16));
        _mm256_store_si256(reinterpret_cast<__m256i*>(lo + p), (__m256i)_mm512_cvtneps_pbh(_mm512_sub_ps(v, hv)));
      }
    }
  }
}

}  // namespace pup::kernels::detail

#pragma GCC pop_options
