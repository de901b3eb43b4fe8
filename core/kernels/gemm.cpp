#include "core/kernels/gemm.h"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/kernels/gemm_kernels.h"

namespace pup::kernels {

namespace {

using detail::SgemmKernels;

int64_t ceil_div(int64_t a, int64_t b) { return (a + b - 1) / b; }
int64_t round_up(int64_t a, int64_t b) { return ceil_div(a, b) * b; }

// ---- ISA choice -------------------------------------------------------------------------------

bool cpu_has(Isa isa) {
  __builtin_cpu_init();
  switch (isa) {
    case Isa::Auto:
    case Isa::Scalar: return true;
    case Isa::Avx2: return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    case Isa::Avx512: return __builtin_cpu_supports("avx512f");
  }
  return false;
}

Isa best_isa() {
  if (cpu_has(Isa::Avx512)) return Isa::Avx512;
  if (cpu_has(Isa::Avx2)) return Isa::Avx2;
  return Isa::Scalar;
}

Isa parse_isa(const std::string& s) {
  if (s == "scalar") return Isa::Scalar;
  if (s == "avx2") return Isa::Avx2;
  if (s == "avx512") return Isa::Avx512;
  PUP_CHECK(s == "auto", "gemm", "PUP_GEMM_ISA: got '", s, "', expected auto|scalar|avx2|avx512");
  return Isa::Auto;
}

Isa resolve(Isa isa) {
  PUP_CHECK(cpu_has(isa), "gemm", "ISA ", isa_name(isa), " is not supported by this CPU");
  return isa == Isa::Auto ? best_isa() : isa;
}

// -1 = not chosen yet. PUP_GEMM_ISA lets whole-model runs be timed on a narrower path.
std::atomic<int> g_isa{-1};

Isa current_isa() {
  int v = g_isa.load(std::memory_order_relaxed);
  if (v >= 0) return Isa(v);
  const char* env = std::getenv("PUP_GEMM_ISA");
  Isa isa = resolve(env ? parse_isa(env) : Isa::Auto);
  g_isa.store(int(isa), std::memory_order_relaxed);
  return isa;
}

const SgemmKernels& kernels_for(Isa isa) {
  switch (isa) {
    case Isa::Avx512: return detail::sgemm_avx512();
    case Isa::Avx2: return detail::sgemm_avx2();
    default: return detail::sgemm_scalar();
  }
}

// ---- buffers --------------------------------------------------------------------------------

// Packing space, grown once and then reused by every later call on the same thread, so the hot
// loops never allocate.
struct Buffer {
  float* p = nullptr;
  size_t cap = 0;
  Buffer() = default;
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;
  ~Buffer() { std::free(p); }
  float* get(size_t n) {
    if (n > cap) {
      std::free(p);
      cap = size_t(round_up(int64_t(n), 16));  // aligned_alloc wants a multiple of the alignment
      p = static_cast<float*>(std::aligned_alloc(64, cap * sizeof(float)));
      PUP_CHECK(p != nullptr, "gemm", "packing buffer of ", cap, " floats: allocation failed");
    }
    return p;
  }
};

thread_local Buffer tls_a;  // each thread's A block (or small-path staging)
thread_local Buffer tls_b;  // the calling thread's B block, shared with its OpenMP team

// Below this many flops a thread team costs more than it saves. The choice depends on the shape
// only, and the partition never changes the arithmetic, so results do not depend on it.
// Work is handed out dynamically, so a thread that shares its core with another process does not
// hold the whole call back; which thread runs a chunk never changes its arithmetic.
constexpr double kParallelFlops = 2.0e6;

// ---- the packed path --------------------------------------------------------------------------

// BLIS loop order: jc (nc columns of B) > pc (kc deep) > [pack B block together] > work units of
// (ic block, group of NR panels) > jr > ir > microkernel. Each C tile is written by exactly one
// thread per pc step and the pc steps run in order, so the sum order is fixed.
void sgemm_packed(const SgemmKernels& K, bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha,
                  const float* a, int64_t lda, const float* b, int64_t ldb, float beta, float* c,
                  int64_t ldc) {
  const int MR = K.mr, NR = K.nr;
  // Blocks of equal size (rounded to the tile) so no block is a sliver.
  const int64_t kcb = ceil_div(k, ceil_div(k, K.kc));
  const int64_t ncb = round_up(ceil_div(n, ceil_div(n, K.nc)), NR);
  const int64_t mcb = round_up(ceil_div(m, ceil_div(m, K.mc)), MR);
  const int64_t nmb = ceil_div(m, mcb);
  const int64_t group = std::max<int64_t>(1, 128 / NR);  // NR panels per work unit
  float* bp = tls_b.get(size_t(ncb * kcb));
  const size_t a_size = size_t(mcb * kcb);
  const bool par = 2.0 * double(m) * double(n) * double(k) >= kParallelFlops;

#pragma omp parallel if (par)
  {
    float* ap = tls_a.get(a_size);
    for (int64_t jc = 0; jc < n; jc += ncb) {
      const int64_t nc = std::min(ncb, n - jc);
      const int64_t npan = ceil_div(nc, NR);
      const int64_t ngr = ceil_div(npan, group);
      // Whole A blocks per grab when there are enough of them, else quarter rows of units (the
      // threads then pack the same A block, a few percent of the time, to stay balanced).
      const int64_t unit_chunk = nmb >= 4 ? ngr : std::max<int64_t>(1, ngr / 4);
      for (int64_t pc = 0; pc < k; pc += kcb) {
        const int64_t kc = std::min(kcb, k - pc);
        const float be = pc == 0 ? beta : 1.f;
#pragma omp for schedule(dynamic, 2)
        for (int64_t jp = 0; jp < npan; ++jp) {
          const int64_t j0 = jc + jp * NR;
          const float* src = tb ? b + j0 * ldb + pc : b + pc * ldb + j0;
          K.pack_b(tb, src, ldb, kc, int(std::min<int64_t>(NR, n - j0)), bp + jp * NR * kc);
        }
        int64_t packed_ib = -1;
#pragma omp for schedule(dynamic, unit_chunk)
        for (int64_t u = 0; u < nmb * ngr; ++u) {
          const int64_t ib = u / ngr, g = u % ngr;
          const int64_t i0 = ib * mcb, mc = std::min(mcb, m - i0), nip = ceil_div(mc, MR);
          if (ib != packed_ib) {
            for (int64_t ip = 0; ip < nip; ++ip) {
              const int64_t r0 = i0 + ip * MR;
              const float* src = ta ? a + pc * lda + r0 : a + r0 * lda + pc;
              K.pack_a(ta, src, lda, int(std::min<int64_t>(MR, m - r0)), kc, ap + ip * MR * kc);
            }
            packed_ib = ib;
          }
          const int64_t jp1 = std::min(npan, (g + 1) * group);
          for (int64_t jp = g * group; jp < jp1; ++jp) {
            const int64_t j0 = jp * NR;
            const int nr = int(std::min<int64_t>(NR, nc - j0));
            for (int64_t ip = 0; ip < nip; ++ip) {
              const int64_t r0 = ip * MR;
              K.ukr(kc, ap + ip * MR * kc, bp + jp * NR * kc, alpha, be, c + (i0 + r0) * ldc + jc + j0,
                    ldc, int(std::min<int64_t>(MR, mc - r0)), nr);
            }
          }
        }
      }
    }
  }
}

// ---- small M / small N ----------------------------------------------------------------------

// M <= 4: the decoder's one-token GEMV. Packing would read B once anyway, so stream it straight
// through dot products (B^T, the [out, in] weight layout) or row axpys (plain B).
void sgemm_small_m(const SgemmKernels& K, bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha,
                   const float* a, int64_t lda, const float* b, int64_t ldb, float beta, float* c,
                   int64_t ldc) {
  const float* ar = a;
  int64_t ldar = lda;
  if (ta) {  // rows of op(A) must be contiguous: stage them (m * k floats, small)
    float* s = tls_a.get(size_t(m * k));
    for (int64_t i = 0; i < m; ++i)
      for (int64_t p = 0; p < k; ++p) s[i * k + p] = a[p * lda + i];
    ar = s;
    ldar = k;
  }
  const bool par = 2.0 * double(m) * double(n) * double(k) >= kParallelFlops;
  if (tb) {
    constexpr int64_t JC = 64;
    const int64_t nch = ceil_div(n, JC);
#pragma omp parallel for schedule(dynamic) if (par)
    for (int64_t ch = 0; ch < nch; ++ch) {
      const int64_t j0 = ch * JC;
      K.small_t(int(m), std::min(JC, n - j0), k, alpha, ar, ldar, b + j0 * ldb, ldb, beta, c + j0, ldc, 1);
    }
    return;
  }
  // Long strips keep each row segment of B one long sequential read; at least two of them so both
  // threads have work. 16 keeps every strip vector-aligned.
  const int64_t nch = std::max(ceil_div(n, K.strip_n), std::min<int64_t>(2, ceil_div(n, 64)));
  const int64_t strip = std::min(K.strip_n, round_up(ceil_div(n, nch), 16));
  const int64_t ns = ceil_div(n, strip);
#pragma omp parallel for schedule(dynamic) if (par)
  for (int64_t ch = 0; ch < ns; ++ch) {
    const int64_t j0 = ch * strip;
    K.small_n(int(m), std::min(strip, n - j0), k, alpha, ar, ldar, b + j0, ldb, beta, c + j0, ldc);
  }
}

// N <= 4 with plain A (e.g. a matrix times a few vectors): C(i, j) = dot(A row i, column j of
// op(B)), i.e. the small-M kernel with the roles swapped and C addressed transposed.
void sgemm_small_n(const SgemmKernels& K, bool tb, int64_t m, int64_t n, int64_t k, float alpha,
                   const float* a, int64_t lda, const float* b, int64_t ldb, float beta, float* c,
                   int64_t ldc) {
  const float* bc = b;
  int64_t ldbc = ldb;
  if (!tb) {
    float* s = tls_a.get(size_t(n * k));
    for (int64_t p = 0; p < k; ++p)
      for (int64_t j = 0; j < n; ++j) s[j * k + p] = b[p * ldb + j];
    bc = s;
    ldbc = k;
  }
  const bool par = 2.0 * double(m) * double(n) * double(k) >= kParallelFlops;
  constexpr int64_t IC = 64;
  const int64_t nch = ceil_div(m, IC);
#pragma omp parallel for schedule(dynamic) if (par)
  for (int64_t ch = 0; ch < nch; ++ch) {
    const int64_t i0 = ch * IC;
    K.small_t(int(n), std::min(IC, m - i0), k, alpha, bc, ldbc, a + i0 * lda, lda, beta, c + i0 * ldc, 1, ldc);
  }
}

void sgemm(Isa isa, bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha, const float* a,
           int64_t lda, const float* b, int64_t ldb, float beta, float* c, int64_t ldc) {
  PUP_CHECK(m >= 0 && n >= 0 && k >= 0, "gemm", "sizes: got m ", m, " n ", n, " k ", k, ", expected >= 0");
  if (m == 0 || n == 0) return;
  if (k == 0) {
    for (int64_t i = 0; i < m; ++i) {
      float* ci = c + i * ldc;
      if (beta == 0.f) std::fill(ci, ci + n, 0.f);
      else if (beta != 1.f) for (int64_t j = 0; j < n; ++j) ci[j] *= beta;
    }
    return;
  }
  const SgemmKernels& K = kernels_for(isa);
  if (m <= 4) return sgemm_small_m(K, ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
  if (n <= 4 && !ta) return sgemm_small_n(K, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
  sgemm_packed(K, ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
}

// ---- double -----------------------------------------------------------------------------------

// The f64 path serves gradient checks and small reference computations: a plain blocked loop whose
// inner loop is a contiguous axpy the compiler vectorises (op(B) is materialised row-major first).
void dgemm(bool ta, bool tb, int64_t m, int64_t n, int64_t k, double alpha, const double* a, int64_t lda,
           const double* b, int64_t ldb, double beta, double* c, int64_t ldc) {
  if (m == 0 || n == 0) return;
  for (int64_t i = 0; i < m; ++i) {
    double* ci = c + i * ldc;
    if (beta == 0.0) std::fill(ci, ci + n, 0.0);
    else if (beta != 1.0) for (int64_t j = 0; j < n; ++j) ci[j] *= beta;
  }
  if (k == 0) return;
  std::vector<double> bp;
  const double* bk = b;
  int64_t ldbk = ldb;
  if (tb) {
    bp.resize(size_t(k * n));
    for (int64_t j = 0; j < n; ++j)
      for (int64_t p = 0; p < k; ++p) bp[size_t(p * n + j)] = b[j * ldb + p];
    bk = bp.data();
    ldbk = n;
  }
  constexpr int64_t KB = 256, NB = 1024;
#pragma omp parallel for schedule(static) if (double(m) * double(n) * double(k) > double(1 << 18))
  for (int64_t i = 0; i < m; ++i) {
    double* ci = c + i * ldc;
    for (int64_t p0 = 0; p0 < k; p0 += KB) {
      const int64_t p1 = std::min(k, p0 + KB);
      for (int64_t j0 = 0; j0 < n; j0 += NB) {
        const int64_t j1 = std::min(n, j0 + NB);
        for (int64_t p = p0; p < p1; ++p) {
          const double av = alpha * (ta ? a[p * lda + i] : a[i * lda + p]);
          const double* br = bk + p * ldbk;
          for (int64_t j = j0; j < j1; ++j) ci[j] += av * br[j];
        }
      }
    }
  }
}

}  // namespace

const char* isa_name(Isa isa) {
  switch (isa) {
    case Isa::Auto: return "auto";
    case Isa::Scalar: return "scalar";
    case Isa::Avx2: return "avx2";
    case Isa::Avx512: return "avx512";
  }
  return "?";
}

bool gemm_isa_supported(Isa isa) { return cpu_has(isa); }

void gemm_set_isa(Isa isa) { g_isa.store(int(resolve(isa)), std::memory_order_relaxed); }

Isa gemm_isa() { return current_isa(); }

void gemm_on(Isa isa, bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha, const float* a,
             int64_t lda, const float* b, int64_t ldb, float beta, float* c, int64_t ldc) {
  sgemm(resolve(isa), ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
}

void gemm(bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha, const float* a, int64_t lda,
          const float* b, int64_t ldb, float beta, float* c, int64_t ldc) {
  sgemm(current_isa(), ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
}

void gemm(bool ta, bool tb, int64_t m, int64_t n, int64_t k, double alpha, const double* a,
          int64_t lda, const double* b, int64_t ldb, double beta, double* c, int64_t ldc) {
  dgemm(ta, tb, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
}

}  // namespace pup::kernels
