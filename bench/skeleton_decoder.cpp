// Skeleton decoder at full size (OPT-350M configuration, 24 layers, width 1024) with random
// weights: prefill of the 257 shape tokens and incremental decoding on the KV cache.
//   prefill        one causal pass over the prefix (GEMM-bound)
//   decode_fast    SkeletonDecoderSession::step, ms per token after the prefix (weight-read bound:
//                  ~1.2 GB of f32 weights per token)
//   decode_twin    step_reference, the same step through the tensor ops (for comparison)
//   constrained    rig::decode_skeleton_tokens in its default mode, per token, mask included
// Threads follow OMP_NUM_THREADS.
#include <benchmark/benchmark.h>

#include <chrono>
#include <ctime>
#include <cmath>
#include <memory>

#include "core/pup.h"
#include "nn/skeleton_decoder.h"
#include "rig/skeleton_decode.h"

namespace {

using namespace pup;

constexpr int64_t kTokens = 50;

struct Model {
  nn::ParamRegistry reg{"SkeletonDecoder"};
  nn::SkeletonDecoder dec;
  Tensor prefix;
  Model() {
    nn::SkeletonDecoderConfig cfg = nn::SkeletonDecoderConfig::joint_token();
    dec.declare(reg.scope(""), cfg);
    Generator g(1);
    for (auto& [name, t] : reg.named_parameters()) {
      const bool ln = name.find("layer_norm.weight") != std::string::npos;
      const bool table = name.find("embed") != std::string::npos;
      const double sd = ln ? 0.1 : table ? 1.0 : 1.0 / std::sqrt(double(t.size(-1)));
      copy_into(t, normal(t.shape(), ln ? 1.0 : 0.0, sd, g));
    }
    prefix = normal({cfg.cond_length, cfg.hidden_size}, 0, 1, g);
  }
};

Model& model() {
  static std::unique_ptr<Model> m = std::make_unique<Model>();
  return *m;
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// Process CPU time (all threads): on a shared machine the wall clock also counts waiting for a core.
double cpu_ms() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) * 1e3 + double(ts.tv_nsec) * 1e-6;
}

void BM_Prefill(benchmark::State& state) {
  Model& m = model();
  nn::SkeletonDecoderSession s(m.dec);
  double cpu = 0;
  for (auto _ : state) {
    double c0 = cpu_ms();
    benchmark::DoNotOptimize(s.prefill(m.prefix).data());
    cpu += cpu_ms() - c0;
  }
  state.counters["cpu_ms"] = cpu / double(state.iterations());
}

void decode(benchmark::State& state, bool fast) {
  Model& m = model();
  nn::SkeletonDecoderSession s(m.dec);
  double total_ms = 0, total_cpu = 0;
  int64_t tokens = 0;
  for (auto _ : state) {
    state.PauseTiming();
    std::span<const float> l = s.prefill(m.prefix);
    state.ResumeTiming();
    auto t0 = std::chrono::steady_clock::now();
    double c0 = cpu_ms();
    int64_t tok = 0;
    for (int64_t k = 0; k < kTokens; ++k) {
      l = fast ? s.step(tok) : s.step_reference(tok);
      tok = 3 + int64_t(std::max_element(l.begin() + 3, l.end()) - (l.begin() + 3));
    }
    total_ms += ms_since(t0);
    total_cpu += cpu_ms() - c0;
    tokens += kTokens;
  }
  state.counters["ms_per_token"] = total_ms / double(tokens);
  state.counters["cpu_ms_per_token"] = total_cpu / double(tokens);
}

void BM_DecodeFast(benchmark::State& state) { decode(state, true); }
void BM_DecodeTwin(benchmark::State& state) { decode(state, false); }

void BM_Constrained(benchmark::State& state) {
  Model& m = model();
  nn::SkeletonDecoderSession s(m.dec);
  rig::DecodeOptions o;
  o.max_new_tokens = kTokens;
  double total_ms = 0;
  for (auto _ : state) {
    auto t0 = std::chrono::steady_clock::now();
    rig::DecodeResult r = rig::decode_skeleton_tokens(s, m.prefix, o);
    benchmark::DoNotOptimize(r.tokens.data());
    total_ms += ms_since(t0);
  }
  state.counters["ms_per_token_incl_prefill"] = total_ms / double(state.iterations() * kTokens);
}

}  // namespace

BENCHMARK(BM_Prefill)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK(BM_DecodeFast)->Unit(benchmark::kMillisecond)->Iterations(2);
BENCHMARK(BM_DecodeTwin)->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK(BM_Constrained)->Unit(benchmark::kMillisecond)->Iterations(1);
