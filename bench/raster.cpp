// The differentiable renderer at the optimiser's working size: a 10k-vertex torus (20k faces)
// at 512^2 seen by the reference front camera, RGB (Phong) + soft silhouette. Forward only (no
// graph) and forward + backward of a weighted sum of both images, with 1 and 2 threads and with
// 1 and 4 frames per call (the optimiser renders all frames of a clip in one call). Also the
// kinematics feeding it: fused FK + LBS of 50 frames, 40 joints, 10k vertices, forward + backward.
//   bench_raster --benchmark_filter=forward
#include <benchmark/benchmark.h>

#include <omp.h>

#include <cmath>

#include "anim/kinematics.h"
#include "anim/raster.h"
#include "core/pup.h"

namespace {

using namespace pup;
using namespace pup::anim;

struct Scene {
  Tensor verts, faces, colors, w_rgb, w_sil;
};

// Torus with n x n vertices, major radius 0.32, minor 0.12, tilted towards the camera.
Scene make_scene(int64_t n, int64_t frames, int64_t size) {
  std::vector<float> v;
  std::vector<int64_t> f;
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j) {
      const double a = 2 * M_PI * double(i) / double(n), b = 2 * M_PI * double(j) / double(n);
      const double r = 0.32 + 0.12 * std::cos(b);
      const double x = r * std::cos(a), y = r * std::sin(a), z = 0.12 * std::sin(b);
      v.insert(v.end(), {float(x), float(0.8 * y - 0.6 * z), float(0.6 * y + 0.8 * z)});
      const int64_t p = i * n + j, q = ((i + 1) % n) * n + j, pj = i * n + (j + 1) % n,
                    qj = ((i + 1) % n) * n + (j + 1) % n;
      f.insert(f.end(), {p, q, qj, p, qj, pj});
    }
  Scene s;
  Tensor one = from_vector<float>(v, {n * n, 3});
  std::vector<Tensor> all;
  for (int64_t t = 0; t < frames; ++t) all.push_back(add(one, float(0.01 * double(t))));
  s.verts = stack(all, 0);
  s.faces = from_vector<int64_t>(f, {int64_t(f.size()) / 3, 3});
  Generator g(1);
  s.colors = uniform({n * n, 3}, 0.2, 0.9, g);
  s.w_rgb = uniform({frames, size, size, 3}, -1, 1, g);
  s.w_sil = uniform({frames, size, size}, -1, 1, g);
  return s;
}

constexpr int64_t kSize = 512, kSide = 100;  // 10 000 vertices

void BM_forward(benchmark::State& st) {
  omp_set_num_threads(int(st.range(0)));
  Scene s = make_scene(kSide, st.range(1), kSize);
  Camera cam = named_view("front", kSize);
  NoGrad ng;
  for (auto _ : st) {
    Render r = render(s.verts, s.faces, s.colors, cam);
    benchmark::DoNotOptimize(r.rgb.data<float>());
  }
  st.counters["frames/s"] = benchmark::Counter(double(st.range(1)), benchmark::Counter::kIsIterationInvariantRate);
}

void BM_forward_backward(benchmark::State& st) {
  omp_set_num_threads(int(st.range(0)));
  Scene s = make_scene(kSide, st.range(1), kSize);
  Camera cam = named_view("front", kSize);
  for (auto _ : st) {
    Tensor v = s.verts.detach().requires_grad_();
    Render r = render(v, s.faces, s.colors, cam);
    add(sum(mul(r.rgb, s.w_rgb)), sum(mul(r.silhouette, s.w_sil))).backward();
    benchmark::DoNotOptimize(v.grad().data<float>());
  }
  st.counters["frames/s"] = benchmark::Counter(double(st.range(1)), benchmark::Counter::kIsIterationInvariantRate);
}

void BM_fk_lbs(benchmark::State& st) {
  omp_set_num_threads(int(st.range(0)));
  const int64_t T = 50, J = 40, V = 10000;
  Generator g(2);
  std::vector<int32_t> parents{-1};
  for (int32_t j = 1; j < J; ++j) parents.push_back(int32_t(g.next_u64() % uint64_t(j)));
  Kinematics k = make_kinematics(parents, uniform({J, 3}, -0.5, 0.5, g));
  // Four influences per vertex.
  std::vector<float> w(size_t(V * J), 0.0f);
  for (int64_t v = 0; v < V; ++v)
    for (int i = 0; i < 4; ++i) w[size_t(v * J + int64_t(g.next_u64() % uint64_t(J)))] += 0.25f;
  Tensor weights = from_vector<float>(w, {V, J}), verts = uniform({V, 3}, -0.5, 0.5, g);
  Tensor binv = bind_matrices_inv(k);
  Tensor q0 = uniform({T, J, 4}, -1, 1, g), rq0 = uniform({T, 4}, -1, 1, g), rt0 = uniform({T, 3}, -1, 1, g);
  Tensor cot = uniform({T, V, 3}, -1, 1, g);
  for (auto _ : st) {
    Tensor q = q0.detach().requires_grad_(), rq = rq0.detach().requires_grad_(), rt = rt0.detach().requires_grad_();
    Tensor G = joint_transforms(k, quat_normalize(q), quat_normalize(rq), rt);
    sum(mul(linear_blend_skinning(G, binv, weights, verts), cot)).backward();
    benchmark::DoNotOptimize(q.grad().data<float>());
  }
}

}  // namespace

BENCHMARK(BM_fk_lbs)->ArgNames({"threads"})->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_forward)->ArgNames({"threads", "frames"})->ArgsProduct({{1, 2}, {1, 4}})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_forward_backward)->ArgNames({"threads", "frames"})->ArgsProduct({{1, 2}, {1, 4}})->Unit(benchmark::kMillisecond)->UseRealTime();
