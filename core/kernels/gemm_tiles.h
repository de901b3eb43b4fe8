#pragma once
// The float GEMM leaf kernels, written once against a tiny vector interface V and instantiated by
// each ISA translation unit (gemm_avx512.cpp, gemm_avx2.cpp, gemm_scalar.cpp).
//
// Include it only after every standard header and inside the unit's `#pragma GCC target` region:
// everything here has internal linkage, so the AVX-512 instantiation of a template can never be
// merged with (and picked at link time instead of) the AVX2 or scalar one.
//
// V provides: R (register), W (lanes), zero(), set1(x), loadu(p), storeu(p, v), load_n(p, cnt)
// (first cnt lanes, the rest zero, never touching memory past them), store_n(p, v, cnt),
// fmadd(a, b, c) = a * b + c, mul(a, b), add(a, b), hsum(v) (horizontal sum in a fixed order),
// and kRegs (vector registers the ISA has).
#include <algorithm>
#include <cstdint>

#include "core/kernels/gemm_kernels.h"

#define PUP_UNROLL _Pragma("GCC unroll 64")


namespace pup::kernels::detail {
namespace {

// MR x (NV * W) register tile. Every loop over the tile is fully unrolled so the accumulators stay
// in registers; the k loop broadcasts one A value per row against NV B vectors.
template <class V, int MR, int NV>
void ukr(int64_t kc, const float* __restrict pa, const float* __restrict pb, float alpha, float beta,
         float* __restrict c, int64_t ldc, int mr, int nr) {
  using R = typename V::R;
  constexpr int W = V::W, NR = NV * W;
  R acc[MR][NV];
  PUP_UNROLL for (int r = 0; r < MR; ++r) PUP_UNROLL for (int v = 0; v < NV; ++v) acc[r][v] = V::zero();
  for (int64_t p = 0; p < kc; ++p) {
    R bv[NV];
    PUP_UNROLL for (int v = 0; v < NV; ++v) bv[v] = V::loadu(pb + v * W);
    PUP_UNROLL for (int r = 0; r < MR; ++r) {
      R av = V::set1(pa[r]);
      PUP_UNROLL for (int v = 0; v < NV; ++v) acc[r][v] = V::fmadd(av, bv[v], acc[r][v]);
    }
    pa += MR;
    pb += NR;
  }
  const R va = V::set1(alpha), vb = V::set1(beta);
  if (mr == MR && nr == NR) {
    PUP_UNROLL for (int r = 0; r < MR; ++r) PUP_UNROLL for (int v = 0; v < NV; ++v) {
      float* cp = c + r * ldc + v * W;
      R o = V::mul(va, acc[r][v]);
      if (beta != 0.f) o = V::fmadd(vb, V::loadu(cp), o);
      V::storeu(cp, o);
    }
    return;
  }
  // Edge tile: the same arithmetic, masked to the valid corner.
  PUP_UNROLL for (int r = 0; r < MR; ++r) {
    if (r >= mr) break;
    PUP_UNROLL for (int v = 0; v < NV; ++v) {
      int cnt = std::min(nr - v * W, W);
      if (cnt <= 0) break;
      float* cp = c + r * ldc + v * W;
      R o = V::mul(va, acc[r][v]);
      if (beta != 0.f) o = V::fmadd(vb, V::load_n(cp, cnt), o);
      V::store_n(cp, o, cnt);
    }
  }
}

// Row-panel of op(A): dst[p * MR + r] = op(A)(r, p), zero for r >= h.
template <int MR>
void pack_a(bool ta, const float* __restrict a, int64_t lda, int h, int64_t kc, float* __restrict dst) {
  if (ta) {
    for (int64_t p = 0; p < kc; ++p, dst += MR) {
      const float* s = a + p * lda;
      for (int r = 0; r < h; ++r) dst[r] = s[r];
      for (int r = h; r < MR; ++r) dst[r] = 0.f;
    }
    return;
  }
  if (h == MR) {
    for (int64_t p = 0; p < kc; ++p, dst += MR)
      PUP_UNROLL for (int r = 0; r < MR; ++r) dst[r] = a[r * lda + p];
    return;
  }
  for (int64_t p = 0; p < kc; ++p, dst += MR) {
    for (int r = 0; r < h; ++r) dst[r] = a[r * lda + p];
    for (int r = h; r < MR; ++r) dst[r] = 0.f;
  }
}

// Column-panel of op(B): dst[p * NR + j] = op(B)(p, j), zero for j >= w.
template <int NR>
void pack_b(bool tb, const float* __restrict b, int64_t ldb, int64_t kc, int w, float* __restrict dst) {
  if (!tb) {
    for (int64_t p = 0; p < kc; ++p, dst += NR) {
      const float* s = b + p * ldb;
      for (int j = 0; j < w; ++j) dst[j] = s[j];
      for (int j = w; j < NR; ++j) dst[j] = 0.f;
    }
    return;
  }
  if (w == NR) {
    for (int64_t p = 0; p < kc; ++p, dst += NR)
      PUP_UNROLL for (int j = 0; j < NR; ++j) dst[j] = b[j * ldb + p];
    return;
  }
  for (int64_t p = 0; p < kc; ++p, dst += NR) {
    for (int j = 0; j < w; ++j) dst[j] = b[j * ldb + p];
    for (int j = w; j < NR; ++j) dst[j] = 0.f;
  }
}

// Accumulators per row of A in dot_rows: enough to hide the FMA latency, few enough (with the A
// rows) to fit the register file.
constexpr int dot_unroll(int regs, int m) {
  const int u = regs / 2 / m;
  return u >= 8 ? 8 : u >= 4 ? 4 : u >= 2 ? 2 : 1;
}

// dot(a_i, b) for the M rows of a against one row of b. The row of b is read once, front to back,
// so all of B streams as one sequential run (the fastest way through DRAM here); the M rows of a
// stay in cache. Lane and accumulator order are fixed by k alone.
template <class V, int M>
inline void dot_rows(int64_t k, const float* __restrict a, int64_t lda, const float* __restrict b,
                     float* out) {
  using R = typename V::R;
  constexpr int W = V::W, U = dot_unroll(V::kRegs, M);
  R acc[M][U];
  PUP_UNROLL for (int i = 0; i < M; ++i) PUP_UNROLL for (int u = 0; u < U; ++u) acc[i][u] = V::zero();
  int64_t p = 0;
  for (; p + W * U <= k; p += W * U) {
    PUP_UNROLL for (int u = 0; u < U; ++u) {
      const R bv = V::loadu(b + p + u * W);
      PUP_UNROLL for (int i = 0; i < M; ++i) acc[i][u] = V::fmadd(V::loadu(a + i * lda + p + u * W), bv, acc[i][u]);
    }
  }
  PUP_UNROLL for (int u = 0; u < U; ++u) {  // the remaining whole vectors (fewer than U)
    if (p + W > k) break;
    const R bv = V::loadu(b + p);
    PUP_UNROLL for (int i = 0; i < M; ++i) acc[i][u] = V::fmadd(V::loadu(a + i * lda + p), bv, acc[i][u]);
    p += W;
  }
  if (p < k) {
    const int cnt = int(k - p);
    const R bv = V::load_n(b + p, cnt);
    PUP_UNROLL for (int i = 0; i < M; ++i) acc[i][0] = V::fmadd(V::load_n(a + i * lda + p, cnt), bv, acc[i][0]);
  }
  PUP_UNROLL for (int i = 0; i < M; ++i) {
    R s = acc[i][0];
    PUP_UNROLL for (int u = 1; u < U; ++u) s = V::add(s, acc[i][u]);
    out[i] = V::hsum(s);
  }
}

inline void put(float* cp, float alpha, float s, float beta) {
  float o = alpha * s;
  *cp = beta == 0.f ? o : o + beta * *cp;
}

template <class V, int M>
void small_t_m(int64_t n, int64_t k, float alpha, const float* a, int64_t lda, const float* b,
               int64_t ldb, float beta, float* c, int64_t rs, int64_t cs) {
  float out[M];
  for (int64_t j = 0; j < n; ++j) {
    dot_rows<V, M>(k, a, lda, b + j * ldb, out);
    for (int i = 0; i < M; ++i) put(c + i * rs + j * cs, alpha, out[i], beta);
  }
}

template <class V>
void small_t(int m, int64_t n, int64_t k, float alpha, const float* a, int64_t lda, const float* b,
             int64_t ldb, float beta, float* c, int64_t rs, int64_t cs) {
  switch (m) {
    case 1: return small_t_m<V, 1>(n, k, alpha, a, lda, b, ldb, beta, c, rs, cs);
    case 2: return small_t_m<V, 2>(n, k, alpha, a, lda, b, ldb, beta, c, rs, cs);
    case 3: return small_t_m<V, 3>(n, k, alpha, a, lda, b, ldb, beta, c, rs, cs);
    default: return small_t_m<V, 4>(n, k, alpha, a, lda, b, ldb, beta, c, rs, cs);
  }
}

// Rows of B stream in order (one contiguous segment of the strip per k step) into accumulators that
// stay in L1; four k steps are fused per pass over the strip to cut accumulator traffic. The fused
// steps are still applied one after another, so the sum order is plain p = 0, 1, 2, ...
template <class V, int M, int STRIP>
void small_n_m(int64_t n, int64_t k, float alpha, const float* a, int64_t lda, const float* b,
               int64_t ldb, float beta, float* c, int64_t ldc) {
  using R = typename V::R;
  constexpr int W = V::W;
  static_assert(STRIP % W == 0);
  alignas(64) float acc[M][STRIP];
  const int64_t nfull = n / W * W;
  const int tail = int(n - nfull);
  for (int i = 0; i < M; ++i) std::fill(acc[i], acc[i] + nfull + (tail ? W : 0), 0.f);
  int64_t p = 0;
  for (; p + 4 <= k; p += 4) {
    const float* b0 = b + p * ldb;
    const float* b1 = b0 + ldb;
    const float* b2 = b1 + ldb;
    const float* b3 = b2 + ldb;
    R av[M][4];
    PUP_UNROLL for (int i = 0; i < M; ++i) PUP_UNROLL for (int t = 0; t < 4; ++t) av[i][t] =
        V::set1(a[i * lda + p + t]);
    auto step = [&](int64_t j, R x0, R x1, R x2, R x3) {
      PUP_UNROLL for (int i = 0; i < M; ++i) {
        R s = V::loadu(&acc[i][j]);
        s = V::fmadd(av[i][0], x0, s);
        s = V::fmadd(av[i][1], x1, s);
        s = V::fmadd(av[i][2], x2, s);
        s = V::fmadd(av[i][3], x3, s);
        V::storeu(&acc[i][j], s);
      }
    };
    for (int64_t j = 0; j < nfull; j += W)
      step(j, V::loadu(b0 + j), V::loadu(b1 + j), V::loadu(b2 + j), V::loadu(b3 + j));
    if (tail)
      step(nfull, V::load_n(b0 + nfull, tail), V::load_n(b1 + nfull, tail), V::load_n(b2 + nfull, tail),
           V::load_n(b3 + nfull, tail));
  }
  for (; p < k; ++p) {
    const float* b0 = b + p * ldb;
    R av[M];
    PUP_UNROLL for (int i = 0; i < M; ++i) av[i] = V::set1(a[i * lda + p]);
    for (int64_t j = 0; j < n; j += W) {
      int cnt = int(std::min<int64_t>(W, n - j));
      R x = cnt == W ? V::loadu(b0 + j) : V::load_n(b0 + j, cnt);
      PUP_UNROLL for (int i = 0; i < M; ++i) V::storeu(&acc[i][j], V::fmadd(av[i], x, V::loadu(&acc[i][j])));
    }
  }
  const R va = V::set1(alpha), vb = V::set1(beta);
  for (int i = 0; i < M; ++i) {
    float* ci = c + i * ldc;
    for (int64_t j = 0; j < n; j += W) {
      int cnt = int(std::min<int64_t>(W, n - j));
      R o = V::mul(va, V::loadu(&acc[i][j]));
      if (cnt == W) {
        if (beta != 0.f) o = V::fmadd(vb, V::loadu(ci + j), o);
        V::storeu(ci + j, o);
      } else {
        if (beta != 0.f) o = V::fmadd(vb, V::load_n(ci + j, cnt), o);
        V::store_n(ci + j, o, cnt);
      }
    }
  }
}

template <class V, int STRIP>
void small_n(int m, int64_t n, int64_t k, float alpha, const float* a, int64_t lda, const float* b,
             int64_t ldb, float beta, float* c, int64_t ldc) {
  switch (m) {
    case 1: return small_n_m<V, 1, STRIP>(n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    case 2: return small_n_m<V, 2, STRIP>(n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    case 3: return small_n_m<V, 3, STRIP>(n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    default: return small_n_m<V, 4, STRIP>(n, k, alpha, a, lda, b, ldb, beta, c, ldc);
  }
}

}  // namespace
}  // namespace pup::kernels::detail
