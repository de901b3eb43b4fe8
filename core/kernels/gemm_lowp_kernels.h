#pragma once
// Internal to core/kernels: the per-ISA leaves of the reduced-precision weight GEMM. The driver in
// gemm_lowp.cpp owns blocking and OpenMP; these functions are single-threaded and compiled with
// per-file target pragmas, so no OpenMP region lives in target-specific code.
#include <cstdint>

namespace pup::kernels::detail {

struct LowpKernels {
  const char* name;
  // For every weight row j < n (rows at w + j * ld, zero-padded to a multiple of 64 past k) and
  // every x row i < m <= 4 (x + i * ldx, k values): y[i * ldy + j] = s_j * dot + beta * y (beta 0:
  // y not read), s_j = scale[j] for int8, 1 for bf16. `xs` is the x staging prep_x produced (or null).
  void (*gemv_bf16)(int m, int64_t n, int64_t k, const float* x, int64_t ldx, const uint16_t* xs,
                    const uint16_t* w, int64_t ld, float beta, float* y, int64_t ldy);
  void (*gemv_int8)(int m, int64_t n, int64_t k, const float* x, int64_t ldx, const int8_t* w, int64_t ld,
                    const float* scale, float beta, float* y, int64_t ldy);
  // Optional: stages the m x rows for gemv_bf16 into out (room for m * 2 * ld uint16, row i at
  // out + i * 2 * ld, 64-byte aligned); the layout is the kernel's own.
  void (*prep_x)(int m, int64_t k, const float* x, int64_t ldx, int64_t ld, uint16_t* out);
  // One row widened to f32: out[p] = w[p] (bf16) or w[p] * s (int8), p < k.
  void (*widen_bf16)(const uint16_t* w, int64_t k, float* out);
  void (*widen_int8)(const int8_t* w, int64_t k, float s, float* out);
};

const LowpKernels& lowp_scalar();
const LowpKernels& lowp_avx2();        // CPU must have AVX2 and FMA
const LowpKernels& lowp_avx512();      // CPU must have AVX-512F and BW
const LowpKernels& lowp_avx512_bf16(); // CPU must also have AVX512_BF16

inline float bf16_bits_to_f32(uint16_t h) {
  const uint32_t u = uint32_t(h) << 16;
  float f;
  __builtin_memcpy(&f, &u, 4);
  return f;
}

}  // namespace pup::kernels::detail
