// Surface sampling, float16 rounding as NumPy does it, the Normalization frames and the two stage
// entry points (skeleton and skinning point clouds).
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <omp.h>

#include "core/dtype.h"
#include "core/rng.h"
#include "fixtures.h"
#include "io/safetensors.h"
#include "rig/preprocess.h"
#include "rig/sampling.h"
#include "skeleton/shapes.h"

using namespace pup;
using namespace pup::rig;

namespace {

bool same_bytes(const Tensor& a, const Tensor& b) {
  return a.shape() == b.shape() && a.dtype() == b.dtype() &&
         std::memcmp(a.contiguous().raw_data(), b.contiguous().raw_data(), size_t(a.numel()) * dtype_size(a.dtype())) == 0;
}

template <class F>
auto with_threads(int n, F f) {
  int old = omp_get_max_threads();
  omp_set_num_threads(n);
  auto r = f();
  omp_set_num_threads(old);
  return r;
}

double len(const Vec3d& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

}  // namespace

TEST_CASE("skeleton.sampling: face normals follow the winding and vanish on degenerate faces") {
  std::vector<Vec3> v = {{0, 0, 0}, {2, 0, 0}, {0, 3, 0}, {4, 0, 0}};
  std::vector<Vec3d> n = face_normals(v, {{0, 1, 2}, {0, 2, 1}, {0, 1, 3}, {1, 1, 2}});
  CHECK(n[0] == Vec3d{0, 0, 1});
  CHECK(n[1] == Vec3d{0, 0, -1});
  CHECK(n[2] == Vec3d{0, 0, 0});  // collinear
  CHECK(n[3] == Vec3d{0, 0, 0});  // repeated vertex
  CHECK_THROWS_WITH(face_normals(v, {{0, 1, 4}}), Catch::Contains("[face_normals] triangle 0 vertex index: got 4"));
}

TEST_CASE("skeleton.sampling: face normals of the reference shell equal trimesh's") {
  REQUIRE_SHARED_OR_SKIP("fixtures/watertight_shell");
  auto ex = io::read_safetensors(test::shared_dir() + "/fixtures/watertight_shell/expected.safetensors");
  std::vector<float> vv = ex.tensors.at("shell_vertices").to_vector<float>();
  std::vector<int64_t> ff = ex.tensors.at("shell_faces").to_vector<int64_t>();
  std::vector<Vec3> v(vv.size() / 3);
  for (size_t i = 0; i < v.size(); ++i) v[i] = {vv[3 * i], vv[3 * i + 1], vv[3 * i + 2]};
  std::vector<Tri> f(1000);
  for (size_t i = 0; i < f.size(); ++i) f[i] = {int32_t(ff[3 * i]), int32_t(ff[3 * i + 1]), int32_t(ff[3 * i + 2])};
  std::vector<Vec3d> n = face_normals(v, f);
  std::vector<float> want = ex.tensors.at("shell_face_normals_first1000").to_vector<float>();
  double worst = 0;
  for (size_t i = 0; i < n.size(); ++i)
    for (int a = 0; a < 3; ++a) worst = std::max(worst, std::fabs(n[i][size_t(a)] - want[3 * i + size_t(a)]));
  CHECK(worst < 1e-4);  // the fixture's vertices are stored as f32, trimesh used f64
}

TEST_CASE("skeleton.sampling: area-weighted, inside the faces, never on zero-area faces") {
  // Triangle A (area 1), a zero-area face, triangle B (area 3).
  std::vector<Vec3> v = {{0, 0, 0}, {2, 0, 0}, {0, 1, 0}, {0, 0, 1}, {3, 0, 1}, {0, 2, 1}, {5, 5, 5}};
  std::vector<Tri> f = {{0, 1, 2}, {6, 6, 0}, {3, 4, 5}};
  Generator gen(3);
  SurfaceSamples s = sample_surface(v, f, 20000, gen);
  int a = 0, b = 0, bad = 0;
  double mean_a[3] = {0, 0, 0};
  for (size_t i = 0; i < s.points.size(); ++i) {
    const Vec3d& p = s.points[i];
    if (s.faces[i] == 0) {
      ++a;
      for (int k = 0; k < 3; ++k) mean_a[k] += p[size_t(k)];
      bad += !(p[2] == 0 && p[0] >= 0 && p[1] >= 0 && p[0] / 2 + p[1] <= 1 + 1e-12) || s.normals[i] != Vec3d{0, 0, 1};
    } else if (s.faces[i] == 2) {
      ++b;
      bad += !(p[2] == 1 && p[0] >= 0 && p[1] >= 0 && p[0] / 3 + p[1] / 2 <= 1 + 1e-12) || s.normals[i] != Vec3d{0, 0, 1};
    } else {
      ++bad;
    }
  }
  CHECK(bad == 0);
  CHECK(double(a) / 20000 == Approx(0.25).margin(0.015));
  CHECK(double(b) / 20000 == Approx(0.75).margin(0.015));
  // Uniform in the triangle: the mean is the centroid (2/3, 1/3).
  CHECK(mean_a[0] / a == Approx(2.0 / 3).margin(0.02));
  CHECK(mean_a[1] / a == Approx(1.0 / 3).margin(0.02));
  CHECK(gen.advance(0) == 3 * 20000);  // consumed exactly 3K stream positions
  Generator g2(3);
  CHECK_THROWS_WITH(sample_surface(v, {{6, 6, 0}, {0, 1, 1}}, 10, g2), Catch::Contains("surface area: got 0"));
}

TEST_CASE("skeleton.sampling: the same seed gives the same bytes for 1 and 2 threads") {
  test::Mesh m = test::sphere({0, 0, 0}, 1, 3);
  auto run = [&](uint64_t seed) {
    Generator gen(seed);
    SurfaceSamples s = sample_surface(m.positions, m.triangles, 9000, gen);
    std::vector<double> flat;
    for (size_t i = 0; i < s.points.size(); ++i) {
      flat.insert(flat.end(), s.points[i].begin(), s.points[i].end());
      flat.push_back(s.faces[i]);
    }
    return flat;
  };
  std::vector<double> one = with_threads(1, [&] { return run(11); });
  std::vector<double> two = with_threads(2, [&] { return run(11); });
  CHECK(std::memcmp(one.data(), two.data(), one.size() * 8) == 0);
  CHECK(run(12) != one);
}

TEST_CASE("skeleton.sampling: round_to_f16 rounds straight from double like NumPy") {
  CHECK(round_to_f16(1.0) == 1.0);
  CHECK(round_to_f16(1.0 + 0x1p-11) == 1.0);                      // tie -> even
  CHECK(round_to_f16(1.0 + 3 * 0x1p-11) == 1.0 + 0x1p-9);         // tie -> even (up)
  CHECK(round_to_f16(1.0 + 0x1p-11 + 0x1p-40) == 1.0 + 0x1p-10);  // above the tie: up (via float it would tie)
  CHECK(round_to_f16(-0.1) == -0.0999755859375);
  CHECK(round_to_f16(65504.0) == 65504.0);
  CHECK(round_to_f16(65519.99) == 65504.0);
  CHECK(std::isinf(round_to_f16(65520.0)));
  CHECK(round_to_f16(0x1p-25) == 0.0);                  // half the smallest subnormal: tie -> 0
  CHECK(round_to_f16(3 * 0x1p-25) == 0x1p-23);          // 1.5 steps -> 2
  CHECK(round_to_f16(0x1p-14 - 0x1p-26) == 0x1p-14);    // rounds up into the normals
  // Wherever double -> float is exact, it agrees with the core's f32 -> f16.
  Generator gen(5);
  std::vector<double> x = uniform({4000}, -3000.0, 3000.0, gen, DType::F64).to_vector<double>();
  int bad = 0;
  for (double d : x) {
    float f = float(d * 1e-3);
    bad += round_to_f16(double(f)) != double(f16_to_f32(f32_to_f16(f)));
  }
  CHECK(bad == 0);
}

TEST_CASE("skeleton.sampling: normalize_to_unit_cube in double and in NumPy float16 arithmetic") {
  std::vector<Vec3d> p = {{1, 2, 3}, {3, 6, 7}, {2, 5, 4}};
  Affine t = unit_cube(p, 0.9995);
  CHECK(t.center == Vec3d{2, 4, 5});
  CHECK(t.scale == 0.9995 / 2);
  CHECK_THROWS_WITH(unit_cube({{1, 1, 1}}, 0.9995), Catch::Contains("point spread: got 0"));

  // Half arithmetic, by hand: centre (1, 0.5, 0.25), max |p - c| = 1, scale 0.9995 -> half
  // 0.99951171875 = 1 - 2^-11, so the corners land on +-(1 - 2^-11)(1, 0.5, 0.25).
  std::vector<Vec3d> q = {{0, 0, 0}, {2, 1, 0.5}};
  Affine th = unit_cube_f16(q, 0.9995);
  CHECK(th.center == Vec3d{1, 0.5, 0.25});
  CHECK(th.scale == double(0.9995f));
  const double s16 = 1 - 0x1p-11;
  CHECK(q[1] == Vec3d{s16, s16 / 2, s16 / 4});
  CHECK(q[0] == Vec3d{-s16, -s16 / 2, -s16 / 4});
  // Odd values: every result is a half and within half precision of the double path.
  Generator gen(9);
  std::vector<double> r = uniform({300}, -40.0, 70.0, gen, DType::F64).to_vector<double>();
  std::vector<Vec3d> a(100), b;
  for (size_t i = 0; i < a.size(); ++i)
    for (int k = 0; k < 3; ++k) a[i][size_t(k)] = round_to_f16(r[3 * i + size_t(k)]);
  b = a;
  Affine ta = unit_cube_f16(a, 0.9995), tb = unit_cube(b, 0.9995);
  double worst = 0, biggest = 0;
  for (size_t i = 0; i < a.size(); ++i)
    for (int k = 0; k < 3; ++k) {
      CHECK(round_to_f16(a[i][size_t(k)]) == a[i][size_t(k)]);
      worst = std::max(worst, std::fabs(a[i][size_t(k)] - tb.apply(b[i])[size_t(k)]));
      biggest = std::max(biggest, std::fabs(a[i][size_t(k)]));
    }
  CHECK(worst < 2e-3);
  CHECK(biggest == Approx(0.9995).margin(1e-3));
  CHECK(ta.scale == Approx(tb.scale).epsilon(1e-6));
}

TEST_CASE("skeleton.normalization: frames round-trip and chain as the reference denormalises") {
  Normalization nz;
  nz.to_shell = {{0.5, -2, 3}, 0.37};
  nz.to_cloud = {{0.4, -2.1, 2.9}, 0.41};
  nz.cloud_to_joint = {{0.01, -0.02, 0.003}, 1 / 1.999};
  Vec3d p{1.25, -0.5, 4};
  for (Space a : {Space::Mesh, Space::Shell, Space::Cloud, Space::Joint})
    for (Space b : {Space::Mesh, Space::Shell, Space::Cloud, Space::Joint}) {
      Vec3d q = nz.map(nz.map(p, Space::Mesh, a), a, b);
      Vec3d back = nz.map(q, b, Space::Mesh);
      for (int k = 0; k < 3; ++k) CHECK(back[size_t(k)] == Approx(p[size_t(k)]).margin(1e-12));
    }
  // Joint -> Mesh is the demo's (J * pc_scale + pc_center) / scale + center.
  Vec3d j{0.3, -0.1, 0.45};
  Vec3d m = nz.map(j, Space::Joint, Space::Mesh);
  for (int k = 0; k < 3; ++k)
    CHECK(m[size_t(k)] == Approx((j[size_t(k)] * 1.999 + nz.cloud_to_joint.center[size_t(k)]) / 0.41 +
                                 nz.to_cloud.center[size_t(k)]).margin(1e-12));
  CHECK(nz.map(Vec3d{0.4, -2.1, 2.9}, Space::Mesh, Space::Cloud) == Vec3d{0, 0, 0});
  // Tensors: xyz columns mapped, the rest (normals) copied.
  Tensor t = from_vector<float>({1.25f, -0.5f, 4.0f, 0.0f, 0.0f, 1.0f}, {1, 6});
  Tensor u = nz.map(t, Space::Mesh, Space::Joint);
  Vec3d want = nz.map(p, Space::Mesh, Space::Joint);
  for (int k = 0; k < 3; ++k) CHECK(u.at({0, k}) == Approx(want[size_t(k)]).epsilon(1e-6));
  CHECK(u.at({0, 5}) == 1.0);
  CHECK_THROWS_WITH(nz.map(zeros({3}), Space::Mesh, Space::Joint), Catch::Contains("points shape: got [3]"));
  CHECK_THROWS_WITH(nz.mesh_to_joint_via_vertex_cube(p), Catch::Contains("vertex cube"));
  nz.has_vertex_cube = true;
  nz.to_vertex_cube = {{0, 0, 0}, 2};
  Vec3d vj = nz.mesh_to_joint_via_vertex_cube(p);
  Vec3d vb = nz.joint_to_mesh_via_vertex_cube(vj);
  for (int k = 0; k < 3; ++k) CHECK(vb[size_t(k)] == Approx(p[size_t(k)]).margin(1e-12));
  CHECK(vj[0] == Approx((1.25 * 2 - 0.01) / 1.999).epsilon(1e-12));
}

TEST_CASE("skeleton.preprocess: skeleton input is an f16 cloud in +-0.9995 with unit normals off the surface") {
  // Sphere of radius 2 far from the origin (so the transforms are not identities), 96^3 shell.
  const Vec3 c{3, -1, 5};
  test::Mesh m = test::sphere(c, 2.0f, 3);
  PreprocessOptions o;
  o.num_points = 4096;
  o.resolution = 96;
  o.seed = 4;
  std::vector<float> progress;
  o.progress = [&](float f) { progress.push_back(f); };
  PointCloud pc = prepare_skeleton_input(m, o);
  REQUIRE(pc.points.shape() == Shape{4096, 6});
  REQUIRE(pc.faces.size() == 4096);
  CHECK(std::is_sorted(progress.begin(), progress.end()));
  CHECK(progress.back() == 1.0f);
  const Normalization& nz = pc.normalization;
  CHECK(nz.to_shell.scale == Approx(0.95 / 2).epsilon(1e-3));
  std::vector<float> p = pc.points.to_vector<float>();
  double biggest = 0, worst_normal = 0, worst_f16 = 0;
  int off_surface = 0, outward_ok = 0, inner = 0;
  double level = 2.0 / 96 / nz.to_shell.scale;
  for (size_t i = 0; i < 4096; ++i) {
    Vec3d x{p[6 * i], p[6 * i + 1], p[6 * i + 2]}, n{p[6 * i + 3], p[6 * i + 4], p[6 * i + 5]};
    for (int k = 0; k < 6; ++k) worst_f16 = std::max(worst_f16, std::fabs(p[6 * i + size_t(k)] - round_to_f16(p[6 * i + size_t(k)])));
    for (double v : x) biggest = std::max(biggest, std::fabs(v));
    worst_normal = std::max(worst_normal, std::fabs(len(n) - 1));
    // Back in the mesh frame the point lies on a sheet r +- level, its normal pointing away from r.
    Vec3d w = nz.map(x, Space::Cloud, Space::Mesh);
    Vec3d rel{w[0] - c[0], w[1] - c[1], w[2] - c[2]};
    double r = len(rel);
    off_surface += std::fabs(std::fabs(r - 2.0) - level) > 0.35 * level;
    bool is_outer = r > 2.0;
    inner += !is_outer;
    double radial = (rel[0] * n[0] + rel[1] * n[1] + rel[2] * n[2]) / r;
    outward_ok += is_outer ? radial > 0.9 : radial < -0.9;
  }
  CHECK(worst_f16 == 0);  // every value is a float16
  CHECK(biggest <= 0.9995 + 1e-3);
  CHECK(biggest >= 0.9995 - 1e-3);
  CHECK(worst_normal < 2e-3);
  CHECK(off_surface < 40);  // f16 rounding in the mesh frame (coordinates up to 7) moves points ~2e-3
  CHECK(outward_ok > 4096 - 40);
  CHECK(inner > 1000);  // the inner sheet is sampled too (area-weighted)
  // Joint frame: the cloud spans [-0.5, 0.5] on its longest axis, ~ cloud / 2.
  double jmin = 1, jmax = -1;
  for (size_t i = 0; i < 4096; ++i) {
    Vec3d jp = nz.map(Vec3d{p[6 * i], p[6 * i + 1], p[6 * i + 2]}, Space::Cloud, Space::Joint);
    jmin = std::min({jmin, jp[0], jp[1], jp[2]});
    jmax = std::max({jmax, jp[0], jp[1], jp[2]});
  }
  CHECK(jmin >= -0.5);
  CHECK(jmax <= 0.5);
  CHECK(jmax - jmin > 0.99);
  CHECK(nz.cloud_to_joint.scale == Approx(0.5).epsilon(2e-3));
  // Deterministic: same bytes for 1 and 2 threads; another seed differs.
  Tensor one = with_threads(1, [&] { return prepare_skeleton_input(m, o).points; });
  CHECK(same_bytes(one, pc.points));
  o.seed = 5;
  CHECK(!same_bytes(prepare_skeleton_input(m, o).points, pc.points));
}

TEST_CASE("skeleton.preprocess: skinning input, raw-surface sampling and bad meshes") {
  test::Mesh m = test::merge(test::box({-1, -0.5f, 0}, {1, 0.5f, 0.4f}), test::sphere({0, 0, 1.2f}, 0.3f, 2));
  PreprocessOptions o;
  o.num_points = 2048;
  o.resolution = 64;
  PointCloud pc = prepare_skinning_input(m, o);
  const Normalization& nz = pc.normalization;
  CHECK(nz.to_shell.scale == Approx(2 * 0.9 / 2.0).epsilon(1e-3));  // the skinning scale
  REQUIRE(nz.has_vertex_cube);
  CHECK(nz.to_vertex_cube.scale == Approx(0.9995 / 1.0).epsilon(1e-6));  // longest half-side of the raw vertices
  std::vector<float> p = pc.points.to_vector<float>();
  double biggest = 0, jbig = 0;
  for (size_t i = 0; i < 2048; ++i) {
    Vec3d x{p[6 * i], p[6 * i + 1], p[6 * i + 2]};
    for (double v : x) biggest = std::max(biggest, std::fabs(v));
    for (double v : nz.map(x, Space::Cloud, Space::Joint)) jbig = std::max(jbig, std::fabs(v));
  }
  CHECK(biggest == Approx(0.9995).margin(1e-3));
  CHECK(jbig <= 0.5);
  CHECK(jbig > 0.49);
  // Rig joints go through the vertices' own cube, then the cloud's joint frame.
  Vec3d j = nz.mesh_to_joint_via_vertex_cube({0.5, 0, 0.2});
  Vec3d via = nz.cloud_to_joint.apply(nz.to_vertex_cube.apply({0.5, 0, 0.2}));
  CHECK(j == via);

  // Without the shell the points lie on the mesh itself.
  o.watertight = false;
  o.round_f16 = false;
  PointCloud raw = prepare_skinning_input(m, o);
  std::vector<float> q = raw.points.to_vector<float>();
  int on_box_or_sphere = 0;
  for (size_t i = 0; i < 2048; ++i) {
    Vec3d w = raw.normalization.map(Vec3d{q[6 * i], q[6 * i + 1], q[6 * i + 2]}, Space::Cloud, Space::Mesh);
    bool on_box = (std::fabs(std::fabs(w[0]) - 1) < 1e-5 || std::fabs(std::fabs(w[1]) - 0.5) < 1e-5 ||
                   std::fabs(w[2]) < 1e-5 || std::fabs(w[2] - 0.4) < 1e-5);
    double r = std::sqrt(w[0] * w[0] + w[1] * w[1] + (w[2] - 1.2) * (w[2] - 1.2));
    on_box_or_sphere += on_box || (r < 0.3 + 1e-5 && r > 0.29);
  }
  CHECK(on_box_or_sphere == 2048);

  // Bad meshes: clear errors.
  test::Mesh none = m;
  none.triangles.clear();
  CHECK_THROWS_WITH(prepare_skeleton_input(none, o), Catch::Contains("no triangles"));
  test::Mesh nan = m;
  nan.positions[1][2] = NAN;
  CHECK_THROWS_WITH(prepare_skinning_input(nan, o), Catch::Contains("non-finite"));
  test::Mesh huge = test::box({0, 0, 0}, {1e5f, 1, 1});
  PreprocessOptions h;
  h.num_points = 64;
  h.watertight = false;
  CHECK_THROWS_WITH(prepare_skeleton_input(huge, h), Catch::Contains("round_f16"));
  h.round_f16 = false;
  CHECK(prepare_skeleton_input(huge, h).points.size(0) == 64);
  h.num_points = 0;
  CHECK_THROWS_WITH(prepare_skeleton_input(huge, h), Catch::Contains("num_points: got 0"));
}
