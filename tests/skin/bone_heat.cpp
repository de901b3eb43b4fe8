// Bone heat skinning on meshes built in code (smoothness, monotonicity, partition of unity,
// disconnected parts, determinism), its building blocks (cotangent Laplacian, BVH visibility
// against its naive twin), and the artist-rigged assets scored against Blender's numbers.
#include <catch2/catch.hpp>
#include <omp.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <random>
#include <sstream>

#include "fixtures.h"
#include "io/gltf.h"
#include "rig/bone_heat.h"
#include "rig/metrics.h"
#include "skin/heat_shapes.h"

using namespace pup;

namespace {

double row_sum(const rig::SkinWeights& w, int64_t v) {
  double t = 0;
  for (int32_t j = 0; j < w.num_joints; ++j) t += w.at(v, j);
  return t;
}

// Every row sums to 1 and holds no negative or non-finite value.
void check_rows(const rig::SkinWeights& w) {
  int64_t bad = 0;
  for (int64_t v = 0; v < w.num_vertices; ++v) {
    bool ok = std::abs(row_sum(w, v) - 1) < 1e-5;
    for (int32_t j = 0; j < w.num_joints; ++j) ok = ok && std::isfinite(w.at(v, j)) && w.at(v, j) >= 0;
    bad += !ok;
  }
  CHECK(bad == 0);
}

// Mean weight of joint j over each ring of test::cylinder (rings x segments vertices first).
std::vector<double> ring_means(const rig::SkinWeights& w, int rings, int cols, int32_t j, double* spread) {
  std::vector<double> m;
  *spread = 0;
  for (int r = 0; r < rings; ++r) {
    double s = 0, lo = 1e9, hi = -1e9;
    for (int c = 0; c < cols; ++c) {
      double x = w.at(r * cols + c, j);
      s += x;
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
    *spread = std::max(*spread, hi - lo);
    m.push_back(s / cols);
  }
  return m;
}

}  // namespace

TEST_CASE("skin.bone_heat: cotangent Laplacian of a right triangle, zero row sums, positive semidefinite") {
  std::vector<rig::Vec3> p{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  auto L = rig::cotan_laplacian(p, {{0, 1, 2}});
  double K[3][3] = {};
  for (size_t k = 0; k < L.values.size(); ++k) K[L.rows[k]][L.cols[k]] += L.values[k];
  // Right angle at 0 (cot 0: no coupling of 1 and 2), 45 degrees at 1 and 2 (cot 1 -> 1/2).
  CHECK(K[1][2] == Approx(0).margin(1e-12));
  CHECK(K[0][1] == Approx(-0.5));
  CHECK(K[0][2] == Approx(-0.5));
  CHECK(K[0][0] == Approx(1.0));
  for (double a : L.areas) CHECK(a == Approx(1.0 / 6));
  CHECK(L.clamped_triangles == 0);

  // A bumpy closed cylinder: every row sums to 0 and x^T K x >= 0 for random x.
  rig::Mesh m = test::cylinder(0.3f, 0, 1, 8, 9);
  for (size_t i = 0; i < m.positions.size(); ++i) m.positions[i][0] += 0.02f * float(i % 3);
  auto C = rig::cotan_laplacian(m.positions, m.triangles);
  std::vector<double> rows(m.positions.size(), 0);
  for (size_t k = 0; k < C.values.size(); ++k) rows[size_t(C.rows[k])] += C.values[k];
  for (double r : rows) CHECK(std::abs(r) < 1e-9);
  std::mt19937 g(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int t = 0; t < 20; ++t) {
    std::vector<double> x(m.positions.size());
    for (double& e : x) e = u(g);
    double q = 0;
    for (size_t k = 0; k < C.values.size(); ++k) q += x[size_t(C.rows[k])] * C.values[k] * x[size_t(C.cols[k])];
    CHECK(q >= -1e-9);
  }
  // A needle (angle ~0.0006 degrees) is clamped to non-negative weights.
  auto N = rig::cotan_laplacian({{0, 0, 0}, {1, 0, 0}, {0.5f, 1e-5f, 0}}, {{0, 1, 2}});
  CHECK(N.clamped_triangles == 1);
  for (size_t k = 0; k < N.values.size(); ++k)
    if (N.rows[k] != N.cols[k]) CHECK(N.values[k] <= 0);
}

TEST_CASE("skin.bone_heat: BVH segment test agrees with the naive twin") {
  std::mt19937 g(11);
  std::uniform_real_distribution<float> u(-1, 1);
  std::vector<rig::Vec3> p;
  std::vector<rig::Tri> t;
  std::vector<int32_t> groups;
  for (int f = 0; f < 300; ++f) {
    rig::Vec3 c{u(g), u(g), u(g)};
    for (int k = 0; k < 3; ++k) p.push_back({c[0] + 0.1f * u(g), c[1] + 0.1f * u(g), c[2] + 0.1f * u(g)});
    t.push_back({3 * f, 3 * f + 1, 3 * f + 2});
    groups.push_back(f % 3);
  }
  rig::TriangleBvh bvh(p, t, groups);
  int blocked = 0;
  for (int q = 0; q < 2000; ++q) {
    rig::SegmentQuery s;
    s.a = {u(g), u(g), u(g)};
    s.b = {u(g), u(g), u(g)};
    s.t_min = q % 2 ? 0.1 : 0.0;
    s.group = q % 4 == 0 ? 1 : -1;
    s.skip_vertex = q % 5 == 0 ? int32_t(q % 900) : -1;
    s.front_only = q % 3 == 0;
    bool want = rig::segment_blocked_naive(p, t, groups, s);
    blocked += want;
    REQUIRE(bvh.segment_blocked(s) == want);
    REQUIRE(bvh.first_hit(s) == rig::first_hit_naive(p, t, groups, s));
    REQUIRE(bvh.last_hit(s) == rig::last_hit_naive(p, t, groups, s));
    if (want) {
      CHECK(bvh.first_hit(s) >= s.t_min);
      CHECK(bvh.first_hit(s) <= bvh.last_hit(s));
    }
  }
  // Both outcomes occur, so the comparison means something.
  CHECK(blocked > 100);
  CHECK(blocked < 1900);

  // By hand: the unit triangle in z = 0 blocks a segment through (0.2, 0.2) and not one beside it.
  std::vector<rig::Vec3> tp{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  rig::SegmentQuery s;
  s.a = {0.2, 0.2, -1};
  s.b = {0.2, 0.2, 1};
  CHECK(rig::segment_hits_triangle(s, tp[0], tp[1], tp[2]));
  s.t_max = 0.4;  // stops at z = -0.2
  CHECK_FALSE(rig::segment_hits_triangle(s, tp[0], tp[1], tp[2]));
  s.t_max = 1;
  CHECK(rig::segment_triangle_hit(s, tp[0], tp[1], tp[2]) == Approx(0.5));
  // The triangle's normal is +z: a segment coming down from +z meets its front, one going up its back.
  s.front_only = true;
  CHECK_FALSE(rig::segment_hits_triangle(s, tp[0], tp[1], tp[2]));
  std::swap(s.a, s.b);
  CHECK(rig::segment_hits_triangle(s, tp[0], tp[1], tp[2]));
  s.front_only = false;
  s.a = {0.8, 0.8, -1};
  s.b = {0.8, 0.8, 1};
  CHECK_FALSE(rig::segment_hits_triangle(s, tp[0], tp[1], tp[2]));
}

TEST_CASE("skin.bone_heat: bone segments follow the children and extend the leaves") {
  rig::Skeleton s;
  s.names = {"root", "a", "b", "c"};
  s.joints = {{0, 0, 0}, {0, 1, 0}, {1, 0, 0}, {0, 2, 0}};
  s.parents = {-1, 0, 0, 1};
  auto segs = rig::bone_segments(s);
  REQUIRE(segs.size() == 5);  // root -> a, root -> b, a -> c, b leaf, c leaf
  CHECK(segs[0].joint == 0);
  CHECK(segs[1].b == rig::Vec3{1, 0, 0});
  CHECK(segs[3].joint == 2);
  CHECK(segs[3].b[0] == Approx(1.5));  // b continues root -> b by half its length
  CHECK(segs[4].b[1] == Approx(2.5));
  auto only = rig::bone_segments(s, {0, 1, 0, 0});
  REQUIRE(only.size() == 1);
  CHECK(only[0].joint == 1);
  rig::Vec3d q;
  CHECK(rig::point_segment_distance({3, 4, 0}, {0, 0, 0}, {0, 10, 0}, &q) == Approx(3));
  CHECK(q[1] == Approx(4));
  CHECK(rig::point_segment_distance({0, -3, 4}, {0, 0, 0}, {0, 10, 0}, &q) == Approx(5));
}

TEST_CASE("skin.bone_heat: a cylinder with a 3-joint chain gets smooth weights, monotone along the axis") {
  const int rings = 41, segs = 16;
  rig::Mesh m = test::cylinder(0.2f, 0, 2, rings, segs);
  rig::Skeleton s = test::chain({0.1f, 1.0f, 1.9f});
  rig::BoneHeatReport rep;
  rig::SkinWeights w = rig::bone_heat(m, s, {}, &rep);
  REQUIRE(w.num_vertices == m.num_vertices());
  REQUIRE(w.num_joints == 3);
  check_rows(w);
  CHECK(rep.components == 1);
  CHECK(rep.blind_components == 0);
  CHECK(rep.falloff_vertices == 0);
  CHECK(rep.warnings.empty());

  double spread0, spread1, spread2;
  auto w0 = ring_means(w, rings, segs, 0, &spread0);
  auto w1 = ring_means(w, rings, segs, 1, &spread1);
  auto w2 = ring_means(w, rings, segs, 2, &spread2);
  // Rotationally symmetric problem: every ring nearly uniform.
  CHECK(spread0 < 0.02);
  CHECK(spread1 < 0.02);
  CHECK(spread2 < 0.02);
  // Along the side; the last ring is the rim of the flat cap, a corner whose diagonal normals
  // weigh the two bones differently.
  for (int r = 0; r + 2 < rings; ++r) {
    INFO("ring " << r);
    CHECK(w0[size_t(r + 1)] <= w0[size_t(r)] + 1e-4);  // j0 fades going up
    CHECK(w2[size_t(r + 1)] >= w2[size_t(r)] - 1e-4);  // j2 grows going up
    // Smooth: no jump between neighbouring rings (0.05 apart on the axis).
    CHECK(std::abs(w0[size_t(r + 1)] - w0[size_t(r)]) < 0.25);
    CHECK(std::abs(w1[size_t(r + 1)] - w1[size_t(r)]) < 0.25);
  }
  // Each joint owns its own part; the middle joint peaks on its bone (y = 1 .. 1.9).
  CHECK(w0[2] > 0.9);         // y = 0.1
  CHECK(w1[29] > 0.85);       // y = 1.45
  CHECK(w.at(rings * segs + 1, 2) > 0.5f);  // top cap centre, past the chain's end
  CHECK(w.at(rings * segs, 0) > 0.9f);      // bottom cap centre
  size_t peak = size_t(std::max_element(w1.begin(), w1.end()) - w1.begin());
  CHECK(peak >= 20);
  CHECK(peak <= 38);
  // The hand-over happens around the middle joint (y = 1.0, ring 20).
  CHECK(w0[16] > w1[16]);
  CHECK(w1[24] > w0[24]);

  // The side's vertex normals point away from the axis (what the normal-weighted distance uses).
  auto n = rig::vertex_normals(m.positions, m.triangles);
  for (int i = segs; i < (rings - 1) * segs; ++i) {
    const auto& p = m.positions[size_t(i)];
    REQUIRE(n[size_t(i)][0] * p[0] + n[size_t(i)][2] * p[2] > 0.19);
  }

  // The welded answer holds for a file whose seam splits the vertices.
  rig::Mesh split = test::cylinder(0.2f, 0, 2, rings, segs, true);
  rig::SkinWeights ws = rig::bone_heat(split, s);
  double d = 0;
  for (int r = 0; r < rings; ++r)
    for (int c = 0; c <= segs; ++c)
      for (int32_t j = 0; j < 3; ++j)
        d = std::max(d, double(std::abs(ws.at(r * (segs + 1) + c, j) - w.at(r * segs + c % segs, j))));
  CHECK(d < 1e-5);
  // Without welding the seam is a cut: still a valid weighting, through bone_heat on raw arrays.
  rig::SkinWeights raw = rig::bone_heat(split.positions, split.triangles, s);
  check_rows(raw);
}

TEST_CASE("skin.bone_heat: three disconnected parts and stray vertices all get weighted") {
  // Body along y with the chain inside; a box hidden behind the body (+z) whose view of every
  // bone crosses the body's surface; a box above the chain's end; two vertices in no triangle.
  rig::Mesh m = test::cylinder(0.2f, 0, 2, 21, 12);
  test::append(m, test::box({-0.1f, 0.8f, 0.35f}, {0.1f, 1.2f, 0.45f}));
  const int64_t hidden_first = 21 * 12 + 2;
  test::append(m, test::box({-0.15f, 2.3f, -0.15f}, {0.15f, 2.6f, 0.15f}));
  m.positions.push_back({0.5f, 0.3f, 0});
  m.positions.push_back({-0.5f, 1.7f, 0});
  rig::Skeleton s = test::chain({0.1f, 1.0f, 1.9f});
  for (rig::Occluders occ : {rig::Occluders::SameComponent, rig::Occluders::AllTriangles, rig::Occluders::None}) {
    INFO("occluders " << int(occ));
    rig::BoneHeatOptions o;
    o.occluders = occ;
    std::vector<std::string> seen;
    o.warn = [&](const std::string& msg) { seen.push_back(msg); };
    rig::BoneHeatReport rep;
    rig::SkinWeights w = rig::bone_heat(m, s, o, &rep);
    check_rows(w);
    CHECK(rep.components == 3);
    CHECK(rep.falloff_vertices == 2);  // the stray vertices
    CHECK(seen == rep.warnings);
    CHECK_FALSE(seen.empty());
    // The stray vertex at y = 0.3 belongs to the bottom joint, the one at 1.7 to the middle one.
    CHECK(w.at(m.num_vertices() - 2, 0) > 0.5f);
    CHECK(w.at(m.num_vertices() - 1, 1) > 0.5f);
    // The box beside the middle joint (y = 1) is shared by the joints below and above it: its
    // lower corners (y = 0.8) lean to joint 0, its upper ones (y = 1.2) to joint 1.
    for (int64_t i = 0; i < 8; ++i) {
      const int64_t v = hidden_first + i;
      CHECK(w.at(v, 0) + w.at(v, 1) > 0.9f);
      if (i & 2)
        CHECK(w.at(v, 1) > w.at(v, 0));
      else
        CHECK(w.at(v, 0) > w.at(v, 1));
    }
    // The box above the end follows the last joint.
    for (int64_t v = hidden_first + 8; v < hidden_first + 16; ++v) CHECK(w.at(v, 2) > 0.9f);
    if (occ == rig::Occluders::AllTriangles) {
      // The body hides every bone from the side box: that component falls back, with a warning.
      CHECK(rep.blind_components == 1);
      CHECK(rep.blind_vertices == 8);
    } else {
      CHECK(rep.blind_components == 0);
    }
  }
}

TEST_CASE("skin.bone_heat: non-manifold edges, an interior face, needles and duplicates stay well posed") {
  const int rings = 21, segs = 12;
  rig::Mesh m = test::cylinder(0.2f, 0, 2, rings, segs);
  // An interior disk across the middle ring: its rim edges get a third triangle (non-manifold),
  // and it cuts the inside in two, hiding the bones beyond it from half of each half.
  const int32_t centre = int32_t(m.positions.size());
  m.positions.push_back({0, 1.0f, 0});
  for (int s = 0; s < segs; ++s) m.triangles.push_back({centre, 10 * segs + s, 10 * segs + (s + 1) % segs});
  // A triangle across the surface, a needle 1e-7 wide and a repeated triangle.
  m.triangles.push_back({0, 1, 2 * segs});
  m.positions.push_back({0.1f, 0.5f, 0.0f});
  m.positions.push_back({0.1f, 0.5f, 1e-7f});
  m.triangles.push_back({int32_t(m.positions.size()) - 2, int32_t(m.positions.size()) - 1, 5 * segs});
  m.triangles.push_back(m.triangles[7]);
  rig::Skeleton s = test::chain({0.1f, 1.0f, 1.9f});
  for (rig::Occluders occ : {rig::Occluders::SameComponent, rig::Occluders::AllTriangles}) {
    rig::BoneHeatOptions o;
    o.occluders = occ;
    o.weld_tolerance = 0;  // keep the near-duplicate point of the zero-area triangle
    rig::BoneHeatReport rep;
    rig::SkinWeights w = rig::bone_heat(m, s, o, &rep);
    check_rows(w);
    CHECK(rep.falloff_vertices == 0);
    // The ends still belong to their joints.
    CHECK(w.at(int64_t(rings) * segs, 0) > 0.9f);
    CHECK(w.at(int64_t(rings) * segs + 1, 2) > 0.5f);
  }
  auto L = rig::cotan_laplacian(m.positions, m.triangles);
  CHECK(L.clamped_triangles >= 1);
}

TEST_CASE("skin.bone_heat: deform mask, pruning and smoothing options") {
  rig::Mesh m = test::cylinder(0.2f, 0, 2, 21, 12);
  rig::Skeleton s = test::chain({0.1f, 0.7f, 1.3f, 1.9f});
  rig::BoneHeatOptions o;
  o.deform = {1, 0, 1, 1};
  rig::SkinWeights w = rig::bone_heat(m, s, o);
  check_rows(w);
  for (int64_t v = 0; v < w.num_vertices; ++v) REQUIRE(w.at(v, 1) == 0);
  // Without joint 1, the vertices around its bone go to joint 0 (whose segment reaches joint 1) and 2.
  CHECK(w.at(10 * 12, 0) + w.at(10 * 12, 2) > 0.99f);

  rig::BoneHeatOptions raw;
  raw.min_weight = 0;
  raw.max_influences = 0;
  o = raw;
  o.max_influences = 1;
  rig::SkinWeights one = rig::bone_heat(m, s, o);
  check_rows(one);
  for (int64_t v = 0; v < one.num_vertices; ++v) {
    int nz = 0;
    for (int32_t j = 0; j < 4; ++j) nz += one.at(v, j) > 0;
    REQUIRE(nz == 1);
  }
  o = raw;
  o.min_weight = 0.2f;
  rig::SkinWeights pruned = rig::bone_heat(m, s, o), full = rig::bone_heat(m, s, raw);
  check_rows(pruned);
  int64_t nz_p = 0, nz_f = 0;
  for (size_t i = 0; i < full.w.size(); ++i) {
    nz_p += pruned.w[i] > 0;
    nz_f += full.w[i] > 0;
    // Pruned rows are renormalised survivors: every kept weight is at least 0.2 of the row before.
    if (pruned.w[i] > 0) CHECK(full.w[i] >= 0.2f - 1e-6f);
  }
  CHECK(nz_p < nz_f);

  o = raw;
  o.smooth_iterations = 5;
  rig::SkinWeights smooth = rig::bone_heat(m, s, o);
  check_rows(smooth);
  // Smoothing spreads weight: the strongest weight per vertex drops on average.
  double mf = 0, ms = 0;
  for (int64_t v = 0; v < full.num_vertices; ++v) {
    float a = 0, b = 0;
    for (int32_t j = 0; j < 4; ++j) {
      a = std::max(a, full.at(v, j));
      b = std::max(b, smooth.at(v, j));
    }
    mf += a;
    ms += b;
  }
  CHECK(ms < mf);
  CHECK_THROWS_WITH(rig::bone_heat(m, s, [] {
                      rig::BoneHeatOptions b;
                      b.deform = {0, 0, 0, 0};
                      return b;
                    }()),
                    Catch::Contains("[bone_heat] deform joints"));
}

TEST_CASE("skin.bone_heat: deterministic across runs and thread counts") {
  rig::Mesh m = test::cylinder(0.2f, 0, 2, 31, 20);
  test::append(m, test::box({0.3f, 0.5f, -0.1f}, {0.5f, 0.9f, 0.1f}));
  rig::Skeleton s = test::chain({0.1f, 0.7f, 1.3f, 1.9f});
  const int threads = omp_get_max_threads();
  rig::SkinWeights a = rig::bone_heat(m, s);
  rig::SkinWeights b = rig::bone_heat(m, s);
  omp_set_num_threads(1);
  rig::SkinWeights c = rig::bone_heat(m, s);
  omp_set_num_threads(std::max(threads, 3));
  rig::SkinWeights d = rig::bone_heat(m, s);
  omp_set_num_threads(threads);
  CHECK(a.w == b.w);
  CHECK(a.w == c.w);
  CHECK(a.w == d.w);
}

namespace {

// Blender 3.4.1 bone heat on the same assets (../shared/docs/baselines.md, welded, TEMPERANCE).
struct Blender {
  const char* model;
  double p, r, l1, deform;
  const char* parts = nullptr;  // evaluate only the primitives whose name starts so (baselines.md)
};
const Blender kBlender[] = {
    {"0AD_Croc", 49.9, 96.9, 0.531, 0.235},     {"0AD_crow", 61.8, 74.5, 0.410, 0.319},
    {"CesiumMan", 89.3, 81.2, 0.798, 0.400},    {"Fox", 54.2, 85.8, 0.518, 0.258},
    {"GodotEnemy", 60.2, 88.0, 0.749, 0.491},   {"GodotHandLeft", 94.8, 99.4, 0.022, 0.023},
    {"GodotRobi", 57.4, 93.0, 0.640, 0.427},    {"Jaiqua", 67.7, 94.7, 0.325, 0.097},
    {"Mannequiny", 93.8, 91.0, 0.155, 0.068},   {"OgreFish", 90.2, 80.7, 0.229, 0.076},
    {"OgreRobot", 42.4, 93.6, 0.586, 0.274},    {"Penguin", 51.0, 69.6, 0.945, 0.835},
    {"RobotExpressive", 92.3, 95.5, 0.268, 0.052, "Hand"}, {"SimpleSkin", 80.0, 100.0, 0.600, 1.595},
    {"Sinbad", 39.6, 60.1, 1.076, 1.739},       {"Whale", 99.5, 99.1, 0.010, 0.008},
};

// The mesh of the primitives named `prefix`..., with their GT rows: baselines.md scores only the
// skinned meshes (RobotExpressive's rigid body parts on bones are not evaluated, nor in its heat).
void keep_parts(io::GltfModel& g, const std::string& prefix) {
  rig::Mesh sub;
  std::vector<int32_t> map(g.mesh.positions.size(), -1), kept;
  for (const rig::Part& p : g.mesh.parts) {
    if (p.name.rfind(prefix, 0) != 0) continue;
    for (int32_t f = p.first_triangle; f < p.first_triangle + p.triangle_count; ++f) {
      rig::Tri t;
      for (int k = 0; k < 3; ++k) {
        int32_t v = g.mesh.triangles[size_t(f)][size_t(k)];
        if (map[size_t(v)] < 0) {
          map[size_t(v)] = int32_t(sub.positions.size());
          sub.positions.push_back(g.mesh.positions[size_t(v)]);
          kept.push_back(v);
        }
        t[size_t(k)] = map[size_t(v)];
      }
      sub.triangles.push_back(t);
    }
  }
  rig::SkinWeights w;
  w.num_vertices = int64_t(kept.size());
  w.num_joints = g.weights.num_joints;
  for (int32_t v : kept)
    for (int32_t j = 0; j < w.num_joints; ++j) w.w.push_back(g.weights.at(v, j));
  g.mesh = std::move(sub);
  g.weights = std::move(w);
}

std::string model_file(const std::filesystem::path& dir) {
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    auto ext = e.path().extension().string();
    if (ext == ".glb" || ext == ".gltf") return e.path().string();
  }
  return "";
}

}  // namespace

TEST_CASE("skin.bone_heat: shared assets with the artist skeleton against Blender's bone heat") {
  REQUIRE_SHARED_OR_SKIP("assets/manifest.json");
  std::ostringstream table;
  table << std::fixed << std::setprecision(3);
  table << "model            verts  deform |  P %    R %    L1     def%  |  Blender P %  R %   L1     def%  | s\n";
  double sum[4] = {0, 0, 0, 0}, bsum[4] = {0, 0, 0, 0};
  int n = 0;
  for (const Blender& b : kBlender) {
    auto dir = std::filesystem::path(test::shared_dir()) / "assets" / b.model;
    std::string file = model_file(dir);
    INFO(b.model);
    REQUIRE(!file.empty());
    io::GltfReadOptions ro;
    ro.animations = false;
    io::GltfModel g = io::read_gltf(file, ro);
    REQUIRE(g.has_skin());
    if (b.parts) keep_parts(g, b.parts);
    REQUIRE(g.mesh.num_vertices() > 0);
    std::vector<char> deform = rig::joints_with_weight(g.weights);
    rig::BoneHeatOptions o;
    o.deform = deform;
    rig::BoneHeatReport rep;
    auto t0 = std::chrono::steady_clock::now();
    rig::SkinWeights w = rig::bone_heat(g.mesh, g.skeleton, o, &rep);
    double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    check_rows(w);
    rig::SkinMetrics m = rig::skin_metrics(w, g.weights, deform);
    double de = rig::deformation_error(g.mesh.positions, g.skeleton, g.weights, w, deform);
    int nd = 0;
    for (char c : deform) nd += c;
    table << std::left << std::setw(16) << b.model << std::right << std::setw(7) << g.mesh.num_vertices()
          << std::setw(7) << nd << " | " << std::setw(6) << 100 * m.precision << " " << std::setw(6)
          << 100 * m.recall << " " << std::setw(6) << m.l1 << " " << std::setw(6) << 100 * de << " | "
          << std::setw(10) << b.p << " " << std::setw(6) << b.r << " " << std::setw(6) << b.l1 << " "
          << std::setw(6) << b.deform << " | " << secs << (rep.warnings.empty() ? "" : "  (warnings)") << "\n";
    sum[0] += 100 * m.precision;
    sum[1] += 100 * m.recall;
    sum[2] += m.l1;
    sum[3] += 100 * de;
    bsum[0] += b.p;
    bsum[1] += b.r;
    bsum[2] += b.l1;
    bsum[3] += b.deform;
    ++n;
    // Loose sanity only: a weighting that is mostly right.
    CHECK(m.l1 < 1.5);
    CHECK(m.recall > 0.3);
    CHECK(m.precision > 0.3);
    CHECK(de < 0.05);
  }
  table << std::left << std::setw(30) << "mean" << std::right << " | " << std::setw(6) << sum[0] / n << " "
        << std::setw(6) << sum[1] / n << " " << std::setw(6) << sum[2] / n << " " << std::setw(6) << sum[3] / n
        << " | " << std::setw(10) << bsum[0] / n << " " << std::setw(6) << bsum[1] / n << " " << std::setw(6)
        << bsum[2] / n << " " << std::setw(6) << bsum[3] / n << " |\n";
  WARN("bone heat vs Blender (P/R/L1 as baselines.md, deformation error in % of the diagonal)\n" << table.str());
  CHECK(sum[2] / n < 1.0);
}
