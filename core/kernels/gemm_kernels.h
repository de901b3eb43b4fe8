#pragma once
// Internal to core/kernels: the per-ISA building blocks of the float GEMM. The driver in gemm.cpp
// (blocking, packing order, OpenMP) is ISA-neutral and calls these through one table per ISA, so
// only these small leaf functions are compiled for AVX-512 / AVX2 and no OpenMP region ever lives in
// target-specific code.
#include <cstdint>

namespace pup::kernels::detail {

struct SgemmKernels {
  const char* name;
  int mr, nr;            // register tile of the microkernel
  int64_t mc, kc, nc;    // cache blocks: A block mc x kc (L2), B panel kc x nr (L1), B block kc x nc
  int64_t strip_n;       // column strip of small_n (multiple of the vector width)

  // C[mr x nr] = alpha * (A panel x B panel) + beta * C over kc steps. Panels come from pack_a /
  // pack_b; mr <= MR, nr <= NR select the valid corner of the tile. beta == 0: C is not read.
  void (*ukr)(int64_t kc, const float* pa, const float* pb, float alpha, float beta, float* c,
              int64_t ldc, int mr, int nr);
  // One MR-row panel of op(A): a points at op(A)(i0, p0); rows >= h are zero. dst[p * MR + r].
  void (*pack_a)(bool ta, const float* a, int64_t lda, int h, int64_t kc, float* dst);
  // One NR-column panel of op(B): b points at op(B)(p0, j0); columns >= w are zero. dst[p * NR + j].
  void (*pack_b)(bool tb, const float* b, int64_t ldb, int64_t kc, int w, float* dst);
  // Small M (1..4): C(i, j) = alpha * dot(a_i, b_j) + beta * C(i, j), rows a_i = a + i * lda and
  // b_j = b + j * ldb both contiguous over k; C(i, j) lives at c[i * rs + j * cs].
  void (*small_t)(int m, int64_t n, int64_t k, float alpha, const float* a, int64_t lda,
                  const float* b, int64_t ldb, float beta, float* c, int64_t rs, int64_t cs);
  // Small M (1..4), B row-major [k, n] with n <= strip_n: C = alpha * A B + beta * C.
  void (*small_n)(int m, int64_t n, int64_t k, float alpha, const float* a, int64_t lda,
                  const float* b, int64_t ldb, float beta, float* c, int64_t ldc);
};

const SgemmKernels& sgemm_scalar();
const SgemmKernels& sgemm_avx2();    // call only when the CPU has AVX2 and FMA
const SgemmKernels& sgemm_avx512();  // call only when the CPU has AVX-512F

}  // namespace pup::kernels::detail
