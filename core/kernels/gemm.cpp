#include "core/kernels/gemm.h"

#include <algorithm>
#include <vector>

namespace pup::kernels {

namespace {

// A portable blocked kernel: B^T and A^T are materialised into packed panels so the inner loop
// is a contiguous axpy the compiler vectorises. The register-tiled SIMD kernels of the kernels
// issue replace this behind the same interface.
template <class T>
void gemm_blocked(bool ta, bool tb, int64_t m, int64_t n, int64_t k, T alpha, const T* a, int64_t lda,
                  const T* b, int64_t ldb, T beta, T* c, int64_t ldc) {
  if (m == 0 || n == 0) return;
  // Scale C once, then accumulate alpha * A B.
  for (int64_t i = 0; i < m; ++i) {
    T* ci = c + i * ldc;
    if (beta == T(0)) std::fill(ci, ci + n, T(0));
    else if (beta != T(1)) for (int64_t j = 0; j < n; ++j) ci[j] *= beta;
  }
  if (k == 0) return;
  // Pack B as [k, n] row-major (contiguous rows).
  std::vector<T> bp;
  const T* bk = b;
  int64_t ldbk = ldb;
  if (tb) {
    bp.resize(size_t(k * n));
    for (int64_t j = 0; j < n; ++j)
      for (int64_t p = 0; p < k; ++p) bp[size_t(p * n + j)] = b[j * ldb + p];
    bk = bp.data();
    ldbk = n;
  }
  constexpr int64_t KB = 256, NB = 1024;
#pragma omp parallel for schedule(static) if (m * n * k > (1 << 18))
  for (int64_t i = 0; i < m; ++i) {
    T* ci = c + i * ldc;
    for (int64_t p0 = 0; p0 < k; p0 += KB) {
      int64_t p1 = std::min(k, p0 + KB);
      for (int64_t j0 = 0; j0 < n; j0 += NB) {
        int64_t j1 = std::min(n, j0 + NB);
        for (int64_t p = p0; p < p1; ++p) {
          T av = alpha * (ta ? a[p * lda + i] : a[i * lda + p]);
          const T* br = bk + p * ldbk;
          for (int64_t j = j0; j < j1; ++j) ci[j] += av * br[j];
        }
      }
    }
  }
}

}  // namespace

void gemm(bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha, const float* a, int64_t lda,
          const float* b, int64_t ldb, float beta, float* c, int64_t ldc) {
  gemm_blocked(ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
}
void gemm(bool ta, bool tb, int64_t m, int64_t n, int64_t k, double alpha, const double* a,
          int64_t lda, const double* b, int64_t ldb, double beta, double* c, int64_t ldc) {
  gemm_blocked(ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
}

}  // namespace pup::kernels
