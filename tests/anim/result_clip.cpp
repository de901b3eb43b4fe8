// The optimiser's result as a clip on the rig's own skeleton in asset units: the clip must skin
// the asset mesh exactly where the reference's normalised FK + LBS puts it (un-normalised), and
// survive a GLB round trip through our writer and reader.
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>
#include <random>

#include <unistd.h>

#include "anim/kinematics.h"
#include "anim/result_clip.h"
#include "core/pup.h"
#include "io/gltf.h"
#include "rig/animation.h"
#include "rig/mesh.h"

using namespace pup;

namespace {

struct Synth {
  anim::Kinematics kin;
  anim::Normalization norm;
  Tensor verts_n;  // [V, 3] normalised
  Tensor weights;  // [V, J]
  anim::AnimationResult res;
  std::vector<rig::Vec3> verts_asset;
};

// A 5-joint tree whose indices are not parents-first (the root is joint 2), random unit local
// quaternions, root rotation and translation, an off-origin normalisation.
Synth make_synth(int64_t T = 4) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  Synth s;
  const std::vector<int32_t> parents = {2, 0, -1, 2, 3};
  const int32_t J = 5;
  std::vector<double> joints = {0.1, 0.2, 0.0, 0.15, 0.4, 0.05, 0.0, 0.0, 0.0, -0.1, -0.2, 0.0, -0.2, -0.4, 0.1};
  s.kin = anim::make_kinematics(parents, from_vector<double>(joints, {J, 3}, DType::F64));
  s.norm.center = {0.3, -1.0, 2.0};
  s.norm.scale = 0.25;
  const int64_t V = 40;
  std::vector<double> v(size_t(V * 3)), w(size_t(V * J), 0.0);
  for (auto& x : v) x = 0.4 * u(rng);
  for (int64_t i = 0; i < V; ++i) {
    double sum = 0;
    for (int32_t j = 0; j < J; ++j) {
      double x = std::max(0.0, u(rng));
      w[size_t(i * J + j)] = x;
      sum += x;
    }
    if (sum == 0) w[size_t(i * J + i % J)] = sum = 1;
    for (int32_t j = 0; j < J; ++j) w[size_t(i * J + j)] /= sum;
  }
  s.verts_n = from_vector<double>(v, {V, 3}, DType::F64);
  s.weights = from_vector<double>(w, {V, J}, DType::F64);
  for (int64_t i = 0; i < V; ++i) {
    rig::Vec3 a;
    for (int k = 0; k < 3; ++k) a[size_t(k)] = float(v[size_t(i * 3 + k)] / s.norm.scale + s.norm.center[size_t(k)]);
    s.verts_asset.push_back(a);
  }
  std::vector<double> lq(size_t(T * J * 4)), rq(size_t(T * 4)), rt(size_t(T * 3));
  auto unit = [&](double* q, double amount) {
    double n = 0;
    for (int k = 0; k < 3; ++k) {
      q[k] = amount * u(rng);
      n += q[k] * q[k];
    }
    q[3] = 1;
    n = std::sqrt(n + 1);
    for (int k = 0; k < 4; ++k) q[k] /= n;
  };
  for (int64_t t = 0; t < T; ++t) {
    for (int32_t j = 0; j < J; ++j) unit(lq.data() + (t * J + j) * 4, t == 0 ? 0.0 : 0.6);
    unit(rq.data() + t * 4, t == 0 ? 0.0 : 0.5);
    for (int k = 0; k < 3; ++k) rt[size_t(t * 3 + k)] = t == 0 ? 0.0 : 0.2 * u(rng);
  }
  s.res.local_quats = from_vector<double>(lq, {T, J, 4}, DType::F64);
  s.res.root_quats = from_vector<double>(rq, {T, 4}, DType::F64);
  s.res.root_trans = from_vector<double>(rt, {T, 3}, DType::F64);
  return s;
}

// Reference LBS in the normalised frame, mapped to asset units: [T][V].
std::vector<std::vector<rig::Vec3>> reference_asset_vertices(const Synth& s, const anim::AnimationResult& r) {
  Tensor G = anim::joint_transforms(s.kin, r.local_quats.to(DType::F64), r.root_quats.to(DType::F64),
                                    r.root_trans.to(DType::F64));
  Tensor P = anim::linear_blend_skinning(G, anim::bind_matrices_inv(s.kin, DType::F64), s.weights, s.verts_n);
  std::vector<double> p = P.to_vector<double>();
  const int64_t T = P.size(0), V = P.size(1);
  std::vector<std::vector<rig::Vec3>> out(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t)
    for (int64_t i = 0; i < V; ++i) {
      rig::Vec3 a;
      for (int k = 0; k < 3; ++k)
        a[size_t(k)] = float(p[size_t((t * V + i) * 3 + k)] / s.norm.scale + s.norm.center[size_t(k)]);
      out[size_t(t)].push_back(a);
    }
  return out;
}

// Clip-order skeleton, weights and the order that maps clip joints to Kinematics joints.
struct Exported {
  std::vector<int32_t> order;
  rig::Skeleton skel;
  rig::SkinWeights w;
};

Exported export_rig(const Synth& s) {
  Exported e;
  rig::Skeleton unsorted = anim::kinematics_skeleton(s.kin, s.norm);
  e.skel = rig::sort_parents_first(unsorted, &e.order);
  const int32_t J = s.kin.num_joints();
  e.w.num_vertices = s.weights.size(0);
  e.w.num_joints = J;
  std::vector<double> w = s.weights.to_vector<double>();
  e.w.w.resize(w.size());
  for (int64_t v = 0; v < e.w.num_vertices; ++v)
    for (int32_t i = 0; i < J; ++i) e.w.at(v, i) = float(w[size_t(v * J + e.order[size_t(i)])]);
  return e;
}

double max_dist(const std::vector<rig::Vec3>& a, const std::vector<rig::Vec3>& b) {
  REQUIRE(a.size() == b.size());
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i)
    for (int k = 0; k < 3; ++k) m = std::max(m, double(std::abs(a[i][size_t(k)] - b[i][size_t(k)])));
  return m;
}

}  // namespace

TEST_CASE("anim.result_clip: the clip skins the asset mesh like the normalised reference LBS") {
  Synth s = make_synth();
  Exported e = export_rig(s);
  REQUIRE(e.order[0] == 2);  // the root comes first in the exported skeleton
  rig::AnimationClip c = anim::result_to_clip(s.res, s.kin, s.norm, 10.0, e.order);
  rig::validate(c, e.skel, "test");
  CHECK(c.times[1] == Approx(0.1f));
  auto ref = reference_asset_vertices(s, s.res);
  double worst = 0;
  for (int32_t t = 0; t < c.num_frames(); ++t) {
    auto got = rig::skin_vertices(s.verts_asset, e.w, rig::skinning_matrices(e.skel, c, t));
    worst = std::max(worst, max_dist(got, ref[size_t(t)]));
  }
  // Asset units are 4x the normalised ones: float32 storage of the clip dominates.
  CHECK(worst < 2e-5);
  // Frame 0 is the rest pose exactly.
  auto rest = rig::skin_vertices(s.verts_asset, e.w, rig::skinning_matrices(e.skel, c, 0));
  CHECK(max_dist(rest, s.verts_asset) < 1e-5);
}

TEST_CASE("anim.result_clip: the root rotation acts about the world origin, not the root joint") {
  Synth s = make_synth(2);
  // A pure 90 degree root rotation about +Y with nothing else: a point at the origin of the
  // normalised frame (the asset's bbox centre) stays where it is.
  std::vector<double> lq(2 * 5 * 4, 0.0);
  for (int i = 0; i < 10; ++i) lq[size_t(i * 4 + 3)] = 1;
  s.res.local_quats = from_vector<double>(lq, {2, 5, 4}, DType::F64);
  s.res.root_quats = from_vector<double>({0, 0, 0, 1, 0, std::sqrt(0.5), 0, std::sqrt(0.5)}, {2, 4}, DType::F64);
  s.res.root_trans = zeros({2, 3}, DType::F64);
  Exported e = export_rig(s);
  rig::AnimationClip c = anim::result_to_clip(s.res, s.kin, s.norm, 10.0, e.order);
  auto M = rig::skinning_matrices(e.skel, c, 1);
  rig::Vec3 centre{float(s.norm.center[0]), float(s.norm.center[1]), float(s.norm.center[2])};
  rig::Vec3 p = rig::transform_point(M[0], centre);
  for (int k = 0; k < 3; ++k) CHECK(p[size_t(k)] == Approx(centre[size_t(k)]).margin(1e-5));
  // And a point one normalised unit along +X goes to -Z (in asset units: 1 / scale = 4).
  rig::Vec3 q = rig::transform_point(M[0], {centre[0] + 4, centre[1], centre[2]});
  CHECK(q[0] == Approx(centre[0]).margin(1e-5));
  CHECK(q[2] == Approx(centre[2] - 4).margin(1e-5));
}

TEST_CASE("anim.result_clip: clip_to_result inverts result_to_clip up to the root split") {
  Synth s = make_synth();
  Exported e = export_rig(s);
  rig::AnimationClip c = anim::result_to_clip(s.res, s.kin, s.norm, 10.0, e.order);
  anim::AnimationResult back = anim::clip_to_result(c, s.kin, s.norm, e.order);
  auto a = reference_asset_vertices(s, s.res), b = reference_asset_vertices(s, back);
  for (size_t t = 0; t < a.size(); ++t) CHECK(max_dist(a[t], b[t]) < 2e-5);
  // Non-root local quaternions come back as they went in (up to sign).
  auto q0 = s.res.local_quats.to_vector<double>(), q1 = back.local_quats.to_vector<double>();
  const int32_t j = 4, T = 4, J = 5;
  for (int32_t t = 0; t < T; ++t) {
    double d = 0;
    for (int k = 0; k < 4; ++k) d += q0[size_t((t * J + j) * 4 + k)] * q1[size_t((t * J + j) * 4 + k)];
    CHECK(std::abs(d) == Approx(1.0).margin(1e-6));
  }
  // A clip that stretches a bone cannot be expressed.
  c.translation(2, 1)[0] += 0.5f;
  CHECK_THROWS_WITH(anim::clip_to_result(c, s.kin, s.norm, e.order), Catch::Contains("rest offset"));
}

TEST_CASE("anim.result_clip: the exported GLB reads back with identical joint transforms per frame") {
  Synth s = make_synth(5);
  Exported e = export_rig(s);
  rig::AnimationClip c = anim::result_to_clip(s.res, s.kin, s.norm, 10.0, e.order);
  rig::Mesh m;
  m.positions = s.verts_asset;
  for (int32_t i = 0; i + 2 < int32_t(m.positions.size()); i += 3) m.triangles.push_back({i, i + 1, i + 2});
  io::GlbWriteOptions o;
  o.animations = {c};
  std::filesystem::path dir = std::filesystem::temp_directory_path() / ("pup_result_clip_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::string path = (dir / "anim.glb").string();
  io::write_glb(path, m, e.skel, e.w, o);
  io::GltfModel g = io::read_gltf(path);
  REQUIRE(g.animations.size() == 1);
  const rig::AnimationClip& rc = g.animations[0];
  REQUIRE(rc.num_frames() == c.num_frames());
  REQUIRE(g.skeleton.num_joints() == e.skel.num_joints());
  double worst = 0;
  for (int32_t t = 0; t < c.num_frames(); ++t) {
    CHECK(rc.times[size_t(t)] == Approx(c.times[size_t(t)]).margin(1e-6));
    auto A = rig::joint_world_transforms(e.skel, c, t), B = rig::joint_world_transforms(g.skeleton, rc, t);
    for (size_t j = 0; j < A.size(); ++j)
      for (int k = 0; k < 16; ++k) worst = std::max(worst, double(std::abs(A[j][size_t(k)] - B[j][size_t(k)])));
  }
  CHECK(worst < 1e-5);
  std::filesystem::remove_all(dir);
}
