// Reduced-precision weights: bf16 / int8 GEMV and GEMM next to our f32 kernels and, when the
// library is present at run time, OpenBLAS (loaded with dlopen, so it is never a build dependency),
// plus a STREAM-like read loop (the decode roofline) and the full-size skeleton decoder (random
// weights) at each precision: prefill, ms per token, bytes read per token and the argmax agreement
// of bf16 / int8 against f32 on the f32 greedy sequence. Threads follow OMP_NUM_THREADS.
// GEMV cases rotate through >= 256 MB of weight copies so every call reads from DRAM.
#include <benchmark/benchmark.h>
#include <dlfcn.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <ctime>
#include <string>
#include <vector>

#include "core/kernels/gemm.h"
#include "core/kernels/gemm_lowp.h"
#include "core/pup.h"
#include "nn/layers.h"
#include "nn/precision.h"
#include "nn/skeleton_decoder.h"

namespace {

using namespace pup;
using kernels::LowpIsa;
using kernels::LowpWeight;
using kernels::WeightFormat;

constexpr size_t kColdBytes = size_t(256) << 20;

struct Shape3 {
  const char* name;
  int64_t m, n, k;  // y[m, n] = x[m, k] W[n, k]^T
};

const Shape3 kShapes[] = {
    {"decode_1x1024x1024", 1, 1024, 1024},   {"decode_1x4096x1024", 1, 4096, 1024},
    {"decode_1x1024x4096", 1, 1024, 4096},   {"prefill_257x1024x1024", 257, 1024, 1024},
    {"prefill_257x1024x4096", 257, 1024, 4096},
};

// 64-byte aligned like Tensor storage: rows of a weight then start on cache lines as in the models
// (std::vector's 16-byte alignment splits lines and costs the f32 GEMV ~30 %).
template <class T>
struct CacheAligned {
  using value_type = T;
  CacheAligned() = default;
  template <class U>
  CacheAligned(const CacheAligned<U>&) {}
  T* allocate(size_t n) { return static_cast<T*>(std::aligned_alloc(64, (n * sizeof(T) + 63) / 64 * 64)); }
  void deallocate(T* p, size_t) { std::free(p); }
  bool operator==(const CacheAligned&) const { return true; }
};
using Floats = std::vector<float, CacheAligned<float>>;

Floats randoms(size_t n, uint32_t seed) {
  Floats v(n);
  for (float& x : v) {
    seed = seed * 1664525u + 1013904223u;
    x = float(int32_t(seed)) * (1.0f / 2147483648.0f);
  }
  return v;
}

size_t copies_for(const Shape3& s, size_t bytes_per_weight) {
  return s.m == 1 ? std::max<size_t>(1, kColdBytes / (size_t(s.n * s.k) * bytes_per_weight)) : 1;
}

void counters(benchmark::State& st, const Shape3& s, double weight_bytes) {
  st.counters["FLOPS"] = benchmark::Counter(2.0 * double(s.m * s.n * s.k), benchmark::Counter::kIsIterationInvariantRate);
  st.counters["W_bytes/s"] = benchmark::Counter(weight_bytes, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["threads"] = omp_get_max_threads();
}

void bm_f32(benchmark::State& st, Shape3 s) {
  const size_t nc = copies_for(s, 4);
  std::vector<Floats> w;
  for (size_t c = 0; c < nc; ++c) w.push_back(randoms(size_t(s.n * s.k), uint32_t(c + 1)));
  const Floats x = randoms(size_t(s.m * s.k), 99);
  Floats y(size_t(s.m * s.n));
  size_t i = 0;
  for (auto _ : st) {
    kernels::gemm(false, true, s.m, s.n, s.k, 1.f, x.data(), s.k, w[i].data(), s.k, 0.f, y.data(), s.n);
    i = (i + 1) % nc;
    benchmark::ClobberMemory();
  }
  counters(st, s, double(s.n * s.k) * 4);
}

// xmode < 0: the process default (PUP_LOWP_X); else the LowpX value forced for this case.
void bm_lowp(benchmark::State& st, Shape3 s, WeightFormat f, LowpIsa isa, int xmode = -1) {
  if (!kernels::lowp_isa_supported(isa)) {
    st.SkipWithError("ISA not supported by this CPU");
    return;
  }
  const size_t nc = copies_for(s, f == WeightFormat::BF16 ? 2 : 1);
  std::vector<std::unique_ptr<LowpWeight>> w;
  for (size_t c = 0; c < nc; ++c) {
    const Floats src = randoms(size_t(s.n * s.k), uint32_t(c + 1));
    w.push_back(std::make_unique<LowpWeight>(f, src.data(), s.n, s.k, s.k));
  }
  const Floats x = randoms(size_t(s.m * s.k), 99);
  Floats y(size_t(s.m * s.n));
  size_t i = 0;
  for (auto _ : st) {
    if (xmode < 0) kernels::gemm_lowp_on(isa, s.m, x.data(), s.k, *w[i], 0.f, y.data(), s.n);
    else kernels::gemm_lowp_on(isa, kernels::LowpX(xmode), s.m, x.data(), s.k, *w[i], 0.f, y.data(), s.n);
    i = (i + 1) % nc;
    benchmark::ClobberMemory();
  }
  counters(st, s, double(w[0]->bytes()));
}

// ---- OpenBLAS through dlopen --------------------------------------------------------------------

using SgemmFn = void (*)(int, int, int, int, int, int, float, const float*, int, const float*, int, float, float*,
                         int);
using SgemvFn = void (*)(int, int, int, int, float, const float*, int, const float*, int, float, float*, int);
using SetThreadsFn = void (*)(int);

struct OpenBlas {
  void* h = nullptr;
  SgemmFn sgemm = nullptr;
  SgemvFn sgemv = nullptr;
  SetThreadsFn set_threads = nullptr;
  OpenBlas() {
    for (const char* name : {"libopenblas.so.0", "libopenblas.so", "libopenblasp.so.0", "libopenblaso.so.0"}) {
      h = dlopen(name, RTLD_NOW | RTLD_LOCAL);
      if (h) break;
    }
    if (!h) return;
    sgemm = reinterpret_cast<SgemmFn>(dlsym(h, "cblas_sgemm"));
    sgemv = reinterpret_cast<SgemvFn>(dlsym(h, "cblas_sgemv"));
    set_threads = reinterpret_cast<SetThreadsFn>(dlsym(h, "openblas_set_num_threads"));
  }
  bool ok() const { return sgemm && sgemv; }
};

OpenBlas& openblas() {
  static OpenBlas b;
  return b;
}

constexpr int kRowMajor = 101, kNoTrans = 111, kTrans = 112;

// use_gemv: cblas_sgemv for the 1-row case (what a careful caller would pick); else cblas_sgemm.
void bm_openblas(benchmark::State& st, Shape3 s, bool use_gemv) {
  OpenBlas& b = openblas();
  if (!b.ok()) {
    st.SkipWithError("libopenblas not found");
    return;
  }
  if (b.set_threads) b.set_threads(omp_get_max_threads());
  const size_t nc = copies_for(s, 4);
  std::vector<Floats> w;
  for (size_t c = 0; c < nc; ++c) w.push_back(randoms(size_t(s.n * s.k), uint32_t(c + 1)));
  const Floats x = randoms(size_t(s.m * s.k), 99);
  Floats y(size_t(s.m * s.n));
  size_t i = 0;
  for (auto _ : st) {
    if (use_gemv)
      b.sgemv(kRowMajor, kNoTrans, int(s.n), int(s.k), 1.f, w[i].data(), int(s.k), x.data(), 1, 0.f, y.data(), 1);
    else
      b.sgemm(kRowMajor, kNoTrans, kTrans, int(s.m), int(s.n), int(s.k), 1.f, x.data(), int(s.k), w[i].data(),
              int(s.k), 0.f, y.data(), int(s.n));
    i = (i + 1) % nc;
    benchmark::ClobberMemory();
  }
  counters(st, s, double(s.n * s.k) * 4);
}

// ---- STREAM-like read ---------------------------------------------------------------------------

// Sum of 512 MB of floats in 64 contiguous blocks shared out over the threads, each block one
// sequential stream into 4 x 16 independent lanes. (Interleaving several streams a power of two
// apart inside a block measured 2x slower here, which would flatter every roofline ratio.)
void bm_stream_read(benchmark::State& st) {
  const size_t n = (size_t(512) << 20) / sizeof(float);
  float* buf = static_cast<float*>(std::aligned_alloc(64, n * sizeof(float)));
#pragma omp parallel for schedule(static)
  for (size_t i = 0; i < n; ++i) buf[i] = float(i & 7);
  double sink = 0;
  for (auto _ : st) {
    double total = 0;
#pragma omp parallel for schedule(static) reduction(+ : total)
    for (int64_t blk = 0; blk < 64; ++blk) {
      const size_t len = n / 64;
      const float* base = buf + size_t(blk) * len;
      float acc[4][16] = {};
      for (size_t i = 0; i < len; i += 64)
        for (int q = 0; q < 4; ++q)
          for (int l = 0; l < 16; ++l) acc[q][l] += base[i + size_t(q) * 16 + size_t(l)];
      for (int q = 0; q < 4; ++q)
        for (int l = 0; l < 16; ++l) total += acc[q][l];
    }
    sink += total;
    benchmark::DoNotOptimize(sink);
  }
  std::free(buf);
  st.counters["bytes/s"] = benchmark::Counter(double(n) * sizeof(float), benchmark::Counter::kIsIterationInvariantRate);
  st.counters["threads"] = omp_get_max_threads();
}

// ---- full-size decoder --------------------------------------------------------------------------

constexpr int64_t kTokens = 24;

struct Decoder {
  nn::ParamRegistry reg{"SkeletonDecoder"};
  nn::SkeletonDecoder dec;
  Tensor prefix;
  std::vector<int64_t> greedy;              // f32 greedy tokens fed after the prefix
  std::vector<std::vector<float>> logits;   // f32 logits after the prefix and after each fed token
  std::vector<float> fast_first;            // f32 step() logits of the first fed token
  Decoder() {
    const nn::SkeletonDecoderConfig cfg = nn::SkeletonDecoderConfig::joint_token();
    dec.declare(reg.scope(""), cfg);
    Generator g(3);
    for (auto& [name, t] : reg.named_parameters()) {
      const bool ln = name.find("layer_norm.weight") != std::string::npos;
      const bool table = name.find("embed") != std::string::npos;
      const double sd = ln ? 0.1 : table ? 1.0 : 1.0 / std::sqrt(double(t.size(-1)));
      copy_into(t, normal(t.shape(), ln ? 1.0 : 0.0, sd, g));
    }
    prefix = normal({cfg.cond_length, cfg.hidden_size}, 0, 1, g);
  }
};

Decoder& decoder() {
  static std::unique_ptr<Decoder> d = std::make_unique<Decoder>();
  return *d;
}

// Process CPU time (all threads): on a shared machine the wall clock also counts waiting for a core.
double cpu_ms() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) * 1e3 + double(ts.tv_nsec) * 1e-6;
}

int64_t argmax3(std::span<const float> l) {
  return 3 + int64_t(std::max_element(l.begin() + 3, l.end()) - (l.begin() + 3));
}

// Weights streamed per decoded token at precision p, plus the KV cache read at the mean length.
double bytes_per_token(const Decoder& d, nn::Precision p, double mean_len) {
  const nn::SkeletonDecoderConfig& c = d.dec.config();
  const double H = double(c.hidden_size), F = double(c.ffn_dim), L = double(c.num_layers);
  const double per_layer = (4 * H * H + 2 * H * F) * double(nn::precision_bytes(p)) + (4 * H + 2 * F) * 4;
  const double head = double(c.vocab_size()) * H * 4;  // tied embedding, f32
  const double cache = 2 * L * mean_len * H * 4;
  return L * per_layer + head + cache;
}

// fast: SkeletonDecoderSession::step; else step_reference, which goes through Linear and therefore
// always uses the packed copies. step() uses them only once nn/skeleton_decoder.cpp routes its
// projections through Linear::apply; a reduced-precision fast case whose first logits equal the f32
// ones reports that instead of a misleading time.
void bm_decode(benchmark::State& st, nn::Precision p, bool fast) {
  Decoder& d = decoder();
  nn::set_precision(d.reg, p);
  nn::SkeletonDecoderSession s(d.dec);
  const bool record = p == nn::Precision::F32 && !fast && d.greedy.empty();
  double ms = 0, prefill_ms = 0, cpu = 0, prefill_cpu = 0;
  int64_t tokens = 0, agree = 0, compared = 0;
  for (auto _ : st) {
    auto t0 = std::chrono::steady_clock::now();
    double c0 = cpu_ms();
    std::span<const float> l = s.prefill(d.prefix);
    prefill_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    prefill_cpu += cpu_ms() - c0;
    if (record) d.logits.emplace_back(l.begin(), l.end());
    else if (!d.greedy.empty()) {
      agree += argmax3(l) == d.greedy[0];
      ++compared;
    }
    t0 = std::chrono::steady_clock::now();
    c0 = cpu_ms();
    for (int64_t k = 0; k < kTokens; ++k) {
      // Teacher-forced on the f32 greedy sequence, so one early disagreement does not decide the rest.
      const int64_t tok = record ? argmax3(l) : d.greedy.empty() ? argmax3(l) : d.greedy[size_t(k)];
      if (record) d.greedy.push_back(tok);
      l = fast ? s.step(tok) : s.step_reference(tok);
      if (fast && k == 0) {
        if (p == nn::Precision::F32) d.fast_first.assign(l.begin(), l.end());
        else if (std::equal(l.begin(), l.end(), d.fast_first.begin(), d.fast_first.end())) {
          st.SkipWithError("step() ignores the packed weights (decoder not routed through Linear::apply)");
          nn::set_precision(d.reg, nn::Precision::F32);
          return;
        }
      }
      if (record) d.logits.emplace_back(l.begin(), l.end());
      else if (!d.greedy.empty() && size_t(k + 1) < d.greedy.size()) {
        agree += argmax3(l) == d.greedy[size_t(k + 1)];
        ++compared;
      }
    }
    ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    cpu += cpu_ms() - c0;
    tokens += kTokens;
  }
  const double mean_len = double(d.dec.config().cond_length) + double(kTokens) / 2;
  st.counters["ms_per_token"] = ms / double(tokens);
  st.counters["prefill_ms"] = prefill_ms / double(st.iterations());
  st.counters["cpu_ms_per_token"] = cpu / double(tokens);
  st.counters["prefill_cpu_ms"] = prefill_cpu / double(st.iterations());
  st.counters["bytes_per_token"] = bytes_per_token(d, p, mean_len);
  if (compared > 0) st.counters["agree_pct"] = 100.0 * double(agree) / double(compared);
  st.counters["threads"] = omp_get_max_threads();
  nn::set_precision(d.reg, nn::Precision::F32);
}

int register_all() {
  const std::pair<LowpIsa, const char*> isas[] = {
      {LowpIsa::Avx512, "avx512"}, {LowpIsa::Avx512Bf16, "avx512bf16"}, {LowpIsa::Avx2, "avx2"}};
  benchmark::RegisterBenchmark("lowp/stream_read_512MB", bm_stream_read)->Unit(benchmark::kMillisecond)->UseRealTime();
  for (const Shape3& s : kShapes) {
    const std::string tail = std::string("/") + s.name;
    benchmark::RegisterBenchmark(("lowp/f32_ours" + tail).c_str(), bm_f32, s)->Unit(benchmark::kMillisecond)->UseRealTime();
    for (auto [isa, nm] : isas) {
      // The m > 4 path widens into the f32 GEMM, the same on every ISA without AVX512_BF16.
      if (isa == LowpIsa::Avx2 && s.m > 1) continue;
      benchmark::RegisterBenchmark(("lowp/bf16_" + std::string(nm) + tail).c_str(), bm_lowp, s, WeightFormat::BF16, isa, -1)
          ->Unit(benchmark::kMillisecond)
          ->UseRealTime();
      if (isa == LowpIsa::Avx512Bf16)  // both views of x, whatever PUP_LOWP_X says
        for (kernels::LowpX xm : {kernels::LowpX::Round, kernels::LowpX::Split})
          benchmark::RegisterBenchmark(("lowp/bf16_" + std::string(nm) + "_" + kernels::lowp_x_name(xm) + tail).c_str(),
                                       bm_lowp, s, WeightFormat::BF16, isa, int(xm))
              ->Unit(benchmark::kMillisecond)
              ->UseRealTime();
      if (isa != LowpIsa::Avx512Bf16)
        benchmark::RegisterBenchmark(("lowp/int8_" + std::string(nm) + tail).c_str(), bm_lowp, s, WeightFormat::INT8, isa,
                                     -1)
            ->Unit(benchmark::kMillisecond)
            ->UseRealTime();
    }
    benchmark::RegisterBenchmark(("lowp/openblas_sgemm" + tail).c_str(), bm_openblas, s, false)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
    if (s.m == 1)
      benchmark::RegisterBenchmark(("lowp/openblas_sgemv" + tail).c_str(), bm_openblas, s, true)
          ->Unit(benchmark::kMillisecond)
          ->UseRealTime();
  }
  // Order matters: the f32 reference run records the greedy sequence the others are compared to.
  benchmark::RegisterBenchmark("decoder/f32_reference", bm_decode, nn::Precision::F32, false)
      ->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
  benchmark::RegisterBenchmark("decoder/f32_fast", bm_decode, nn::Precision::F32, true)
      ->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
  benchmark::RegisterBenchmark("decoder/bf16_reference", bm_decode, nn::Precision::BF16, false)
      ->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
  benchmark::RegisterBenchmark("decoder/int8_reference", bm_decode, nn::Precision::INT8, false)
      ->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
  benchmark::RegisterBenchmark("decoder/bf16_fast", bm_decode, nn::Precision::BF16, true)
      ->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
  benchmark::RegisterBenchmark("decoder/int8_fast", bm_decode, nn::Precision::INT8, true)
      ->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
  return 0;
}

[[maybe_unused]] const int registered = register_all();

}  // namespace
