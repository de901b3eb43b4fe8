#pragma once
// The narrow GEMM interface every matmul goes through. Row-major; C = alpha * op(A) op(B) + beta * C
// with op(X) = X or X^T. lda/ldb/ldc are row strides in elements. `gemm_naive` is the twin the fast
// kernels are tested against. beta == 0 means C is written without being read (NaN in C never leaks),
// as in BLAS.
//
// The float path is a packed, cache-blocked, register-tiled GEMM with AVX-512, AVX2+FMA and scalar
// microkernels picked at run time from CPUID; M <= 4 (decode GEMV) and N <= 4 stream the operands
// through vectorised dot products instead of packing. Results are bitwise independent of the thread
// count. The double path is a simple blocked loop (it serves the f64 gradient checks).
#include <cstdint>

namespace pup::kernels {

void gemm(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, float alpha, const float* a,
          int64_t lda, const float* b, int64_t ldb, float beta, float* c, int64_t ldc);
void gemm(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, double alpha, const double* a,
          int64_t lda, const double* b, int64_t ldb, double beta, double* c, int64_t ldc);

// Which microkernel family the float GEMM uses. Auto = the widest one this CPU supports.
enum class Isa { Auto, Scalar, Avx2, Avx512 };

const char* isa_name(Isa isa);
bool gemm_isa_supported(Isa isa);  // Scalar and Auto always are
// Process-wide choice (tests and benches force each path with it). Throws when the CPU lacks `isa`.
void gemm_set_isa(Isa isa);
Isa gemm_isa();  // the path in use, never Auto
// The float GEMM on one given path, leaving the process-wide choice alone.
void gemm_on(Isa isa, bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, float alpha,
             const float* a, int64_t lda, const float* b, int64_t ldb, float beta, float* c, int64_t ldc);

template <class T>
void gemm_naive(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, T alpha, const T* a,
                int64_t lda, const T* b, int64_t ldb, T beta, T* c, int64_t ldc) {
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < n; ++j) {
      T s = 0;
      for (int64_t p = 0; p < k; ++p)
        s += (trans_a ? a[p * lda + i] : a[i * lda + p]) * (trans_b ? b[j * ldb + p] : b[p * ldb + j]);
      c[i * ldc + j] = alpha * s + (beta == T(0) ? T(0) : beta * c[i * ldc + j]);
    }
}

}  // namespace pup::kernels
