// The animation optimiser at the goal size: a 10k-vertex tube (100 x 100) skinned to a
// 10-joint chain, 50 frames at 512^2 of a known bending motion rendered by our own rasteriser
// (RGB + mask), joint tracks and 1000 vertex tracks from the true motion. BM_optimize runs the
// whole optimiser for N iterations (setup, frame-0 visibility, calibration included) and reports
// s_per_iter (steady-state iterations, from the progress callback's timestamps) and setup_s; the
// goal is 200 iterations < 5 min on 2 cores.
//   bench_animate --benchmark_filter='optimize/5'    (a quick look; optimize/10/1 for 1-thread CPU s)
//   bench_animate --benchmark_filter='optimize/200'  (the goal run, several minutes)
#include <benchmark/benchmark.h>

#include <omp.h>

#include <chrono>
#include <cmath>
#include <ctime>

#include "anim/camera.h"
#include "anim/kinematics.h"
#include "anim/optimize.h"
#include "anim/raster.h"
#include "core/pup.h"

namespace {

using namespace pup;
using namespace pup::anim;

constexpr int64_t kSide = 100, kFrames = 50, kSize = 512, kJoints = 10, kVertTracks = 1000;

struct Problem {
  RiggedMesh rig;
  VideoTargets video;
};

Problem make_problem() {
  Problem p;
  // Tube along Y from -0.45 to 0.45, radius 0.08 (the normalised frame: longest side ~0.9).
  std::vector<float> v;
  std::vector<int64_t> f;
  for (int64_t i = 0; i < kSide; ++i)
    for (int64_t j = 0; j < kSide; ++j) {
      const double y = -0.45 + 0.9 * double(i) / double(kSide - 1), a = 2 * M_PI * double(j) / double(kSide);
      v.insert(v.end(), {float(0.08 * std::cos(a)), float(y), float(0.08 * std::sin(a))});
      if (i + 1 < kSide) {
        const int64_t q = i * kSide + j, r = i * kSide + (j + 1) % kSide;
        f.insert(f.end(), {q, q + kSide, r, r, q + kSide, r + kSide});
      }
    }
  const int64_t V = kSide * kSide;
  std::vector<int32_t> parents(kJoints);
  std::vector<float> joints;
  for (int32_t j = 0; j < kJoints; ++j) {
    parents[size_t(j)] = j - 1;
    joints.insert(joints.end(), {0.0f, float(-0.45 + 0.9 * j / double(kJoints - 1)), 0.0f});
  }
  std::vector<float> w(size_t(V * kJoints));
  for (int64_t i = 0; i < V; ++i) {
    double s = 0;
    for (int32_t j = 0; j < kJoints; ++j) {
      double d = (v[size_t(i * 3 + 1)] - joints[size_t(j * 3 + 1)]) / 0.06;
      s += (w[size_t(i * kJoints + j)] = float(std::exp(-d * d)));
    }
    for (int32_t j = 0; j < kJoints; ++j) w[size_t(i * kJoints + j)] = float(w[size_t(i * kJoints + j)] / s);
  }
  p.rig.vertices = from_vector<float>(v, {V, 3});
  p.rig.faces = from_vector<int64_t>(f, {int64_t(f.size()) / 3, 3});
  p.rig.weights = from_vector<float>(w, {V, kJoints});
  p.rig.kin = make_kinematics(parents, from_vector<float>(joints, {kJoints, 3}));
  std::vector<float> col(size_t(V * 3));
  for (int64_t i = 0; i < V; ++i)
    for (int k = 0; k < 3; ++k) col[size_t(i * 3 + k)] = float(0.5 + 0.4 * std::sin(0.3 * double(i % kSide) + k));
  p.rig.colors = from_vector<float>(col, {V, 3});

  // The true motion: every joint bends about Z by a travelling sine wave, the root sways.
  std::vector<float> lq(size_t(kFrames * kJoints * 4), 0.0f), rt(size_t(kFrames * 3), 0.0f);
  for (int64_t t = 0; t < kFrames; ++t)
    for (int32_t j = 0; j < kJoints; ++j) {
      const double ang = t == 0 ? 0 : 0.15 * std::sin(0.25 * double(t) - 0.5 * j);
      lq[size_t((t * kJoints + j) * 4 + 2)] = float(std::sin(ang / 2));
      lq[size_t((t * kJoints + j) * 4 + 3)] = float(std::cos(ang / 2));
      if (j == 0 && t > 0) rt[size_t(t * 3)] = float(0.05 * std::sin(0.2 * double(t)));
    }
  AnimationResult truth;
  truth.local_quats = from_vector<float>(lq, {kFrames, kJoints, 4});
  truth.root_quats = Tensor();
  std::vector<float> rq(size_t(kFrames * 4), 0.0f);
  for (int64_t t = 0; t < kFrames; ++t) rq[size_t(t * 4 + 3)] = 1;
  truth.root_quats = from_vector<float>(rq, {kFrames, 4});
  truth.root_trans = from_vector<float>(rt, {kFrames, 3});
  auto [pv, pj] = pose_result(p.rig, truth);

  Camera cam = named_view("front", kSize);
  RenderOptions ro;
  Render img;
  {
    NoGrad ng;
    img = render(pv, p.rig.faces, p.rig.colors, cam, ro);
  }
  std::vector<float> sil = img.silhouette.to_vector<float>();
  for (float& s : sil) s = s > 0.5f ? 1.0f : 0.0f;
  p.video.camera = cam;
  p.video.rgb = img.rgb.detach().contiguous();
  p.video.mask = from_vector<float>(sil, {kFrames, kSize, kSize});
  p.video.joint_tracks = project_points(cam, pj).detach().contiguous();
  std::vector<int64_t> ids;
  for (int64_t i = 0; i < kVertTracks; ++i) ids.push_back((i * 7919) % V);
  std::vector<float> all = project_points(cam, pv).to_vector<float>(), vt;
  for (int64_t t = 0; t < kFrames; ++t)
    for (int64_t id : ids) vt.insert(vt.end(), {all[size_t((t * V + id) * 2)], all[size_t((t * V + id) * 2 + 1)]});
  p.video.vert_tracks = from_vector<float>(vt, {kFrames, kVertTracks, 2});
  p.video.vert_track_ids = from_vector<int64_t>(ids, {kVertTracks});
  p.video.fps = 10;
  return p;
}

// Process CPU seconds (all threads): on a shared machine the wall clock mostly measures the load.
double cpu_now() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

void BM_optimize(benchmark::State& st) {
  omp_set_num_threads(int(st.range(1)));
  static Problem p = make_problem();
  double per_iter = 0, setup = 0, loss = 0, cpu_per_iter = 0;
  for (auto _ : st) {
    OptimizeOptions o;
    o.iters = int(st.range(0));
    auto start = std::chrono::steady_clock::now();
    std::chrono::steady_clock::time_point first{};
    int first_iter = -1, last_iter = -1;
    std::chrono::steady_clock::time_point last{};
    double cpu_first = 0, cpu_last = 0;
    o.progress = [&](const OptimizeProgress& pr) {
      auto now = std::chrono::steady_clock::now();
      const double c = cpu_now();
      if (first_iter < 0) first = now, first_iter = pr.iter, cpu_first = c;
      last = now;
      cpu_last = c;
      last_iter = pr.iter;
      return true;
    };
    AnimationResult r = optimize_animation(p.rig, p.video, o);
    loss = r.best_loss;
    setup = std::chrono::duration<double>(first - start).count();
    per_iter = last_iter > first_iter ? std::chrono::duration<double>(last - first).count() / (last_iter - first_iter)
                                      : setup;
    cpu_per_iter = last_iter > first_iter ? (cpu_last - cpu_first) / (last_iter - first_iter) : 0;
  }
  st.counters["s_per_iter"] = per_iter;
  st.counters["cpu_s_per_iter"] = cpu_per_iter;
  st.counters["setup_s"] = setup;
  st.counters["est_200_iters_s"] = setup + 200 * per_iter;
  st.counters["best_loss"] = loss;
}
BENCHMARK(BM_optimize)
    ->Args({5, 2})
    ->Args({5, 1})
    ->Args({10, 1})
    ->Args({200, 2})
    ->Unit(benchmark::kSecond)
    ->Iterations(1)
    ->UseRealTime();

}  // namespace
