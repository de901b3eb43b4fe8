#pragma once
// Weight-only reduced precision: y = x W^T (+ beta y) with W [rows = out, cols = in] stored as bf16
// or as int8 with one f32 scale per output row, and y and every accumulation in f32.
//
// Decode (m <= 4) streams the packed rows through dot products: the weights are the only large
// read, so bf16 halves and int8 quarters the bytes per token. Larger m (prefill, encoders) with bf16
// weights on an AVX512_BF16 CPU runs a register-tiled dpbf16ps GEMM (x converted to bf16 once per
// call, see LowpX); otherwise (int8, or no AVX512_BF16) blocks of rows are widened back to f32 for
// the packed f32 GEMM, which gains memory but not speed. Paths, chosen at run time from CPUID
// (PUP_LOWP_ISA overrides; Auto = the last one the CPU has): scalar; AVX2+FMA; AVX-512 (bf16
// widened by shift/mask against x staged in even/odd order, x exact); AVX-512 with AVX512_BF16
// (dpbf16ps for bf16 weights at every m, x seen as LowpX says). Each output is computed by one
// thread in a fixed order, so results do not depend on the thread count. `gemm_lowp_naive` is the
// twin the fast paths are tested against (the LowpX overload for the dpbf16ps paths).
#include <cstddef>
#include <cstdint>
#include <memory>

namespace pup::kernels {

enum class WeightFormat { BF16, INT8 };
const char* weight_format_name(WeightFormat f);

// Round to nearest even, NaN stays NaN (quiet), infinities stay infinite.
uint16_t f32_to_bf16(float x);
float bf16_to_f32(uint16_t h);

// Packed weight rows. Each row is padded with zeros to `ld` elements (a multiple of 64) so rows
// start on cache lines and the vector loops need no weight tail.
class LowpWeight {
 public:
  LowpWeight() = default;
  // w [rows, cols] with row stride ldw (f32). int8: scale[r] = max |w[r, :]| / 127 (1 for an all-zero
  // row), q = round-half-even(w / scale) clamped to [-127, 127].
  LowpWeight(WeightFormat f, const float* w, int64_t rows, int64_t cols, int64_t ldw);

  WeightFormat format() const { return fmt_; }
  int64_t rows() const { return rows_; }
  int64_t cols() const { return cols_; }
  int64_t ld() const { return ld_; }
  const uint16_t* bf16() const { return static_cast<const uint16_t*>(data_.get()); }
  const int8_t* int8() const { return static_cast<const int8_t*>(data_.get()); }
  const float* scales() const { return scale_.get(); }
  // Bytes a full pass over the weights reads (padding and scales included).
  size_t bytes() const;
  // Row r widened back to f32 (int8: q * scale), cols() values.
  void dequantize_row(int64_t r, float* out) const;

 private:
  struct Free {
    void operator()(void* p) const;
  };
  WeightFormat fmt_ = WeightFormat::BF16;
  int64_t rows_ = 0, cols_ = 0, ld_ = 0;
  std::unique_ptr<void, Free> data_;
  std::unique_ptr<float[]> scale_;
};

enum class LowpIsa { Auto, Scalar, Avx2, Avx512, Avx512Bf16 };
const char* lowp_isa_name(LowpIsa isa);
bool lowp_isa_supported(LowpIsa isa);  // Scalar and Auto always are
LowpIsa lowp_isa();                    // the path Auto resolves to (PUP_LOWP_ISA overrides)

// How the dpbf16ps paths (AVX512_BF16: bf16 weights with m > 4, and the avx512bf16 decode path)
// see x. Round: x rounded to nearest-even bf16, one dpbf16ps per pair of k (what PyTorch autocast
// and oneDNN do; 2x the f32 FMA rate). Split: x = hi + lo, both bf16, two dpbf16ps (x kept to
// ~2^-16, the f32 FMA rate with half the weight bytes). PUP_LOWP_X=round|split picks it for the
// process; lowp_x_default() is the built-in choice, Round: greedy tokens agreed 100 % with f32 on
// the skeleton fixture and a full-width random decoder either way, and Round halves prefill time.
enum class LowpX { Round, Split };
const char* lowp_x_name(LowpX x);
LowpX lowp_x_default();
LowpX lowp_x();  // PUP_LOWP_X, else lowp_x_default()

// y[i, j] = sum_p x[i, p] W[j, p] (int8: times scale[j]) + beta * y[i, j], for i < m, j < rows.
// beta == 0: y is written without being read.
void gemm_lowp(int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta, float* y, int64_t ldy);
void gemm_lowp_on(LowpIsa isa, int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta, float* y,
                  int64_t ldy);
void gemm_lowp_on(LowpIsa isa, LowpX xmode, int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta,
                  float* y, int64_t ldy);
// True when gemm_lowp_on(isa, ...) with these m and w runs a dpbf16ps path, i.e. sees x as `xmode`
// says; otherwise x is used in full f32.
bool lowp_uses_dpbf16(LowpIsa isa, int64_t m, const LowpWeight& w);
// Plain loops, f32 accumulation in index order, int8 scaled after the sum.
void gemm_lowp_naive(int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta, float* y,
                     int64_t ldy);
// The twin of the dpbf16ps paths (bf16 weights only): each product uses x rounded to bf16 (Round)
// or hi * w + lo * w (Split), accumulated in index order.
void gemm_lowp_naive(LowpX xmode, int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta, float* y,
                     int64_t ldy);

}  // namespace pup::kernels
