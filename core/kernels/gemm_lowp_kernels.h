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
  // Optional (null: the driver widens to f32): the bf16 GEMM for m > 4 on x already converted by
  // prep_x_pairs. Computes y[i, j] for i < m, j < n <= kBf16Nc over all k; `bpack` has room for
  // kBf16Nc * kBf16Kc uint16 (64-byte aligned). Single-threaded; the driver splits m and n.
  void (*gemm_bf16)(int64_t m, int64_t n, int64_t k, const uint16_t* xs, int64_t ldxs, bool split,
                    const uint16_t* w, int64_t ld, float beta, float* y, int64_t ldy, uint16_t* bpack);
  // x rows i < m as bf16 for gemm_bf16: row i at out + i * ldxs, ldxs = (split ? 2 : 1) * ld; the
  // first ld values are x rounded to nearest even (zero past k), with split the next ld are the
  // rounded residual x - hi.
  void (*prep_x_pairs)(int64_t m, int64_t k, const float* x, int64_t ldx, int64_t ld, bool split, uint16_t* out);
};

// Blocking of gemm_bf16: a packed panel of kBf16Nc weight rows by kBf16Kc k values (128 KB).
constexpr int64_t kBf16Nc = 256;
constexpr int64_t kBf16Kc = 256;

const LowpKernels& lowp_scalar();
const LowpKernels& lowp_avx2();        // CPU must have AVX2 and FMA
const LowpKernels& lowp_avx512();      // CPU must have AVX-512F and BW
// CPU must also have AVX512_BF16; split: the decode path sees x as hi + lo (LowpX::Split).
const LowpKernels& lowp_avx512_bf16(bool split);
// The dpbf16ps GEMM leaves (gemm_lowp_bf16_gemm.cpp), CPU must have AVX512_BF16.
void gemm_bf16_dp(int64_t m, int64_t n, int64_t k, const uint16_t* xs, int64_t ldxs, bool split, const uint16_t* w,
                  int64_t ld, float beta, float* y, int64_t ldy, uint16_t* bpack);
void prep_x_pairs_dp(int64_t m, int64_t k, const float* x, int64_t ldx, int64_t ld, bool split, uint16_t* out);

inline float bf16_bits_to_f32(uint16_t h) {
  const uint32_t u = uint32_t(h) << 16;
  float f;
  __builtin_memcpy(&f, &u, 4);
  return f;
}

}  // namespace pup::kernels::detail
