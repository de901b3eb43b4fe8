// Attention at the models' shapes: the fused op vs its composite twin (matmul + softmax pieces) vs
// Eigen (scores GEMM, row softmax, weighted-sum GEMM per head). Threads follow OMP_NUM_THREADS.
//   michelangelo_cross: 257 queries over 8192 points, 12 heads of 64 (the shape encoder's pooling)
//   decoder_prefill:    663 causal tokens, 16 heads of 64 (the OPT decoder's full-sequence pass)
//   skin_joint:         8192 points over 70 joints with an additive bias (topology-aware attention)
#include <benchmark/benchmark.h>

#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <Eigen/Dense>

#include "core/pup.h"

namespace {

using namespace pup;

struct Shape4 {
  int64_t b, h, lq, lk, d;
  bool causal, bias;
};

const Shape4 kShapes[] = {
    {1, 12, 257, 8192, 64, false, false},
    {1, 16, 663, 663, 64, true, false},
    {1, 8, 8192, 70, 64, false, true},
};
const char* kNames[] = {"michelangelo_cross", "decoder_prefill", "skin_joint"};

struct Inputs {
  Tensor q, k, v, bias;
};

Inputs make(const Shape4& s) {
  Generator g(1);
  Inputs in;
  in.q = uniform({s.b, s.h, s.lq, s.d}, -1, 1, g);
  in.k = uniform({s.b, s.h, s.lk, s.d}, -1, 1, g);
  in.v = uniform({s.b, s.h, s.lk, s.d}, -1, 1, g);
  if (s.bias) in.bias = uniform({1, s.h, s.lq, s.lk}, -1, 1, g);
  return in;
}

void set_counters(benchmark::State& st, const Shape4& s) {
  double flops = 4.0 * double(s.b * s.h) * double(s.lq) * double(s.lk) * double(s.d);
  st.counters["FLOPS"] = benchmark::Counter(flops, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_fused(benchmark::State& st) {
  const Shape4& s = kShapes[st.range(0)];
  Inputs in = make(s);
  NoGrad ng;
  for (auto _ : st) benchmark::DoNotOptimize(attention(in.q, in.k, in.v, in.bias, Tensor(), Tensor(), s.causal));
  set_counters(st, s);
  st.SetLabel(kNames[st.range(0)]);
}

void BM_composite(benchmark::State& st) {
  const Shape4& s = kShapes[st.range(0)];
  Inputs in = make(s);
  NoGrad ng;
  for (auto _ : st)
    benchmark::DoNotOptimize(attention_reference(in.q, in.k, in.v, in.bias, Tensor(), Tensor(), s.causal));
  set_counters(st, s);
  st.SetLabel(kNames[st.range(0)]);
}

void BM_eigen(benchmark::State& st) {
  const Shape4& s = kShapes[st.range(0)];
  Inputs in = make(s);
  using Mat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const float scale = 1.0f / std::sqrt(float(s.d));
  Mat out(s.lq, s.d);
  for (auto _ : st) {
    for (int64_t bh = 0; bh < s.b * s.h; ++bh) {
      Eigen::Map<const Mat> q(in.q.data<float>() + bh * s.lq * s.d, s.lq, s.d);
      Eigen::Map<const Mat> k(in.k.data<float>() + bh * s.lk * s.d, s.lk, s.d);
      Eigen::Map<const Mat> v(in.v.data<float>() + bh * s.lk * s.d, s.lk, s.d);
      Mat sc = (q * k.transpose()) * scale;
      if (s.bias) sc += Eigen::Map<const Mat>(in.bias.data<float>() + (bh % s.h) * s.lq * s.lk, s.lq, s.lk);
      if (s.causal)
        for (int64_t i = 0; i < s.lq; ++i)
          for (int64_t j = i + 1 + (s.lk - s.lq); j < s.lk; ++j) sc(i, j) = -INFINITY;
      sc = (sc.colwise() - sc.rowwise().maxCoeff()).array().exp();
      sc = sc.array().colwise() / sc.rowwise().sum().array();
      out.noalias() = sc * v;
      benchmark::DoNotOptimize(out.data());
    }
  }
  set_counters(st, s);
  st.SetLabel(kNames[st.range(0)]);
}

BENCHMARK(BM_fused)->DenseRange(0, 2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_composite)->DenseRange(0, 2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_eigen)->DenseRange(0, 2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
