// Bone heat on a 10k- and a 100k-vertex figure: a torso and four limbs (separate overlapping
// cylinders, as many game meshes are built) with a 20-joint tree. Counters split the time into
// visibility, factorisation and the per-joint solves. Threads follow OMP_NUM_THREADS.
#include <benchmark/benchmark.h>

#include <cmath>
#include <string>

#include "rig/bone_heat.h"
#include "tests/skin/heat_shapes.h"

namespace {

using pup::rig::Mesh;
using pup::rig::Skeleton;
using pup::rig::Vec3;

struct Figure {
  Mesh mesh;
  Skeleton skeleton;
};

// `detail` scales rings and segments so the vertex count grows with detail^2.
Figure figure(int detail) {
  Figure f;
  const int segs = 8 * detail, rings = 10 * detail;
  pup::test::append(f.mesh, pup::test::cylinder(0.25f, 0.0f, 1.2f, rings, segs));
  Skeleton& s = f.skeleton;
  auto add = [&](const std::string& name, Vec3 p, int32_t parent) {
    s.names.push_back(name);
    s.joints.push_back(p);
    s.parents.push_back(parent);
    return int32_t(s.joints.size()) - 1;
  };
  int32_t root = add("hips", {0, 0.1f, 0}, -1);
  int32_t spine = add("spine", {0, 0.6f, 0}, root);
  int32_t chest = add("chest", {0, 1.0f, 0}, spine);
  add("head", {0, 1.15f, 0}, chest);
  // Limbs along x (arms, from the chest) and hanging below the hips (legs), each 4 joints.
  const float side[2] = {-1, 1};
  for (float sx : side) {
    Mesh arm = pup::test::cylinder(0.08f, 0.0f, 1.0f, rings, segs);
    // Turned to lie along +-x by a rotation (not a reflection), keeping the outward winding.
    for (Vec3& p : arm.positions) p = {sx * (0.2f + p[1]), 1.0f - sx * p[0], p[2]};
    pup::test::append(f.mesh, arm);
    int32_t a = chest;
    for (int k = 0; k < 4; ++k) a = add(std::string(sx < 0 ? "arm_l" : "arm_r").append(std::to_string(k)), {sx * (0.25f + 0.3f * k), 1.0f, 0}, a);
    Mesh leg = pup::test::cylinder(0.1f, -1.2f, 0.1f, rings, segs, false, sx * 0.12f, 0.0f);
    pup::test::append(f.mesh, leg);
    int32_t l = root;
    for (int k = 0; k < 4; ++k) l = add(std::string(sx < 0 ? "leg_l" : "leg_r").append(std::to_string(k)), {sx * 0.12f, 0.0f - 0.38f * k, 0}, l);
  }
  return f;
}

void run(benchmark::State& state, int detail) {
  Figure f = figure(detail);
  pup::rig::BoneHeatReport rep;
  for (auto _ : state) {
    auto w = pup::rig::bone_heat(f.mesh, f.skeleton, {}, &rep);
    benchmark::DoNotOptimize(w.w.data());
  }
  state.counters["vertices"] = double(f.mesh.num_vertices());
  state.counters["joints"] = double(f.skeleton.num_joints());
  state.counters["visibility_s"] = rep.seconds_visibility;
  state.counters["factor_s"] = rep.seconds_factor;
  state.counters["solve_s"] = rep.seconds_solve;
}

// 5 cylinders of (10 d) x (8 d) + 2 vertices: d = 5 -> 10,010, d = 16 -> 102,410.
void BM_bone_heat_10k(benchmark::State& state) { run(state, 5); }
void BM_bone_heat_100k(benchmark::State& state) { run(state, 16); }

BENCHMARK(BM_bone_heat_10k)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_bone_heat_100k)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);

}  // namespace
