// PartField encoder at the official size (random weights): the whole point_features call for 8192
// points and each stage on its own, so a regression shows where it comes from. Counters: peak RSS
// of the process during the measured calls (weights included; reset before each benchmark by
// trimming the tensor cache and the heap, then /proc/self/clear_refs), the thread count, and the
// CPU seconds of all threads per call. Threads follow OMP_NUM_THREADS.
#include <benchmark/benchmark.h>
#include <malloc.h>
#include <sys/resource.h>
#include <omp.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>

#include "core/allocator.h"
#include "core/pup.h"
#include "nn/partfield.h"

namespace {

using namespace pup;

constexpr int64_t kPoints = 8192;

// Weights of a plausible scale (uniform +-1/sqrt(fan_in)), so activations neither vanish nor blow
// up through the norms; norm scales 1, biases small.
std::unique_ptr<nn::PartFieldModel> make_model() {
  auto m = std::make_unique<nn::PartFieldModel>();
  Generator gen(1234);
  TensorMap w;
  for (const auto& [name, t] : m->registry.state_dict()) {
    const Shape& s = t.shape();
    const bool is_weight = name.size() > 7 && name.compare(name.size() - 7, 7, ".weight") == 0;
    if (is_weight && s.size() == 1) {
      w[name] = ones(s);
    } else if (name.find("pos_embed") != std::string::npos) {
      w[name] = uniform(s, -0.03, 0.03, gen);
    } else if (s.size() >= 2) {
      const double fan_in = double(shape_numel(s) / s[0]);
      const double a = 1.0 / std::sqrt(fan_in);
      w[name] = uniform(s, -a, a, gen);
    } else {
      w[name] = uniform(s, -0.1, 0.1, gen);
    }
  }
  m->registry.bind(w);
  return m;
}

nn::PartFieldModel& model() {
  static std::unique_ptr<nn::PartFieldModel> m = make_model();
  return *m;
}

Tensor points() {
  static Tensor p = [] {
    Generator gen(99);
    return uniform({1, kPoints, 6}, -0.5, 0.5, gen);
  }();
  return p;
}

// Cached tensor blocks and freed heap pages go back to the system first, so the peak counts what
// the call itself needs (the allocator's cache then grows again within the call).
void reset_peak_rss() {
  allocator_trim();
  malloc_trim(0);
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

// User + system CPU seconds of all threads so far: on a machine shared with other jobs the wall
// time says little, while CPU time / threads is what an idle machine would take.
double process_cpu_s() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return double(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

template <class F>
void run(benchmark::State& st, F&& f) {
  NoGrad ng;
  model();
  points();
  reset_peak_rss();
  const double c0 = process_cpu_s();
  for (auto _ : st) benchmark::DoNotOptimize(f());
  st.counters["cpu_s_all_threads"] = benchmark::Counter((process_cpu_s() - c0) / double(st.iterations()));
  st.counters["peak_rss_MB"] = peak_rss_mb();
  st.counters["threads"] = omp_get_max_threads();
}

Tensor X() { return mul(narrow(points(), 2, 0, 3), 2.0); }

void bm_point_features(benchmark::State& st) {
  run(st, [] { return model().encoder.point_features(points()); });
}

void bm_pvconv0(benchmark::State& st) {
  Tensor x = X();
  run(st, [&] { return model().encoder.pvconv0(x).out; });
}

void bm_scatter_unet(benchmark::State& st) {
  NoGrad ng;
  Tensor x = X();
  Tensor f0 = model().encoder.pvconv0(x).out;
  run(st, [&] { return model().encoder.unet(model().encoder.scatter(x, f0)); });
}

Tensor unet_out() {
  static Tensor u = [] {
    NoGrad ng;
    Tensor x = X();
    return model().encoder.unet(model().encoder.scatter(x, model().encoder.pvconv0(x).out));
  }();
  return u;
}

void bm_tt_downsample(benchmark::State& st) {
  Tensor u = unet_out();
  run(st, [&] { return model().encoder.triplane_transformer.downsample(u); });
}

void bm_tt_tokens(benchmark::State& st) {
  NoGrad ng;
  Tensor d = model().encoder.triplane_transformer.downsample(unet_out());
  run(st, [&] { return model().encoder.triplane_transformer.tokens(d); });
}

void bm_tt_upsample_mlp_sample(benchmark::State& st) {
  NoGrad ng;
  const auto& tt = model().encoder.triplane_transformer;
  Tensor u = unet_out();
  Tensor tok = tt.tokens(tt.downsample(u));
  Tensor x = X();
  const auto& c = model().encoder.config();
  run(st, [&] {
    Tensor part = add(tt.pixel_mlp(u, c.sdf_channels, c.triplane_dim), tt.upsample(tok, c.sdf_channels, c.triplane_dim));
    return nn::partfield_sample_triplane(part, x);
  });
}

}  // namespace

BENCHMARK(bm_point_features)->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(bm_pvconv0)->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(bm_scatter_unet)->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(bm_tt_downsample)->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(bm_tt_tokens)->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
BENCHMARK(bm_tt_upsample_mlp_sample)->Unit(benchmark::kMillisecond)->Iterations(1)->UseRealTime();
