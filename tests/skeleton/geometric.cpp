// The geometric rigger's skeleton: voxelisation (SAT overlap, hole closing, exact distance against
// its brute-force twin), the thinning's simple-point test, and the whole pipeline on shapes built
// in code (capsule, plus, an X-shaped figure, several parts) for structure, symmetry, rotation and
// mirror invariance. Asset CD-J2J and timings are hidden tests ([.assets], [.bench]).
#include <catch2/catch.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <omp.h>
#include <random>

#include "fixtures.h"
#include "io/gltf.h"
#include "rig/curve_skeleton.h"
#include "rig/geometric_skeleton.h"
#include "rig/metrics.h"
#include "rig/voxelize.h"
#include "skeleton/shapes.h"

using namespace pup;
using namespace pup::rig;

namespace {

using V3 = std::array<double, 3>;

V3 d3(const Vec3& p) { return {p[0], p[1], p[2]}; }
double dist(const V3& a, const V3& b) {
  return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
}

// Closed capsule around segment a-b (poles kept as rings of coincident points).
Mesh capsule(V3 a, V3 b, double r, int nseg = 24, int nlat = 8) {
  V3 w{b[0] - a[0], b[1] - a[1], b[2] - a[2]};
  double l = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
  if (l == 0) w = {0, 0, 1}, l = 1;  // a sphere
  for (auto& x : w) x /= l;
  V3 t = std::abs(w[0]) < 0.9 ? V3{1, 0, 0} : V3{0, 1, 0};
  V3 u{w[1] * t[2] - w[2] * t[1], w[2] * t[0] - w[0] * t[2], w[0] * t[1] - w[1] * t[0]};
  double ul = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
  for (auto& x : u) x /= ul;
  V3 v{w[1] * u[2] - w[2] * u[1], w[2] * u[0] - w[0] * u[2], w[0] * u[1] - w[1] * u[0]};
  Mesh m;
  int rings = 0;
  for (int cap = 0; cap < 2; ++cap)
    for (int i = 0; i <= nlat; ++i, ++rings) {
      double th = cap == 0 ? -M_PI / 2 + M_PI / 2 * i / nlat : M_PI / 2 * i / nlat;
      const V3& c = cap == 0 ? a : b;
      for (int j = 0; j < nseg; ++j) {
        double ph = 2 * M_PI * j / nseg;
        V3 p;
        for (int k = 0; k < 3; ++k)
          p[size_t(k)] = c[size_t(k)] + r * (std::cos(th) * (std::cos(ph) * u[size_t(k)] + std::sin(ph) * v[size_t(k)]) +
                                              std::sin(th) * w[size_t(k)]);
        m.positions.push_back({float(p[0]), float(p[1]), float(p[2])});
      }
    }
  for (int i = 0; i + 1 < rings; ++i)
    for (int j = 0; j < nseg; ++j) {
      int a0 = i * nseg + j, a1 = i * nseg + (j + 1) % nseg, b0 = a0 + nseg, b1 = a1 + nseg;
      m.triangles.push_back({a0, a1, b1});
      m.triangles.push_back({a0, b1, b0});
    }
  return m;
}

void append(Mesh& m, const Mesh& o) {
  int32_t base = int32_t(m.positions.size());
  m.positions.insert(m.positions.end(), o.positions.begin(), o.positions.end());
  for (Tri t : o.triangles) m.triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
}

struct Capsule {
  V3 a, b;
  double r;
};

double capsule_distance(const Capsule& c, const V3& p) {
  V3 ab{c.b[0] - c.a[0], c.b[1] - c.a[1], c.b[2] - c.a[2]};
  V3 ap{p[0] - c.a[0], p[1] - c.a[1], p[2] - c.a[2]};
  double l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
  double t = l2 > 0 ? std::clamp((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2, 0.0, 1.0) : 0.0;
  V3 q{c.a[0] + t * ab[0], c.a[1] + t * ab[1], c.a[2] + t * ab[2]};
  return dist(p, q) - c.r;
}

Mesh union_of(const std::vector<Capsule>& cs) {
  Mesh m;
  for (const Capsule& c : cs) append(m, capsule(c.a, c.b, c.r));
  return m;
}

// Spine, head, two arms up and out, two legs down and out, and a belly bump on +z so the only
// mirror plane is x = 0.
std::vector<Capsule> x_figure() {
  return {{{0, -0.5, 0}, {0, 0.55, 0}, 0.18},     {{0, 0.85, 0}, {0, 0.85, 0}, 0.17},
          {{0, 0.4, 0}, {0.9, 0.9, 0}, 0.08},     {{0, 0.4, 0}, {-0.9, 0.9, 0}, 0.08},
          {{0, -0.5, 0}, {0.5, -1.4, 0}, 0.1},    {{0, -0.5, 0}, {-0.5, -1.4, 0}, 0.1},
          {{0, 0.05, 0.1}, {0, 0.05, 0.1}, 0.13}};
}

std::vector<int> child_counts(const Skeleton& s) {
  std::vector<int> c(size_t(s.num_joints()), 0);
  for (int32_t p : s.parents)
    if (p >= 0) ++c[size_t(p)];
  return c;
}

std::vector<V3> leaves(const Skeleton& s) {
  auto c = child_counts(s);
  std::vector<V3> out;
  for (int32_t j = 0; j < s.num_joints(); ++j)
    if (c[size_t(j)] == 0) out.push_back(d3(s.joints[size_t(j)]));
  return out;
}

// Degree in the tree (children + parent) >= 3.
std::vector<V3> branch_joints(const Skeleton& s) {
  auto c = child_counts(s);
  std::vector<V3> out;
  for (int32_t j = 0; j < s.num_joints(); ++j)
    if (c[size_t(j)] + (s.parents[size_t(j)] >= 0) >= 3) out.push_back(d3(s.joints[size_t(j)]));
  return out;
}

void check_parents_first(const Skeleton& s) {
  REQUIRE_NOTHROW(validate(s, "test"));
  REQUIRE(s.parents[0] == -1);
  for (int32_t j = 1; j < s.num_joints(); ++j) {
    REQUIRE(s.parents[size_t(j)] >= 0);
    REQUIRE(s.parents[size_t(j)] < j);
  }
}

// Points along every bone, for comparing skeletons whose joints may sit differently on a chain.
std::vector<V3> bone_samples(const Skeleton& s, double step) {
  std::vector<V3> out;
  for (int32_t j = 0; j < s.num_joints(); ++j) {
    int32_t p = s.parents[size_t(j)];
    V3 b = d3(s.joints[size_t(j)]);
    if (p < 0) {
      out.push_back(b);
      continue;
    }
    V3 a = d3(s.joints[size_t(p)]);
    int n = std::max(1, int(std::ceil(dist(a, b) / step)));
    for (int i = 0; i <= n; ++i)
      out.push_back({a[0] + (b[0] - a[0]) * i / n, a[1] + (b[1] - a[1]) * i / n, a[2] + (b[2] - a[2]) * i / n});
  }
  return out;
}

double oneway(const std::vector<V3>& a, const std::vector<V3>& b) {
  double s = 0;
  for (const V3& p : a) {
    double m = 1e300;
    for (const V3& q : b) m = std::min(m, dist(p, q));
    s += m;
  }
  return a.empty() ? 0 : s / double(a.size());
}
double max_nearest(const std::vector<V3>& a, const std::vector<V3>& b) {
  double w = 0;
  for (const V3& p : a) {
    double m = 1e300;
    for (const V3& q : b) m = std::min(m, dist(p, q));
    w = std::max(w, m);
  }
  return w;
}

struct Rot {
  double m[9];
  V3 apply(const V3& p) const {
    return {m[0] * p[0] + m[1] * p[1] + m[2] * p[2], m[3] * p[0] + m[4] * p[1] + m[5] * p[2],
            m[6] * p[0] + m[7] * p[1] + m[8] * p[2]};
  }
};

Rot random_rotation(std::mt19937& gen) {
  std::normal_distribution<double> n(0, 1);
  double q[4] = {n(gen), n(gen), n(gen), n(gen)};
  double l = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  double w = q[0] / l, x = q[1] / l, y = q[2] / l, z = q[3] / l;
  return {{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y), 2 * (x * y + w * z), 1 - 2 * (x * x + z * z),
           2 * (y * z - w * x), 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}};
}

Mesh transformed(const Mesh& m, const Rot& r) {
  Mesh o = m;
  for (auto& p : o.positions) {
    V3 q = r.apply(d3(p));
    p = {float(q[0]), float(q[1]), float(q[2])};
  }
  return o;
}

bool contains(const std::string& s, const std::string& sub) { return s.find(sub) != std::string::npos; }

}  // namespace

TEST_CASE("skeleton.geometric: triangle-box overlap by hand") {
  V3 c{0, 0, 0};
  // Through the box.
  CHECK(triangle_box_overlap(c, 0.5, {-2, -2, 0}, {2, -2, 0}, {0, 2, 0}));
  // Plane parallel to a face, outside.
  CHECK_FALSE(triangle_box_overlap(c, 0.5, {-2, -2, 0.6}, {2, -2, 0.6}, {0, 2, 0.6}));
  // Bounding boxes overlap but the triangle's plane x + y = 1.1 passes beyond the corner.
  CHECK_FALSE(triangle_box_overlap(c, 0.5, {1.1, 0.0, -1}, {0.0, 1.1, -1}, {0.55, 0.55, 1}));
  CHECK(triangle_box_overlap(c, 0.5, {0.8, 0.0, -1}, {0.0, 0.8, -1}, {0.4, 0.4, 1}));
  CHECK(triangle_box_overlap(c, 0.5, {0.6, -0.2, -1}, {-0.2, 0.6, -1}, {0.2, 0.2, 1}));
  // Tiny triangle inside.
  CHECK(triangle_box_overlap(c, 0.5, {0.1, 0.1, 0.1}, {0.2, 0.1, 0.1}, {0.1, 0.2, 0.1}));
}

TEST_CASE("skeleton.geometric: distance transform matches brute force") {
  VoxelGrid g;
  g.dims = {9, 7, 11};
  g.v.resize(size_t(g.size()));
  std::mt19937 gen(3);
  for (auto& x : g.v) x = (gen() % 10) < 8;  // mostly full, so distances exceed 1
  g.v[5] = 0;
  auto fast = squared_distance_to_empty(g);
  auto slow = squared_distance_to_empty_naive(g);
  REQUIRE(fast.size() == slow.size());
  double maxd = 0;
  for (size_t i = 0; i < fast.size(); ++i) {
    REQUIRE(fast[i] == slow[i]);
    maxd = std::max(maxd, fast[i]);
  }
  CHECK(maxd >= 2);  // the test exercises more than direct neighbours
}

TEST_CASE("skeleton.geometric: solid of a sphere, closed and with a small hole") {
  Mesh s = test::sphere({0, 0, 0}, 1.0f, 4);
  std::vector<V3> p;
  for (auto& x : s.positions) p.push_back(d3(x));
  const double h = 2.0 / 40;
  std::array<int32_t, 3> dims{48, 48, 48};
  V3 origin{-24 * h, -24 * h, -24 * h};
  VoxelGrid solid = solid_from_shell(voxelize_surface(p, s.triangles, origin, h, dims), 1);
  // Volume 4/3 pi r^3 in voxels, plus about half the one-voxel shell outside.
  double expect = 4.0 / 3.0 * M_PI / (h * h * h);
  CHECK(double(solid.count()) > 0.95 * expect);
  CHECK(double(solid.count()) < 1.25 * expect);
  // A cap of 24 missing triangles (a hole about 6 voxels across, the shell of its rim covering all
  // but 2 or 3) is closed by one closing iteration...
  std::vector<Tri> holed;
  for (const Tri& t : s.triangles)
    if (s.positions[size_t(t[0])][2] + s.positions[size_t(t[1])][2] + s.positions[size_t(t[2])][2] < 3 * 0.99f)
      holed.push_back(t);
  REQUIRE(s.triangles.size() - holed.size() == 24);
  VoxelGrid shell = voxelize_surface(p, holed, origin, h, dims);
  VoxelGrid closed = solid_from_shell(shell, 1);
  CHECK(std::abs(double(closed.count()) - double(solid.count())) < 0.02 * double(solid.count()));
  // ...and without closing the interior leaks out, leaving only the shell.
  VoxelGrid open = solid_from_shell(shell, 0);
  CHECK(double(open.count()) < 0.5 * expect);
}

TEST_CASE("skeleton.geometric: simple point test by hand") {
  uint8_t nb[27] = {};
  nb[13] = 1;
  CHECK_FALSE(is_simple_point(nb));  // isolated
  nb[14] = 1;                        // one neighbour: a curve end
  CHECK(is_simple_point(nb));
  nb[12] = 1;  // both sides along z: a curve interior
  CHECK_FALSE(is_simple_point(nb));
  for (auto& x : nb) x = 1;
  CHECK_FALSE(is_simple_point(nb));  // interior of a solid
  // Corner of a 2x2x2 block.
  for (auto& x : nb) x = 0;
  for (int i = 1; i <= 2; ++i)
    for (int j = 1; j <= 2; ++j)
      for (int k = 1; k <= 2; ++k) nb[i * 9 + j * 3 + k] = 1;
  CHECK(is_simple_point(nb));
  CHECK(count_neighbors(nb) == 7);
  // Two neighbours on opposite corners: removing the centre would split them.
  for (auto& x : nb) x = 0;
  nb[13] = nb[0] = nb[26] = 1;
  CHECK_FALSE(is_simple_point(nb));
}

TEST_CASE("skeleton.geometric: thinning a bar leaves one connected curve") {
  VoxelGrid g;
  g.dims = {30, 10, 10};
  g.v.assign(size_t(g.size()), 0);
  for (int i = 2; i < 28; ++i)
    for (int j = 2; j < 8; ++j)
      for (int k = 2; k < 8; ++k) g.v[size_t(g.index(i, j, k))] = 1;
  VoxelGrid t = thin_curve_skeleton(g);
  int64_t n = t.count();
  CHECK(n >= 10);
  CHECK(n <= 30);
  auto dist2 = squared_distance_to_empty(g);
  SkeletonGraph sg = skeleton_graph(t, dist2);
  break_cycles(sg);
  prune_spurs(sg, 1.5);
  int alive_nodes = 0, alive_edges = 0;
  for (auto& x : sg.nodes) alive_nodes += x.alive;
  for (auto& e : sg.edges) alive_edges += e.alive;
  CHECK(alive_nodes == 2);
  CHECK(alive_edges == 1);
}

TEST_CASE("skeleton.geometric: capsule gives a chain along its axis") {
  Mesh m = capsule({-1, 0, 0}, {1, 0, 0}, 0.25);
  GeometricSkeletonResult r = geometric_skeleton_full(m);
  const Skeleton& s = r.skeleton;
  check_parents_first(s);
  REQUIRE(s.num_joints() >= 3);
  CHECK(leaves(s).size() <= 2);
  CHECK(branch_joints(s).size() <= 1);  // at most the root in the middle of the chain
  double min_x = 1e9, max_x = -1e9;
  for (auto& j : s.joints) {
    CHECK(std::hypot(j[1], j[2]) < 3 * r.voxel_size);
    min_x = std::min(min_x, double(j[0]));
    max_x = std::max(max_x, double(j[0]));
  }
  CHECK(min_x < -0.9);
  CHECK(max_x > 0.9);
  CHECK(min_x > -1.25);
  CHECK(max_x < 1.25);
}

TEST_CASE("skeleton.geometric: plus shape has one branch point and four ends") {
  Mesh m = union_of({{{-1, 0, 0}, {1, 0, 0}, 0.2}, {{0, -1, 0}, {0, 1, 0}, 0.2}});
  GeometricSkeletonResult r = geometric_skeleton_full(m);
  const Skeleton& s = r.skeleton;
  check_parents_first(s);
  auto ends = leaves(s);
  auto root_children = child_counts(s)[size_t(s.root())];
  // The root is an end-less junction: four ends and one (possibly two close) branch points.
  CHECK(ends.size() + (root_children == 1 ? 1 : 0) == 4);
  auto br = branch_joints(s);
  REQUIRE(!br.empty());
  CHECK(br.size() <= 2);
  for (const V3& b : br) CHECK(dist(b, {0, 0, 0}) < 0.2);
  std::vector<V3> tips{{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}};  // the arms' cap centres
  for (const V3& t : tips) {
    double best = 1e9;
    for (auto& j : s.joints) best = std::min(best, dist(d3(j), t));
    CHECK(best < 0.3);
  }
}

TEST_CASE("skeleton.geometric: X figure is symmetric with L and R chains") {
  auto parts = x_figure();
  Mesh m = union_of(parts);
  GeometricSkeletonResult r = geometric_skeleton_full(m);
  const Skeleton& s = r.skeleton;
  check_parents_first(s);
  REQUIRE(r.symmetry.found);
  CHECK(std::abs(std::abs(r.symmetry.normal[0]) - 1) < 1e-2);
  CHECK(std::abs(r.symmetry.offset * r.symmetry.normal[0]) < 2 * r.voxel_size);
  int nl = 0, nr = 0;
  for (auto& n : s.names) {
    nl += contains(n, "_L_");
    nr += contains(n, "_R_");
  }
  std::string all;
  for (auto& n : s.names) all += n + " ";
  INFO(all);
  // The longest central chain from the root is the spine; pairs hanging down (+Y up) are legs.
  auto has = [&](const std::string& n) { return std::find(s.names.begin(), s.names.end(), n) != s.names.end(); };
  CHECK(s.names[size_t(s.root())] == "root");
  CHECK(has("spine_0"));
  CHECK(has("arm_L_0"));
  CHECK(has("arm_R_0"));
  CHECK(has("leg_L_0"));
  CHECK(has("leg_R_0"));
  CHECK(nl >= 4);  // an arm and a leg, two joints or more each
  CHECK(nl == nr);
  REQUIRE(r.mirror.size() == size_t(s.num_joints()));
  int paired = 0;
  for (int32_t j = 0; j < s.num_joints(); ++j) {
    int32_t k = r.mirror[size_t(j)];
    if (k < 0) continue;
    ++paired;
    auto mj = r.symmetry.mirror(d3(s.joints[size_t(j)]));
    CHECK(dist(mj, d3(s.joints[size_t(k)])) < 1e-4);
    if (k != j) {
      std::string a = s.names[size_t(j)], b = s.names[size_t(k)];
      CHECK((contains(a, "_L_") ? contains(b, "_R_") : contains(b, "_L_")));
    }
  }
  CHECK(paired == s.num_joints());
  // Head, two hands and two feet.
  auto ends = leaves(s);
  CHECK(ends.size() == 5);
  std::vector<V3> tips{{0, 0.85, 0}, {0.9, 0.9, 0}, {-0.9, 0.9, 0}, {0.5, -1.4, 0}, {-0.5, -1.4, 0}};
  for (const V3& t : tips) {
    double best = 1e9;
    for (const V3& e : ends) best = std::min(best, dist(e, t));
    CHECK(best < 0.2);
  }
  // Every joint lies inside the union of the parts (within a voxel).
  for (auto& j : s.joints) {
    double d = 1e9;
    for (const Capsule& c : parts) d = std::min(d, capsule_distance(c, d3(j)));
    CHECK(d < r.voxel_size);
  }
}

TEST_CASE("skeleton.geometric: joint count follows the target and the detail") {
  Mesh m = union_of(x_figure());
  GeometricSkeletonOptions o;
  o.detail = GeometricSkeletonOptions::Detail::Low;
  int low = geometric_skeleton(m, o).num_joints();
  o.detail = GeometricSkeletonOptions::Detail::High;
  int high = geometric_skeleton(m, o).num_joints();
  CHECK(low < high);
  for (int target : {20, 40}) {
    o.joints = target;
    Skeleton s = geometric_skeleton(m, o);
    check_parents_first(s);
    CHECK(std::abs(s.num_joints() - target) <= 2);
  }
}

TEST_CASE("skeleton.geometric: five random rotations give the rotated skeleton") {
  Mesh m = union_of(x_figure());
  GeometricSkeletonResult base = geometric_skeleton_full(m);
  const double h = base.voxel_size;
  std::mt19937 gen(7);
  for (int trial = 0; trial < 5; ++trial) {
    Rot rot = random_rotation(gen);
    GeometricSkeletonResult r = geometric_skeleton_full(transformed(m, rot));
    check_parents_first(r.skeleton);
    Skeleton expect = base.skeleton;
    for (auto& j : expect.joints) {
      V3 q = rot.apply(d3(j));
      j = {float(q[0]), float(q[1]), float(q[2])};
    }
    auto a = bone_samples(expect, h / 2), b = bone_samples(r.skeleton, h / 2);
    CHECK(oneway(a, b) < 2 * h);
    CHECK(oneway(b, a) < 2 * h);
    auto la = leaves(expect), lb = leaves(r.skeleton);
    CHECK(la.size() == lb.size());
    CHECK(max_nearest(la, lb) < 3 * h);
    CHECK(r.symmetry.found);
  }
}

TEST_CASE("skeleton.geometric: a mirrored mesh gives the mirrored skeleton") {
  // Asymmetric on purpose: a bent arm and a knob on one side.
  Mesh m = union_of({{{0, 0, 0}, {1, 0, 0}, 0.2}, {{1, 0, 0}, {1.3, 0.8, 0.2}, 0.12}, {{0.3, 0, 0}, {0.3, -0.5, 0.3}, 0.1}});
  GeometricSkeletonResult a = geometric_skeleton_full(m);
  Mesh mm = m;
  for (auto& p : mm.positions) p[0] = -p[0];
  for (auto& t : mm.triangles) std::swap(t[1], t[2]);
  GeometricSkeletonResult b = geometric_skeleton_full(mm);
  REQUIRE(a.skeleton.num_joints() == b.skeleton.num_joints());
  for (int32_t j = 0; j < a.skeleton.num_joints(); ++j) {
    auto p = a.skeleton.joints[size_t(j)], q = b.skeleton.joints[size_t(j)];
    CHECK(dist({-p[0], p[1], p[2]}, d3(q)) < 0.5 * a.voxel_size);
    CHECK(a.skeleton.parents[size_t(j)] == b.skeleton.parents[size_t(j)]);
  }
}

TEST_CASE("skeleton.geometric: three disconnected parts make one skeleton") {
  Mesh m = union_of({{{-1, 0, 0}, {0.2, 0, 0}, 0.2}, {{0.8, 0, 0}, {1.4, 0, 0}, 0.15}, {{0, 0.8, 0}, {0, 0.8, 0}, 0.15}});
  GeometricSkeletonResult r = geometric_skeleton_full(m);
  const Skeleton& s = r.skeleton;
  check_parents_first(s);
  CHECK(r.parts == 3);
  std::vector<Capsule> parts{{{-1, 0, 0}, {0.2, 0, 0}, 0.2}, {{0.8, 0, 0}, {1.4, 0, 0}, 0.15}, {{0, 0.8, 0}, {0, 0.8, 0}, 0.15}};
  for (const Capsule& c : parts) {
    int inside = 0;
    for (auto& j : s.joints) inside += capsule_distance(c, d3(j)) < r.voxel_size;
    CHECK(inside >= 1);
  }
  // The root is on the biggest part.
  CHECK(capsule_distance(parts[0], d3(s.joints[size_t(s.root())])) < r.voxel_size);
  int linked = 0;
  for (auto& n : s.names) linked += n.rfind("part", 0) == 0;
  CHECK(linked >= 2);
}

TEST_CASE("skeleton.geometric: an open sheet still gets a skeleton on it") {
  Mesh m = test::sheet(0.5f, 0.1f, 16);
  GeometricSkeletonResult r = geometric_skeleton_full(m);
  check_parents_first(r.skeleton);
  CHECK(r.skeleton.num_joints() >= 2);
  for (auto& j : r.skeleton.joints) {
    CHECK(std::abs(j[2] - 0.1f) < 2 * r.voxel_size);
    CHECK(std::abs(j[0]) < 0.5 + r.voxel_size);
    CHECK(std::abs(j[1]) < 0.5 + r.voxel_size);
  }
}

TEST_CASE("skeleton.geometric: the result does not depend on the thread count") {
  Mesh m = union_of(x_figure());
  int before = omp_get_max_threads();
  omp_set_num_threads(1);
  Skeleton a = geometric_skeleton(m);
  omp_set_num_threads(3);
  Skeleton b = geometric_skeleton(m);
  omp_set_num_threads(before);
  REQUIRE(a.num_joints() == b.num_joints());
  CHECK(a.names == b.names);
  CHECK(a.parents == b.parents);
  for (int32_t j = 0; j < a.num_joints(); ++j) CHECK(a.joints[size_t(j)] == b.joints[size_t(j)]);
}

TEST_CASE("skeleton.geometric: bad input is rejected") {
  Mesh empty;
  CHECK_THROWS_WITH(geometric_skeleton(empty), Catch::Contains("no triangles"));
  Mesh m = capsule({0, 0, 0}, {1, 0, 0}, 0.2);
  m.triangles.push_back({0, 1, 100000});
  CHECK_THROWS_WITH(geometric_skeleton(m), Catch::Contains("index"));
  GeometricSkeletonOptions o;
  o.resolution = 2;
  CHECK_THROWS_WITH(geometric_skeleton(capsule({0, 0, 0}, {1, 0, 0}, 0.2), o), Catch::Contains("resolution"));
}

namespace {

// CD-J2J x100 in the reference's normalised space against the joints that carry weight.
double cd_j2j(const io::GltfModel& model, const Skeleton& pred) {
  auto keep = joints_with_weight(model.weights);
  JointGraph gt = joint_graph(model.skeleton, keep);
  JointGraph pr = joint_graph(pred);
  Affine frame = joint_metric_frame(model.mesh.positions);
  SkeletonEval e = evaluate_skeleton(map_joint_graph(pr, frame, false), map_joint_graph(gt, frame, true));
  return e.metrics.valid ? 100 * e.metrics.cd_j2j : -1;
}

}  // namespace

TEST_CASE("skeleton.geometric: progress is reported in order up to 1") {
  GeometricSkeletonOptions o;
  std::vector<float> seen;
  o.progress = [&](float f) { seen.push_back(f); };
  geometric_skeleton(capsule({0, 0, 0}, {1, 0, 0}, 0.2), o);
  REQUIRE(seen.size() >= 3);
  for (size_t i = 1; i < seen.size(); ++i) CHECK(seen[i] >= seen[i - 1]);
  CHECK(seen.front() >= 0);
  CHECK(seen.back() == 1.0f);
}

TEST_CASE("skeleton.geometric: the Fox asset beats Pinocchio's CD-J2J") {
  REQUIRE_SHARED_OR_SKIP("assets/Fox/Fox.glb");
  io::GltfReadOptions ro;
  ro.animations = false;
  io::GltfModel model = io::read_gltf(test::shared_dir() + "/assets/Fox/Fox.glb", ro);
  REQUIRE(model.has_skin());
  GeometricSkeletonResult r = geometric_skeleton_full(model.mesh);
  check_parents_first(r.skeleton);
  std::string all;
  for (auto& n : r.skeleton.names) all += n + " ";
  INFO(all);
  CHECK(r.symmetry.found);
  CHECK(contains(all, "leg_L_0"));
  CHECK(contains(all, "leg_R_0"));
  double cd = cd_j2j(model, r.skeleton);
  INFO("CD-J2J x100 = " << cd);
  CHECK(cd > 0);
  CHECK(cd < 6.0);  // measured 4.0; Pinocchio's published range is 6.9-8.3
}

TEST_CASE("skeleton.geometric: artist assets CD-J2J", "[.assets]") {
  REQUIRE_SHARED_OR_SKIP("assets");
  double sum = 0;
  int n = 0;
  for (const char* name : {"Fox", "CesiumMan", "Mannequiny", "Penguin", "Whale", "0AD_Croc", "0AD_crow", "OgreFish",
                           "RobotExpressive", "Jaiqua", "GodotRobi", "Sinbad", "OgreRobot", "GodotEnemy",
                           "GodotHandLeft", "SimpleSkin"}) {
    std::string dir = test::shared_dir() + "/assets/" + name;
    std::string file;
    for (const char* ext : {".glb", ".gltf"})
      if (std::filesystem::exists(dir + "/" + name + ext)) file = dir + "/" + name + ext;
    if (file.empty())
      for (auto& e : std::filesystem::directory_iterator(dir))
        if (e.path().extension() == ".glb" || e.path().extension() == ".gltf") file = e.path().string();
    if (file.empty()) continue;
    io::GltfReadOptions ro;
    ro.animations = false;
    io::GltfModel model = io::read_gltf(file, ro);
    if (!model.has_skin()) continue;
    auto t0 = std::chrono::steady_clock::now();
    // GEO_PRUNE / GEO_DETAIL (0 low, 1 medium, 2 high) / GEO_RES override the defaults for studies.
    GeometricSkeletonOptions go;
    if (const char* e = std::getenv("GEO_PRUNE")) go.prune_factor = std::atof(e);
    if (const char* e = std::getenv("GEO_DETAIL")) go.detail = GeometricSkeletonOptions::Detail(std::atoi(e));
    if (const char* e = std::getenv("GEO_RES")) go.resolution = std::atoi(e);
    GeometricSkeletonResult r = geometric_skeleton_full(model.mesh, go);
    double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    double cd = cd_j2j(model, r.skeleton);
    std::printf("%-16s V=%7lld J_gt=%3d J=%3d parts=%d sym=%d(%.2f) CD-J2J=%.2f  %.2fs\n", name,
                (long long)model.mesh.num_vertices(), model.skeleton.num_joints(), r.skeleton.num_joints(), r.parts,
                int(r.symmetry.found), r.symmetry.score, cd, sec);
    if (cd >= 0) {
      sum += cd;
      ++n;
    }
  }
  if (n) std::printf("mean CD-J2J over %d assets: %.2f\n", n, sum / n);
}

TEST_CASE("skeleton.geometric: bench 10k and 100k vertices", "[.bench]") {
  for (int level : {5, 7}) {  // icosphere levels: ~10k and ~164k vertices before the limbs
    Mesh m = test::sphere({0, 0, 0}, 0.4f, level);
    append(m, union_of(x_figure()));
    auto t0 = std::chrono::steady_clock::now();
    Skeleton s = geometric_skeleton(m);
    double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("V=%lld F=%lld joints=%d time=%.2fs\n", (long long)m.num_vertices(), (long long)m.num_triangles(),
                s.num_joints(), sec);
  }
}
