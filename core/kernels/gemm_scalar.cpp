// Portable instantiation of the float GEMM leaf kernels: one float per "vector", so it runs on any
// CPU the compiler targets. It is the fallback when CPUID offers neither AVX2+FMA nor AVX-512.
#include <algorithm>
#include <cstdint>

#include "core/kernels/gemm_kernels.h"

namespace pup::kernels::detail {
namespace {

struct V1 {
  using R = float;
  static constexpr int kRegs = 16;
  static constexpr int W = 1;
  static R zero() { return 0.f; }
  static R set1(float x) { return x; }
  static R loadu(const float* p) { return *p; }
  static void storeu(float* p, R v) { *p = v; }
  static R load_n(const float* p, int cnt) { return cnt > 0 ? *p : 0.f; }
  static void store_n(float* p, R v, int cnt) {
    if (cnt > 0) *p = v;
  }
  static R fmadd(R a, R b, R c) { return a * b + c; }
  static R add(R a, R b) { return a + b; }
  static R mul(R a, R b) { return a * b; }
  static float hsum(R v) { return v; }
};

}  // namespace
}  // namespace pup::kernels::detail

#include "core/kernels/gemm_tiles.h"

namespace pup::kernels::detail {

const SgemmKernels& sgemm_scalar() {
  static const SgemmKernels k{"scalar", 4, 8, 4 * 32, 256, 2048, 256,
                              &ukr<V1, 4, 8>, &pack_a<4>, &pack_b<8>, &small_t<V1>, &small_n<V1, 256>};
  return k;
}

}  // namespace pup::kernels::detail
