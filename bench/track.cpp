// The built-in point tracker at the video size: 50 frames at 512^2 of a smooth texture
// drifting and rotating slowly, 1000 seed points (the reference tracks up to 4000 vertices plus
// the joints). Reports the time for the whole video; pyramids are built once per frame.
//   bench_track --benchmark_filter=track
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <vector>

#include "anim/track.h"
#include "core/pup.h"

namespace {

using namespace pup;

constexpr int64_t kFrames = 50, kSize = 512;

Tensor make_video() {
  Tensor g = empty({kFrames, kSize, kSize});
  float* d = g.data<float>();
  for (int64_t t = 0; t < kFrames; ++t) {
    const double a = 0.004 * double(t), ca = std::cos(a), sa = std::sin(a);
    for (int64_t y = 0; y < kSize; ++y)
      for (int64_t x = 0; x < kSize; ++x) {
        const double u = x + 0.5 - 256 - 1.5 * t, v = y + 0.5 - 256 - 0.7 * t;
        const double p = ca * u + sa * v, q = -sa * u + ca * v;
        d[(t * kSize + y) * kSize + x] = float(0.5 + 0.12 * std::sin(0.071 * p + 0.032 * q) +
                                               0.1 * std::sin(-0.05 * p + 0.11 * q + 1.1) +
                                               0.06 * std::sin(0.19 * p - 0.13 * q + 2.0) +
                                               0.04 * std::sin(0.41 * p + 0.24 * q + 2.9) +
                                               0.03 * std::sin(0.52 * p - 0.47 * q + 1.7));
      }
  }
  return g;
}

void BM_track(benchmark::State& state) {
  static Tensor video = make_video();
  const int64_t n = state.range(0);
  std::vector<float> p;
  for (int64_t i = 0; i < n; ++i) {
    p.push_back(float(96 + (i * 37) % 320));
    p.push_back(float(96 + (i * 91) % 320));
  }
  Tensor p0 = from_vector(p, {n, 2});
  double tracked = 0, seconds = 0;
  for (auto _ : state) {
    auto t0 = std::chrono::steady_clock::now();
    anim::Tracks tr = anim::track_points(video, p0);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    benchmark::DoNotOptimize(tr.points.data<float>());
    tracked = 0;
    for (float v : tr.valid.to_vector<float>()) tracked += v;
  }
  state.counters["valid_share"] = tracked / double(n * kFrames);
  state.counters["ms_per_frame"] = 1e3 * seconds / double(state.iterations() * kFrames);
}
BENCHMARK(BM_track)->Arg(24)->Arg(1000)->Arg(4000)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
