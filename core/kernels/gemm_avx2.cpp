// AVX2 + FMA instantiation of the float GEMM leaf kernels. Compiled with a target pragma instead of
// -march flags so the rest of the build stays baseline x86-64; gemm.cpp calls in here only after
// CPUID reported AVX2 and FMA.
#include <immintrin.h>

#include <algorithm>
#include <cstdint>

#include "core/kernels/gemm_kernels.h"

#pragma GCC push_options
#pragma GCC target("avx2,fma")

namespace pup::kernels::detail {
namespace {

struct V256 {
  using R = __m256;
  static constexpr int kRegs = 16;
  static constexpr int W = 8;
  static R zero() { return _mm256_setzero_ps(); }
  static R set1(float x) { return _mm256_set1_ps(x); }
  static R loadu(const float* p) { return _mm256_loadu_ps(p); }
  static void storeu(float* p, R v) { _mm256_storeu_ps(p, v); }
  // Lanes below cnt have the sign bit set, which is what maskload/maskstore test.
  static __m256i mask(int cnt) {
    return _mm256_cmpgt_epi32(_mm256_set1_epi32(cnt), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  }
  static R load_n(const float* p, int cnt) { return _mm256_maskload_ps(p, mask(cnt)); }
  static void store_n(float* p, R v, int cnt) { _mm256_maskstore_ps(p, mask(cnt), v); }
  static R fmadd(R a, R b, R c) { return _mm256_fmadd_ps(a, b, c); }
  static R add(R a, R b) { return _mm256_add_ps(a, b); }
  static R mul(R a, R b) { return _mm256_mul_ps(a, b); }
  static float hsum(R v) {
    __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    s = _mm_add_ss(s, _mm_movehdup_ps(s));
    return _mm_cvtss_f32(s);
  }
};

}  // namespace
}  // namespace pup::kernels::detail

#include "core/kernels/gemm_tiles.h"

namespace pup::kernels::detail {
namespace {

// 6 x 16: 12 accumulators + 2 B vectors + 1 broadcast of the 16 ymm registers.
constexpr int kMR = 6, kNV = 2, kNR = kNV * V256::W;

}  // namespace
}  // namespace pup::kernels::detail

#pragma GCC pop_options

namespace pup::kernels::detail {

const SgemmKernels& sgemm_avx2() {
  static const SgemmKernels k{"avx2", kMR, kNR, 6 * 24, 256, 4096, 1024,
                              &ukr<V256, kMR, kNV>, &pack_a<kMR>, &pack_b<kNR>,
                              &small_t<V256>, &small_n<V256, 1024>};
  return k;
}

}  // namespace pup::kernels::detail
