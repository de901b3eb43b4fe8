// Float GEMM: our kernels (each ISA path) vs gemm_naive vs Eigen at the shapes the models run.
// Counters: FLOPS (2 m n k per second) and, for the decode GEMVs, weight bytes read per second.
// The GEMV cases rotate through enough weight copies (>= 256 MB) that every call reads its weights
// from DRAM as a real decode step does; `read_bw` is the STREAM-like read roofline they compare to.
// Threads follow OMP_NUM_THREADS (ours and Eigen both use OpenMP).
#include <benchmark/benchmark.h>
#include <omp.h>

// GCC 12 flags the "undefined" operands inside its own AVX-512 intrinsics once Eigen's kernels
// inline them; nothing in this file is uninitialised.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <Eigen/Dense>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "core/kernels/gemm.h"

namespace {

using pup::kernels::Isa;

struct Case {
  const char* name;
  int64_t m, n, k;
  bool tb;  // B is a [n, k] weight (x W^T), the checkpoint layout
};

const Case kCases[] = {
    {"prefill_257x1024x1024_Wt", 257, 1024, 1024, true},
    {"prefill_257x1024x4096_Wt", 257, 1024, 4096, true},
    {"prefill_257x4096x1024_Wt", 257, 4096, 1024, true},
    {"encoder_8192x768x768_Wt", 8192, 768, 768, true},
    {"encoder_8192x768x768_nn", 8192, 768, 768, false},
    {"decode_1x1024x4096_Wt", 1, 1024, 4096, true},
    {"decode_1x4096x1024_Wt", 1, 4096, 1024, true},
    {"decode_1x4096x1024_nn", 1, 4096, 1024, false},
};

constexpr size_t kColdBytes = size_t(256) << 20;

// 64-byte aligned like Tensor storage, so rows of the weights start on cache lines as in the models.
template <class T>
struct Aligned64 {
  using value_type = T;
  Aligned64() = default;
  template <class U>
  Aligned64(const Aligned64<U>&) {}
  T* allocate(size_t n) {
    return static_cast<T*>(std::aligned_alloc(64, (n * sizeof(T) + 63) / 64 * 64));
  }
  void deallocate(T* p, size_t) { std::free(p); }
  bool operator==(const Aligned64&) const { return true; }
};
using Buf = std::vector<float, Aligned64<float>>;

// Operands of one case; `copies` B matrices when each call must find its weights out of cache.
struct Data {
  Buf a, c;
  std::vector<Buf> b;
  size_t next = 0;
  Data(const Case& cs, bool cold) {
    const size_t bsz = size_t(cs.k * cs.n);
    const size_t copies = cold ? std::max<size_t>(1, kColdBytes / (bsz * sizeof(float))) : 1;
    uint32_t s = 12345;
    auto rnd = [&s] {
      s = s * 1664525u + 1013904223u;
      return float(int32_t(s)) * (1.0f / 2147483648.0f);
    };
    a.resize(size_t(cs.m * cs.k));
    for (float& x : a) x = rnd();
    b.resize(copies);
    for (auto& bb : b) {
      bb.resize(bsz);
      for (float& x : bb) x = rnd();
    }
    c.assign(size_t(cs.m * cs.n), 0.f);
  }
  const float* take_b() {
    const float* p = b[next].data();
    next = (next + 1) % b.size();
    return p;
  }
};

void set_counters(benchmark::State& st, const Case& cs, int64_t rows) {
  st.counters["FLOPS"] = benchmark::Counter(2.0 * double(rows) * double(cs.n) * double(cs.k),
                                            benchmark::Counter::kIsIterationInvariantRate);
  if (cs.m == 1)
    st.counters["W_bytes/s"] = benchmark::Counter(double(cs.n) * double(cs.k) * sizeof(float),
                                                  benchmark::Counter::kIsIterationInvariantRate);
  st.counters["threads"] = omp_get_max_threads();
}

void bm_ours(benchmark::State& st, Case cs, Isa isa) {
  if (!pup::kernels::gemm_isa_supported(isa)) {
    st.SkipWithError("ISA not supported by this CPU");
    return;
  }
  Data d(cs, cs.m == 1);
  const int64_t lda = cs.k, ldb = cs.tb ? cs.k : cs.n;
  for (auto _ : st) {
    pup::kernels::gemm_on(isa, false, cs.tb, cs.m, cs.n, cs.k, 1.f, d.a.data(), lda, d.take_b(), ldb, 0.f,
                          d.c.data(), cs.n);
    benchmark::ClobberMemory();
  }
  set_counters(st, cs, cs.m);
}

// The naive twin is O(m n k) scalar code: big cases run on their first rows only (the rate is per
// flop, so it stays comparable).
void bm_naive(benchmark::State& st, Case cs) {
  Data d(cs, false);
  const int64_t rows = std::min<int64_t>(cs.m, 16);
  const int64_t lda = cs.k, ldb = cs.tb ? cs.k : cs.n;
  for (auto _ : st) {
    pup::kernels::gemm_naive<float>(false, cs.tb, rows, cs.n, cs.k, 1.f, d.a.data(), lda, d.b[0].data(), ldb,
                                    0.f, d.c.data(), cs.n);
    benchmark::ClobberMemory();
  }
  set_counters(st, cs, rows);
}

void bm_eigen(benchmark::State& st, Case cs) {
  using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Data d(cs, cs.m == 1);
  Eigen::setNbThreads(omp_get_max_threads());
  Eigen::Map<const RowMat> A(d.a.data(), cs.m, cs.k);
  Eigen::Map<RowMat> C(d.c.data(), cs.m, cs.n);
  for (auto _ : st) {
    const float* bp = d.take_b();
    if (cs.m == 1) {
      // Eigen's GEMV kernels, which it would also pick at run time for a 1-row product.
      Eigen::Map<const Eigen::RowVectorXf> a(d.a.data(), cs.k);
      Eigen::Map<Eigen::RowVectorXf> c(d.c.data(), cs.n);
      if (cs.tb) c.noalias() = a * Eigen::Map<const RowMat>(bp, cs.n, cs.k).transpose();
      else c.noalias() = a * Eigen::Map<const RowMat>(bp, cs.k, cs.n);
    } else if (cs.tb) {
      C.noalias() = A * Eigen::Map<const RowMat>(bp, cs.n, cs.k).transpose();
    } else {
      C.noalias() = A * Eigen::Map<const RowMat>(bp, cs.k, cs.n);
    }
    benchmark::ClobberMemory();
  }
  set_counters(st, cs, cs.m);
}

// Read bandwidth roofline for the GEMV cases: a vectorisable sum over 256 MB, split over the same
// OpenMP threads. Each thread walks 8 streams at once, as the GEMV walks 8 weight rows: one
// sequential stream per core does not reach the DRAM bandwidth on this machine.
void bm_read_bw(benchmark::State& st) {
  constexpr int kStreams = 8;
  const size_t n = kColdBytes / sizeof(float);
  Buf buf(n);
#pragma omp parallel for schedule(static)
  for (size_t i = 0; i < n; ++i) buf[i] = 1.f;
  float sink = 0.f;
  for (auto _ : st) {
    float total = 0.f;
#pragma omp parallel reduction(+ : total)
    {
      const size_t nt = size_t(omp_get_num_threads()), t = size_t(omp_get_thread_num());
      const size_t len = n / nt / kStreams / 16 * 16;  // floats per stream
      const float* base = buf.data() + t * len * kStreams;
      float s[kStreams][16] = {};
      for (size_t i = 0; i < len; i += 16)
        for (int q = 0; q < kStreams; ++q)
          for (int l = 0; l < 16; ++l) s[q][l] += base[size_t(q) * len + i + size_t(l)];
      for (int q = 0; q < kStreams; ++q)
        for (int l = 0; l < 16; ++l) total += s[q][l];
    }
    sink += total;
    benchmark::DoNotOptimize(sink);
  }
  st.counters["bytes/s"] = benchmark::Counter(double(n / size_t(omp_get_max_threads()) / kStreams / 16 * 16) *
                                                  kStreams * omp_get_max_threads() * sizeof(float),
                                              benchmark::Counter::kIsIterationInvariantRate);
  st.counters["threads"] = omp_get_max_threads();
}

int register_all() {
  const std::pair<Isa, const char*> isas[] = {
      {Isa::Avx512, "avx512"}, {Isa::Avx2, "avx2"}, {Isa::Scalar, "scalar"}};
  for (const Case& cs : kCases) {
    for (auto [isa, nm] : isas) {
      // The scalar path is the portability fallback; timing it on the big shapes only costs time.
      if (isa == Isa::Scalar && cs.m * cs.n * cs.k > (int64_t(1) << 29)) continue;
      benchmark::RegisterBenchmark((std::string("gemm/ours_") + nm + "/" + cs.name).c_str(), bm_ours, cs, isa)
          ->Unit(benchmark::kMillisecond)
          ->UseRealTime();
    }
    benchmark::RegisterBenchmark((std::string("gemm/eigen/") + cs.name).c_str(), bm_eigen, cs)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
    benchmark::RegisterBenchmark((std::string("gemm/naive/") + cs.name).c_str(), bm_naive, cs)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime()
        ->Iterations(2);
  }
  benchmark::RegisterBenchmark("gemm/read_bw_256MB", bm_read_bw)->Unit(benchmark::kMillisecond)->UseRealTime();
  return 0;
}

[[maybe_unused]] const int registered = register_all();

}  // namespace
