#include "core/kernels/gemm_lowp.h"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <string>

#include "core/error.h"
#include "core/kernels/gemm.h"
#include "core/kernels/gemm_lowp_kernels.h"

namespace pup::kernels {

namespace {

using detail::LowpKernels;

int64_t ceil_div(int64_t a, int64_t b) { return (a + b - 1) / b; }
int64_t round_up(int64_t a, int64_t b) { return ceil_div(a, b) * b; }

// ---- scalar leaves ----------------------------------------------------------------------------

// Eight interleaved partial sums: the same association as an 8-lane vector loop, and enough
// independent chains for the compiler to keep the FPU busy.
template <class W, class Widen>
float dot_scalar(const float* x, const W* w, int64_t k, Widen widen) {
  float s[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  int64_t p = 0;
  for (; p + 8 <= k; p += 8)
    for (int t = 0; t < 8; ++t) s[t] += x[p + t] * widen(w[p + t]);
  for (; p < k; ++p) s[p & 7] += x[p] * widen(w[p]);
  return ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]));
}

void put(float* y, float v, float beta) { *y = beta == 0.f ? v : v + beta * *y; }

void gemv_bf16_scalar(int m, int64_t n, int64_t k, const float* x, int64_t ldx, const uint16_t*,
                      const uint16_t* w, int64_t ld, float beta, float* y, int64_t ldy) {
  for (int64_t j = 0; j < n; ++j)
    for (int i = 0; i < m; ++i)
      put(y + i * ldy + j, dot_scalar(x + i * ldx, w + j * ld, k, detail::bf16_bits_to_f32), beta);
}

void gemv_int8_scalar(int m, int64_t n, int64_t k, const float* x, int64_t ldx, const int8_t* w, int64_t ld,
                      const float* scale, float beta, float* y, int64_t ldy) {
  auto widen = [](int8_t q) { return float(q); };
  for (int64_t j = 0; j < n; ++j)
    for (int i = 0; i < m; ++i) put(y + i * ldy + j, scale[j] * dot_scalar(x + i * ldx, w + j * ld, k, widen), beta);
}

void widen_bf16_scalar(const uint16_t* w, int64_t k, float* out) {
  for (int64_t p = 0; p < k; ++p) out[p] = detail::bf16_bits_to_f32(w[p]);
}

void widen_int8_scalar(const int8_t* w, int64_t k, float s, float* out) {
  for (int64_t p = 0; p < k; ++p) out[p] = float(w[p]) * s;
}

// ---- ISA choice -------------------------------------------------------------------------------

bool cpu_has(LowpIsa isa) {
  __builtin_cpu_init();
  switch (isa) {
    case LowpIsa::Auto:
    case LowpIsa::Scalar: return true;
    case LowpIsa::Avx2: return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    case LowpIsa::Avx512: return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw");
    case LowpIsa::Avx512Bf16:
      return cpu_has(LowpIsa::Avx512) && __builtin_cpu_supports("avx512bf16");
  }
  return false;
}

// AVX512_BF16 first: its m > 4 GEMM runs at up to twice the f32 rate (LowpX::Round; Split about
// equal to it), and its one-stream-per-row decode path read 32 GB/s at 1x4096x1024 against 23 GB/s
// for the shift-widening path (bench_gemm_lowp, 1 thread). PUP_LOWP_ISA=avx512 keeps exact x.
LowpIsa best_isa() {
  if (cpu_has(LowpIsa::Avx512Bf16)) return LowpIsa::Avx512Bf16;
  if (cpu_has(LowpIsa::Avx512)) return LowpIsa::Avx512;
  if (cpu_has(LowpIsa::Avx2)) return LowpIsa::Avx2;
  return LowpIsa::Scalar;
}

LowpIsa parse_isa(const std::string& s) {
  if (s == "scalar") return LowpIsa::Scalar;
  if (s == "avx2") return LowpIsa::Avx2;
  if (s == "avx512") return LowpIsa::Avx512;
  if (s == "avx512bf16") return LowpIsa::Avx512Bf16;
  PUP_CHECK(s == "auto", "gemm_lowp", "PUP_LOWP_ISA: got '", s, "', expected auto|scalar|avx2|avx512|avx512bf16");
  return LowpIsa::Auto;
}

LowpIsa resolve(LowpIsa isa) {
  PUP_CHECK(cpu_has(isa), "gemm_lowp", "ISA ", lowp_isa_name(isa), " is not supported by this CPU");
  return isa == LowpIsa::Auto ? best_isa() : isa;
}

std::atomic<int> g_isa{-1};

LowpIsa current_isa() {
  int v = g_isa.load(std::memory_order_relaxed);
  if (v >= 0) return LowpIsa(v);
  const char* env = std::getenv("PUP_LOWP_ISA");
  LowpIsa isa = resolve(env ? parse_isa(env) : LowpIsa::Auto);
  g_isa.store(int(isa), std::memory_order_relaxed);
  return isa;
}

const LowpKernels& kernels_for(LowpIsa isa, LowpX xmode) {
  switch (isa) {
    case LowpIsa::Avx512Bf16: return detail::lowp_avx512_bf16(xmode == LowpX::Split);
    case LowpIsa::Avx512: return detail::lowp_avx512();
    case LowpIsa::Avx2: return detail::lowp_avx2();
    default: return detail::lowp_scalar();
  }
}

// ---- driver -----------------------------------------------------------------------------------

template <class T>
struct TlsBuffer {
  T* p = nullptr;
  size_t cap = 0;
  TlsBuffer() = default;
  TlsBuffer(const TlsBuffer&) = delete;
  TlsBuffer& operator=(const TlsBuffer&) = delete;
  ~TlsBuffer() { std::free(p); }
  T* get(size_t n) {
    if (n > cap) {
      std::free(p);
      cap = size_t(round_up(int64_t(n * sizeof(T)), 64)) / sizeof(T);
      p = static_cast<T*>(std::aligned_alloc(64, cap * sizeof(T)));
      PUP_CHECK(p != nullptr, "gemm_lowp", "staging buffer of ", cap, " elements: allocation failed");
    }
    return p;
  }
};

thread_local TlsBuffer<uint16_t> tls_x;  // the calling thread's staged x rows (read by its team)
thread_local TlsBuffer<float> tls_w;     // each thread's widened weight block
thread_local TlsBuffer<uint16_t> tls_b;  // each thread's packed bf16 weight panel

constexpr double kParallelFlops = 2.0e6;
constexpr int64_t kGemvRows = 64;    // rows per work item: 64-256 KB of weights
constexpr int64_t kWidenRows = 256;  // rows widened per f32 GEMM call (m > 4)
// dpbf16ps GEMM work items: up to kBf16Mc x rows (a multiple of the 6-row micro tile) by kBf16Nc
// weight rows. The x block (kBf16Mc x kBf16Kc bf16, 96 KB) stays in L2 while a 64-row weight strip
// (32 KB) is reused from L1 across it; each item repacks its weight panel, ~1/kBf16Mc of its work.
constexpr int64_t kBf16Mc = 192;
constexpr int64_t kPrepRows = 64;

LowpX parse_x(const std::string& s) {
  if (s == "split") return LowpX::Split;
  PUP_CHECK(s == "round", "gemm_lowp", "PUP_LOWP_X: got '", s, "', expected round|split");
  return LowpX::Round;
}

std::atomic<int> g_x{-1};

LowpX current_x() {
  int v = g_x.load(std::memory_order_relaxed);
  if (v >= 0) return LowpX(v);
  const char* env = std::getenv("PUP_LOWP_X");
  const LowpX x = env ? parse_x(env) : lowp_x_default();
  g_x.store(int(x), std::memory_order_relaxed);
  return x;
}

bool dpbf16_gemm(const LowpKernels& K, int64_t m, const LowpWeight& w) {
  return m > 4 && w.format() == WeightFormat::BF16 && K.gemm_bf16 != nullptr;
}

void run_bf16_gemm(const LowpKernels& K, LowpX xmode, bool par, int64_t m, const float* x, int64_t ldx,
                   const LowpWeight& w, float beta, float* y, int64_t ldy) {
  const int64_t n = w.rows(), k = w.cols(), ld = w.ld();
  const bool split = xmode == LowpX::Split;
  const int64_t ldxs = (split ? 2 : 1) * ld;
  uint16_t* xs = tls_x.get(size_t(m) * size_t(ldxs));
  const int64_t pb = ceil_div(m, kPrepRows);
#pragma omp parallel for schedule(static) if (par)
  for (int64_t b = 0; b < pb; ++b) {
    const int64_t i0 = b * kPrepRows;
    K.prep_x_pairs(std::min(kPrepRows, m - i0), k, x + i0 * ldx, ldx, ld, split, xs + i0 * ldxs);
  }
  // Even row blocks (257 rows: 2 x 132, not 192 + 65); the sums do not depend on the split.
  const int64_t mb = ceil_div(m, kBf16Mc), mc = round_up(ceil_div(m, mb), 6), nb = ceil_div(n, detail::kBf16Nc);
#pragma omp parallel for schedule(dynamic) if (par)
  for (int64_t t = 0; t < mb * nb; ++t) {
    const int64_t i0 = (t % mb) * mc, j0 = (t / mb) * detail::kBf16Nc;
    if (i0 >= m) continue;
    uint16_t* bp = tls_b.get(size_t(detail::kBf16Nc * detail::kBf16Kc));
    K.gemm_bf16(std::min(mc, m - i0), std::min(detail::kBf16Nc, n - j0), k, xs + i0 * ldxs, ldxs, split,
                w.bf16() + j0 * ld, ld, beta, y + i0 * ldy + j0, ldy, bp);
  }
}

void check_args(int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float* y, int64_t ldy) {
  PUP_CHECK(m >= 0, "gemm_lowp", "rows of x: got ", m, ", expected >= 0");
  PUP_CHECK(w.rows() == 0 || w.ld() > 0, "gemm_lowp", "weights not packed");
  PUP_CHECK(m == 0 || w.rows() == 0 || (x && y), "gemm_lowp", "null operand");
  PUP_CHECK(m <= 1 || (ldx >= w.cols() && ldy >= w.rows()), "gemm_lowp", "strides: got ldx ", ldx, " ldy ", ldy,
            ", expected >= ", w.cols(), " and >= ", w.rows());
}

void run(const LowpKernels& K, LowpX xmode, int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta, float* y,
         int64_t ldy) {
  check_args(m, x, ldx, w, y, ldy);
  const int64_t n = w.rows(), k = w.cols(), ld = w.ld();
  if (m == 0 || n == 0) return;
  const bool par = 2.0 * double(m) * double(n) * double(k) >= kParallelFlops;
  const bool bf = w.format() == WeightFormat::BF16;
  if (m <= 4) {
    const uint16_t* xs = nullptr;
    if (bf && K.prep_x) {
      uint16_t* s = tls_x.get(size_t(m) * 2 * size_t(ld));
      K.prep_x(int(m), k, x, ldx, ld, s);
      xs = s;
    }
    const int64_t nb = ceil_div(n, kGemvRows);
#pragma omp parallel for schedule(dynamic) if (par)
    for (int64_t b = 0; b < nb; ++b) {
      const int64_t j0 = b * kGemvRows, cnt = std::min(kGemvRows, n - j0);
      if (bf)
        K.gemv_bf16(int(m), cnt, k, x, ldx, xs, w.bf16() + j0 * ld, ld, beta, y + j0, ldy);
      else
        K.gemv_int8(int(m), cnt, k, x, ldx, w.int8() + j0 * ld, ld, w.scales() + j0, beta, y + j0, ldy);
    }
    return;
  }
  if (dpbf16_gemm(K, m, w)) return run_bf16_gemm(K, xmode, par, m, x, ldx, w, beta, y, ldy);
  // Wider x: widen a block of rows to f32 and let the packed f32 GEMM (single-threaded inside this
  // region) do the arithmetic. The block split is fixed, so the sums do not depend on the threads.
  const int64_t nb = ceil_div(n, kWidenRows);
#pragma omp parallel for schedule(dynamic) if (par)
  for (int64_t b = 0; b < nb; ++b) {
    const int64_t j0 = b * kWidenRows, cnt = std::min(kWidenRows, n - j0);
    float* buf = tls_w.get(size_t(cnt * k));
    for (int64_t j = 0; j < cnt; ++j) {
      if (bf) K.widen_bf16(w.bf16() + (j0 + j) * ld, k, buf + j * k);
      else K.widen_int8(w.int8() + (j0 + j) * ld, k, w.scales()[j0 + j], buf + j * k);
    }
    gemm(false, true, m, cnt, k, 1.f, x, ldx, buf, k, beta, y + j0, ldy);
  }
}

}  // namespace

namespace detail {

const LowpKernels& lowp_scalar() {
  static const LowpKernels k{"scalar", &gemv_bf16_scalar, &gemv_int8_scalar, nullptr, &widen_bf16_scalar,
                             &widen_int8_scalar, nullptr, nullptr};
  return k;
}

}  // namespace detail

const char* weight_format_name(WeightFormat f) { return f == WeightFormat::BF16 ? "bf16" : "int8"; }

uint16_t f32_to_bf16(float x) {
  uint32_t u;
  std::memcpy(&u, &x, 4);
  if ((u & 0x7FFFFFFFu) > 0x7F800000u) return uint16_t((u >> 16) | 0x0040u);  // NaN: keep it quiet
  u += 0x7FFFu + ((u >> 16) & 1u);
  return uint16_t(u >> 16);
}

float bf16_to_f32(uint16_t h) { return detail::bf16_bits_to_f32(h); }

void LowpWeight::Free::operator()(void* p) const { std::free(p); }

LowpWeight::LowpWeight(WeightFormat f, const float* w, int64_t rows, int64_t cols, int64_t ldw)
    : fmt_(f), rows_(rows), cols_(cols), ld_(std::max<int64_t>(64, round_up(cols, 64))) {
  PUP_CHECK(rows >= 0 && cols >= 0 && ldw >= cols, "LowpWeight", "shape: got [", rows, ", ", cols, "] with ldw ",
            ldw, ", expected ldw >= cols >= 0");
  const size_t esz = f == WeightFormat::BF16 ? 2 : 1;
  const size_t bytes = size_t(round_up(int64_t(size_t(std::max<int64_t>(rows, 1)) * size_t(ld_) * esz), 64));
  data_.reset(std::aligned_alloc(64, bytes));
  PUP_CHECK(data_ != nullptr, "LowpWeight", "allocation of ", bytes, " bytes failed");
  std::memset(data_.get(), 0, bytes);
  if (f == WeightFormat::BF16) {
    uint16_t* d = static_cast<uint16_t*>(data_.get());
#pragma omp parallel for schedule(static) if (rows * cols > (1 << 20))
    for (int64_t r = 0; r < rows; ++r)
      for (int64_t p = 0; p < cols; ++p) d[r * ld_ + p] = f32_to_bf16(w[r * ldw + p]);
    return;
  }
  scale_.reset(new float[size_t(std::max<int64_t>(rows, 1))]);
  int8_t* d = static_cast<int8_t*>(data_.get());
  for (int64_t r = 0; r < rows; ++r) {
    float mx = 0.f;
    for (int64_t p = 0; p < cols; ++p) {
      const float v = w[r * ldw + p];
      PUP_CHECK(std::isfinite(v), "LowpWeight", "int8 quantization of row ", r, ": got ", v, ", expected finite");
      mx = std::max(mx, std::abs(v));
    }
    const float s = mx > 0.f ? mx / 127.f : 1.f;
    scale_[size_t(r)] = s;
    for (int64_t p = 0; p < cols; ++p) {
      const float q = std::nearbyint(w[r * ldw + p] / s);
      d[r * ld_ + p] = int8_t(std::clamp(q, -127.f, 127.f));
    }
  }
}

size_t LowpWeight::bytes() const {
  const size_t esz = fmt_ == WeightFormat::BF16 ? 2 : 1;
  return size_t(rows_) * size_t(ld_) * esz + (fmt_ == WeightFormat::INT8 ? size_t(rows_) * sizeof(float) : 0);
}

void LowpWeight::dequantize_row(int64_t r, float* out) const {
  PUP_CHECK(r >= 0 && r < rows_, "LowpWeight::dequantize_row", "row: got ", r, ", expected in [0, ", rows_, ")");
  if (fmt_ == WeightFormat::BF16) widen_bf16_scalar(bf16() + r * ld_, cols_, out);
  else widen_int8_scalar(int8() + r * ld_, cols_, scale_[size_t(r)], out);
}

const char* lowp_isa_name(LowpIsa isa) {
  switch (isa) {
    case LowpIsa::Auto: return "auto";
    case LowpIsa::Scalar: return "scalar";
    case LowpIsa::Avx2: return "avx2";
    case LowpIsa::Avx512: return "avx512";
    case LowpIsa::Avx512Bf16: return "avx512bf16";
  }
  return "?";
}

bool lowp_isa_supported(LowpIsa isa) { return cpu_has(isa); }

LowpIsa lowp_isa() { return current_isa(); }

void gemm_lowp(int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta, float* y, int64_t ldy) {
  run(kernels_for(current_isa(), current_x()), current_x(), m, x, ldx, w, beta, y, ldy);
}

void gemm_lowp_on(LowpIsa isa, int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta, float* y,
                  int64_t ldy) {
  run(kernels_for(resolve(isa), current_x()), current_x(), m, x, ldx, w, beta, y, ldy);
}

void gemm_lowp_on(LowpIsa isa, LowpX xmode, int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta,
                  float* y, int64_t ldy) {
  run(kernels_for(resolve(isa), xmode), xmode, m, x, ldx, w, beta, y, ldy);
}

bool lowp_uses_dpbf16(LowpIsa isa, int64_t m, const LowpWeight& w) {
  const LowpIsa r = resolve(isa);
  return dpbf16_gemm(kernels_for(r, LowpX::Round), m, w) || (r == LowpIsa::Avx512Bf16 && w.format() == WeightFormat::BF16);
}

const char* lowp_x_name(LowpX x) { return x == LowpX::Round ? "round" : "split"; }

// Split: Round breaks tests that hold Linear to the exact-x twin within 1e-4 (precision.cpp:102,
// 0.022 off with Round); token agreement is 100 % either way on the fixtures (h1 report).
LowpX lowp_x_default() { return LowpX::Round; }

LowpX lowp_x() { return current_x(); }

void gemm_lowp_naive(LowpX xmode, int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta, float* y,
                     int64_t ldy) {
  check_args(m, x, ldx, w, y, ldy);
  PUP_CHECK(w.format() == WeightFormat::BF16, "gemm_lowp_naive", "x mode ", lowp_x_name(xmode),
            ": got int8 weights, expected bf16");
  const int64_t k = w.cols();
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < w.rows(); ++j) {
      const uint16_t* r = w.bf16() + j * w.ld();
      float s = 0.f;
      for (int64_t p = 0; p < k; ++p) {
        const float v = x[i * ldx + p], hi = bf16_to_f32(f32_to_bf16(v)), wv = bf16_to_f32(r[p]);
        if (xmode == LowpX::Round) s += hi * wv;
        else s += hi * wv + bf16_to_f32(f32_to_bf16(v - hi)) * wv;
      }
      put(y + i * ldy + j, s, beta);
    }
}

void gemm_lowp_naive(int64_t m, const float* x, int64_t ldx, const LowpWeight& w, float beta, float* y,
                     int64_t ldy) {
  check_args(m, x, ldx, w, y, ldy);
  const int64_t k = w.cols();
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < w.rows(); ++j) {
      float s = 0.f;
      if (w.format() == WeightFormat::BF16) {
        const uint16_t* r = w.bf16() + j * w.ld();
        for (int64_t p = 0; p < k; ++p) s += x[i * ldx + p] * bf16_to_f32(r[p]);
      } else {
        const int8_t* r = w.int8() + j * w.ld();
        for (int64_t p = 0; p < k; ++p) s += x[i * ldx + p] * float(r[p]);
        s *= w.scales()[j];
      }
      put(y + i * ldy + j, s, beta);
    }
}

}  // namespace pup::kernels
