// Skinning network at the official size (random weights), 8192 query points and 70 joint slots
// (40 real): the network after the encoders (depth 1 and 2), a single SkinningBlock, and the
// whole SkinningNetStacked predict (PartField + Michelangelo + network, depth 1). Counters: peak
// RSS during the measured calls (reset through /proc/self/clear_refs) and the thread count.
// Threads follow OMP_NUM_THREADS.
#include <benchmark/benchmark.h>
#include <omp.h>

#include <cmath>
#include <fstream>
#include <memory>
#include <string>

#include "core/pup.h"
#include "nn/skinning_model.h"

namespace {

using namespace pup;

constexpr int64_t kPoints = 8192, kSlots = 70, kJoints = 40;

// Weights of a plausible scale (uniform +-1/sqrt(fan_in)), norm scales 1, biases small; buffers
// (the PointEmbed bases) keep their constructor values.
TensorMap random_weights(const nn::ParamRegistry& reg) {
  Generator gen(1234);
  TensorMap w;
  for (const auto& info : reg.list()) {
    const Shape& s = info.shape;
    const std::string& n = info.name;
    if (info.kind == nn::SlotKind::Buffer) continue;
    const bool is_weight = n.size() > 7 && n.compare(n.size() - 7, 7, ".weight") == 0;
    if (is_weight && s.size() == 1) w[n] = ones(s);
    else if (s.size() >= 2) {
      const double a = 1.0 / std::sqrt(double(shape_numel(s) / s[0]));
      w[n] = uniform(s, -a, a, gen);
    } else w[n] = uniform(s, -0.1, 0.1, gen);
  }
  return w;
}

void bind_random(nn::ParamRegistry& reg) {
  TensorMap w = random_weights(reg);
  // Buffers are absent from `w`; keep them by binding them to their own values.
  for (const auto& [n, t] : reg.state_dict())
    if (!w.count(n)) w[n] = t.contiguous();
  reg.bind(w);
}

struct NetInputs {
  Tensor part, query, bones, shape, valid, dist;
};

NetInputs net_inputs(int64_t part_dim, int64_t dim) {
  Generator g(7);
  NetInputs in;
  in.part = uniform({1, kPoints, part_dim}, -1, 1, g);
  in.query = uniform({1, kPoints, 6}, -0.5, 0.5, g);
  in.bones = zeros({1, kSlots, 6});
  copy_into(narrow(in.bones, 1, 0, kJoints), uniform({1, kJoints, 6}, -0.5, 0.5, g));
  in.shape = uniform({1, 257, dim}, -1, 1, g);
  std::vector<uint8_t> v(size_t(kSlots), 0);
  std::vector<float> d(size_t(kSlots * kSlots), 999.0f);
  for (int64_t i = 0; i < kJoints; ++i) {
    v[size_t(i)] = 1;
    for (int64_t j = 0; j < kJoints; ++j) d[size_t(i * kSlots + j)] = float(std::abs(i - j));  // a chain
  }
  in.valid = from_vector<uint8_t>(v, {1, kSlots}, DType::Bool);
  in.dist = from_vector<float>(d, {1, kSlots, kSlots});
  return in;
}

void reset_peak_rss() {
  std::ofstream f("/proc/self/clear_refs");
  if (f) f << "5";
}

double peak_rss_mb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return 0;
}

template <class F>
void measure(benchmark::State& st, F&& f) {
  NoGrad ng;
  reset_peak_rss();
  for (auto _ : st) benchmark::DoNotOptimize(f());
  st.counters["peak_rss_MB"] = peak_rss_mb();
  st.counters["threads"] = omp_get_max_threads();
}

struct Net {
  nn::ParamRegistry reg{"SkinningNet"};
  nn::SkinningNet net;
  NetInputs in;
  explicit Net(int depth) {
    nn::SkinningConfig c;
    c.depth = depth;
    net.declare(reg.scope(""), c);
    bind_random(reg);
    in = net_inputs(c.part_feature_dim, c.dim);
  }
};

Net& net(int depth) {
  static std::unique_ptr<Net> n1, n2;
  auto& n = depth == 1 ? n1 : n2;
  if (!n) n = std::make_unique<Net>(depth);
  return *n;
}

void BM_skinning_net(benchmark::State& st) {
  Net& n = net(int(st.range(0)));
  measure(st, [&] {
    return n.net.forward(n.in.part, n.in.query, n.in.bones, n.in.shape, n.in.valid, n.in.dist);
  });
}
BENCHMARK(BM_skinning_net)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->Iterations(2);

void BM_skinning_block(benchmark::State& st) {
  Net& n = net(1);
  Generator g(3);
  Tensor P = uniform({1, kPoints, 768}, -1, 1, g), J = uniform({1, kSlots, 768}, -1, 1, g);
  measure(st, [&] { return n.net.blocks[0](P, J, n.in.shape, n.in.valid, n.in.dist).first; });
}
BENCHMARK(BM_skinning_block)->Unit(benchmark::kMillisecond)->Iterations(2);

void BM_skinning_model_predict(benchmark::State& st) {
  static std::unique_ptr<nn::SkinningModel> m;
  if (!m) {
    m = std::make_unique<nn::SkinningModel>();
    bind_random(m->registry);
  }
  NetInputs in = net_inputs(448, 768);
  Generator g(11);
  Tensor pc = uniform({1, kPoints, 6}, -0.9, 0.9, g);
  measure(st, [&] { return m->predict(in.query, pc, in.bones, in.valid, in.dist).weights; });
}
BENCHMARK(BM_skinning_model_predict)->Unit(benchmark::kMillisecond)->Iterations(1);

}  // namespace
