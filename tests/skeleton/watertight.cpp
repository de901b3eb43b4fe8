// Watertight shell: the mesh2sdf-compatible distance field (exact against the fixture and against
// its sequential twin), marching cubes, and the reference normalise -> SDF -> MC -> back pipeline.
#include <catch2/catch.hpp>

#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <omp.h>
#include <unordered_map>

#include "core/rng.h"
#include "fixtures.h"
#include "io/safetensors.h"
#include "rig/marching_cubes.h"
#include "rig/sdf.h"
#include "rig/watertight.h"
#include "skeleton/shapes.h"

using namespace pup;
using namespace pup::rig;

namespace {

std::string shell_dir() { return test::shared_dir() + "/fixtures/watertight_shell/"; }

std::vector<Vec3> to_points(const Tensor& t) {
  std::vector<float> v = t.to_vector<float>();
  std::vector<Vec3> p(v.size() / 3);
  for (size_t i = 0; i < p.size(); ++i) p[i] = {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
  return p;
}

std::vector<Tri> to_tris(const Tensor& t) {
  std::vector<int64_t> v = t.to_vector<int64_t>();
  std::vector<Tri> f(v.size() / 3);
  for (size_t i = 0; i < f.size(); ++i) f[i] = {int32_t(v[3 * i]), int32_t(v[3 * i + 1]), int32_t(v[3 * i + 2])};
  return f;
}

double max_abs_diff(const std::vector<float>& a, const std::vector<float>& b) {
  REQUIRE(a.size() == b.size());
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, double(std::fabs(a[i] - b[i])));
  return m;
}

double mesh_area(const Mesh& m) {
  double a = 0;
  for (const Tri& t : m.triangles) {
    const Vec3 &p = m.positions[size_t(t[0])], &q = m.positions[size_t(t[1])], &r = m.positions[size_t(t[2])];
    double u[3], v[3];
    for (int k = 0; k < 3; ++k) {
      u[k] = double(q[k]) - p[k];
      v[k] = double(r[k]) - p[k];
    }
    double c0 = u[1] * v[2] - u[2] * v[1], c1 = u[2] * v[0] - u[0] * v[2], c2 = u[0] * v[1] - u[1] * v[0];
    a += 0.5 * std::sqrt(c0 * c0 + c1 * c1 + c2 * c2);
  }
  return a;
}

double signed_volume(const Mesh& m) {
  double vol = 0;
  for (const Tri& t : m.triangles) {
    const Vec3 &p = m.positions[size_t(t[0])], &q = m.positions[size_t(t[1])], &r = m.positions[size_t(t[2])];
    vol += (double(p[0]) * (double(q[1]) * r[2] - double(q[2]) * r[1]) -
            double(p[1]) * (double(q[0]) * r[2] - double(q[2]) * r[0]) +
            double(p[2]) * (double(q[0]) * r[1] - double(q[1]) * r[0])) /
           6.0;
  }
  return vol;
}

// For each point of `a`, the nearest point of `b` and its distance, via a hash grid of cell `h`
// (exact whenever the nearest point is within one cell, else a brute-force fallback).
std::vector<std::pair<int32_t, double>> nearest(const std::vector<Vec3>& a, const std::vector<Vec3>& b, double h) {
  std::unordered_map<int64_t, std::vector<int32_t>> grid;
  auto key = [&](int64_t x, int64_t y, int64_t z) { return (x * 73856093) ^ (y * 19349663) ^ (z * 83492791); };
  auto cell = [&](float c) { return int64_t(std::floor(double(c) / h)); };
  for (size_t i = 0; i < b.size(); ++i) grid[key(cell(b[i][0]), cell(b[i][1]), cell(b[i][2]))].push_back(int32_t(i));
  auto d2 = [](const Vec3& p, const Vec3& q) {
    double s = 0;
    for (int k = 0; k < 3; ++k) s += (double(p[k]) - q[k]) * (double(p[k]) - q[k]);
    return s;
  };
  std::vector<std::pair<int32_t, double>> out(a.size());
  for (size_t i = 0; i < a.size(); ++i) {
    const Vec3& p = a[i];
    double best = 1e300;
    int32_t arg = -1;
    int64_t cx = cell(p[0]), cy = cell(p[1]), cz = cell(p[2]);
    for (int64_t dx = -1; dx <= 1; ++dx)
      for (int64_t dy = -1; dy <= 1; ++dy)
        for (int64_t dz = -1; dz <= 1; ++dz) {
          auto it = grid.find(key(cx + dx, cy + dy, cz + dz));
          if (it == grid.end()) continue;
          for (int32_t j : it->second)
            if (double e = d2(p, b[size_t(j)]); e < best) best = e, arg = j;
        }
    if (best > h * h)
      for (size_t j = 0; j < b.size(); ++j)
        if (double e = d2(p, b[j]); e < best) best = e, arg = int32_t(j);
    out[i] = {arg, std::sqrt(best)};
  }
  return out;
}

// Every undirected edge used by exactly two faces, once in each direction: closed and consistently
// oriented. Returns the number of offending edges.
int64_t open_edges(const std::vector<Tri>& faces) {
  std::map<std::pair<int32_t, int32_t>, int> directed;
  for (const Tri& t : faces)
    for (int c = 0; c < 3; ++c) ++directed[{t[size_t(c)], t[size_t((c + 1) % 3)]}];
  int64_t bad = 0;
  for (const auto& [e, n] : directed) {
    auto it = directed.find({e.second, e.first});
    if (n != 1 || it == directed.end() || it->second != 1) ++bad;
  }
  return bad;
}

std::vector<float> sdf_values(const Tensor& t) { return t.to_vector<float>(); }

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

double mean_nn_distance(const std::vector<Vec3>& a, const std::vector<Vec3>& b, double h) {
  double total = 0;
  for (const auto& [j, d] : nearest(a, b, h)) total += d;
  return total / double(a.size());
}

}  // namespace

TEST_CASE("skeleton.sdf: 32^3 field equals mesh2sdf on the fixture mesh") {
  REQUIRE_SHARED_OR_SKIP("fixtures/watertight_shell");
  auto in = io::read_safetensors(shell_dir() + "inputs.safetensors");
  auto ex = io::read_safetensors(shell_dir() + "expected.safetensors");
  std::vector<Vec3> v = to_points(ex.tensors.at("normalized_vertices"));
  std::vector<Tri> f = to_tris(in.tensors.at("faces"));
  std::vector<float> want = ex.tensors.at("sdf32").to_vector<float>();
  Tensor fast = mesh_sdf(v, f, 32);
  CHECK(fast.shape() == Shape{32, 32, 32});
  CHECK(max_abs_diff(fast.to_vector<float>(), want) < 1e-6);
  CHECK(max_abs_diff(mesh_sdf_naive(v, f, 32).to_vector<float>(), want) < 1e-6);
}

TEST_CASE("skeleton.sdf: 128^3 slices and samples equal mesh2sdf") {
  REQUIRE_SHARED_OR_SKIP("fixtures/watertight_shell");
  auto in = io::read_safetensors(shell_dir() + "inputs.safetensors");
  auto ex = io::read_safetensors(shell_dir() + "expected.safetensors");
  std::vector<Vec3> v = to_points(ex.tensors.at("normalized_vertices"));
  std::vector<Tri> f = to_tris(in.tensors.at("faces"));
  Tensor sdf = mesh_sdf(v, f, 128);
  const float* g = sdf.data<float>();
  auto at = [&](int64_t x, int64_t y, int64_t z) { return g[(x * 128 + y) * 128 + z]; };
  std::vector<float> sx = ex.tensors.at("sdf128_slice_x64").to_vector<float>();
  std::vector<float> sz = ex.tensors.at("sdf128_slice_z64").to_vector<float>();
  double mx = 0, mz = 0;
  for (int a = 0; a < 128; ++a)
    for (int b = 0; b < 128; ++b) {
      mx = std::max(mx, double(std::fabs(at(64, a, b) - sx[size_t(a * 128 + b)])));
      mz = std::max(mz, double(std::fabs(at(a, b, 64) - sz[size_t(a * 128 + b)])));
    }
  CHECK(mx < 1e-6);
  CHECK(mz < 1e-6);
  std::vector<int64_t> idx = ex.tensors.at("sdf128_sample_index").to_vector<int64_t>();
  std::vector<float> val = ex.tensors.at("sdf128_sample_value").to_vector<float>();
  double worst = 0;
  for (size_t s = 0; s < val.size(); ++s)
    worst = std::max(worst, double(std::fabs(at(idx[3 * s], idx[3 * s + 1], idx[3 * s + 2]) - val[s])));
  CHECK(worst < 1e-6);
}

TEST_CASE("skeleton.watertight: shell of the fixture mesh matches the reference geometry") {
  REQUIRE_SHARED_OR_SKIP("fixtures/watertight_shell");
  auto in = io::read_safetensors(shell_dir() + "inputs.safetensors");
  auto ex = io::read_safetensors(shell_dir() + "expected.safetensors");
  Mesh m;
  m.positions = to_points(in.tensors.at("vertices"));
  m.triangles = to_tris(in.tensors.at("faces"));
  WatertightShell sh = watertight_shell(m);
  // One vertex per crossed grid edge, like skimage; face counts agree too on this mesh.
  CHECK(sh.mesh.positions.size() == 40240);
  CHECK(sh.mesh.triangles.size() == 80468);
  std::vector<float> c = ex.tensors.at("norm_center").to_vector<float>();
  double scale = ex.tensors.at("norm_scale").item();
  for (int a = 0; a < 3; ++a) CHECK(sh.to_grid.center[size_t(a)] == Approx(c[size_t(a)]).epsilon(1e-6));
  CHECK(sh.to_grid.scale == Approx(scale).epsilon(1e-6));
  std::vector<Vec3> want = to_points(ex.tensors.at("shell_vertices"));
  double voxel = 2.0 / 128 / scale;
  double ab = mean_nn_distance(sh.mesh.positions, want, voxel);
  double ba = mean_nn_distance(want, sh.mesh.positions, voxel);
  INFO("chamfer (voxels): " << ab / voxel << " / " << ba / voxel);
  CHECK(ab < 0.25 * voxel);
  CHECK(ba < 0.25 * voxel);
  double area = mesh_area(sh.mesh), want_area = ex.tensors.at("shell_area").item();
  double vol = signed_volume(sh.mesh), want_vol = ex.tensors.at("shell_signed_volume").item();
  INFO("area " << area << " vs " << want_area << ", volume " << vol << " vs " << want_vol);
  CHECK(std::fabs(area - want_area) < 0.005 * want_area);
  CHECK(std::fabs(vol - want_vol) < 0.02 * std::fabs(want_vol));
  {
    // Where a cube's triangulation equals Lewiner's (all unambiguous quads split the same way, about
    // half the faces), the winding must agree too. Vertices matched by position, faces by vertex set.
    auto vid = nearest(want, sh.mesh.positions, voxel);
    std::map<std::array<int32_t, 3>, int> mine;  // sorted ids -> orientation parity
    auto canon = [](Tri t, int& parity) {
      std::array<int32_t, 3> s{t[0], t[1], t[2]};
      // Smallest id first (a rotation keeps the winding); the order of the other two is the winding.
      int k = int(std::min_element(s.begin(), s.end()) - s.begin());
      std::rotate(s.begin(), s.begin() + k, s.end());
      parity = s[1] < s[2] ? 1 : -1;
      if (s[1] > s[2]) std::swap(s[1], s[2]);
      return s;
    };
    for (const Tri& t : sh.mesh.triangles) {
      int par;
      auto k = canon(t, par);
      mine[k] = par;
    }
    std::vector<Tri> wf = to_tris(ex.tensors.at("shell_faces"));
    int64_t found = 0, same = 0, unmapped = 0;
    for (const Tri& t : wf) {
      Tri u;
      bool ok = true;
      for (int c = 0; c < 3; ++c) {
        auto [j, d] = vid[size_t(t[c])];
        if (d > 0.01 * voxel) { ok = false; break; }
        u[c] = j;
      }
      if (!ok) { ++unmapped; continue; }
      int par;
      auto k = canon(u, par);
      auto it = mine.find(k);
      if (it == mine.end()) continue;
      ++found;
      same += it->second == par;
    }
    INFO("faces: " << found << " of " << wf.size() << " identical, " << same << " same winding");
    CHECK(unmapped == 0);
    CHECK(found > int64_t(wf.size()) * 2 / 5);
    CHECK(same == found);
  }
  std::vector<float> bb = ex.tensors.at("shell_bbox").to_vector<float>();
  Bounds b = bounds(sh.mesh.positions);
  for (int a = 0; a < 3; ++a) {
    CHECK(std::fabs(b.min[size_t(a)] - bb[size_t(a)]) < voxel);
    CHECK(std::fabs(b.max[size_t(a)] - bb[size_t(3 + a)]) < voxel);
  }
}

TEST_CASE("skeleton.sdf: fast field equals the sequential twin bit for bit, any thread count") {
  // A soup with everything awkward: a closed sphere, an open sheet, overlapping parts, repeated
  // vertices (edge-degenerate and point-degenerate triangles), a part beyond the grid's +x side.
  test::Mesh m = test::merge(test::sphere({0.1f, -0.2f, 0.05f}, 0.5f, 2), test::sheet(0.7f, 0.1f, 3));
  m = test::merge(m, test::box({0.3f, 0.2f, -0.4f}, {1.3f, 0.6f, 0.2f}));
  m.triangles.push_back({0, 0, 5});
  m.triangles.push_back({7, 7, 7});
  m.triangles.push_back({3, 9, 3});
  for (int64_t n : {1, 2, 17, 40}) {
    std::vector<float> naive = sdf_values(mesh_sdf_naive(m.positions, m.triangles, n));
    int threads = omp_get_max_threads();
    omp_set_num_threads(1);
    std::vector<float> one = sdf_values(mesh_sdf(m.positions, m.triangles, n));
    omp_set_num_threads(2);
    std::vector<float> two = sdf_values(mesh_sdf(m.positions, m.triangles, n));
    omp_set_num_threads(threads);
    INFO("n = " << n);
    CHECK(same_bits(one, naive));
    CHECK(same_bits(two, naive));
  }
}

TEST_CASE("skeleton.sdf: exact distances near a triangle, parity sign inside a closed mesh") {
  // One triangle: every grid point within the band holds its exact distance (checked in double).
  std::vector<Vec3> v = {{-0.3f, -0.2f, 0.1f}, {0.4f, -0.1f, -0.2f}, {0.0f, 0.5f, 0.3f}};
  std::vector<Tri> f = {{0, 1, 2}};
  const int n = 16;
  std::vector<float> d = sdf_values(mesh_sdf(v, f, n));
  auto exact = [&](double px, double py, double pz) {
    // In double: the plane projection if it falls inside, else the nearest of the three edges.
    double a[3], b[3], c[3], p[3] = {px, py, pz};
    for (int k = 0; k < 3; ++k) a[k] = v[0][k], b[k] = v[1][k], c[k] = v[2][k];
    auto dot3 = [](const double* x, const double* y) { return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]; };
    double e0[3], e1[3], ap[3];
    for (int k = 0; k < 3; ++k) e0[k] = b[k] - a[k], e1[k] = c[k] - a[k], ap[k] = p[k] - a[k];
    double d00 = dot3(e0, e0), d01 = dot3(e0, e1), d11 = dot3(e1, e1), d20 = dot3(ap, e0), d21 = dot3(ap, e1);
    double den = d00 * d11 - d01 * d01, sv = (d11 * d20 - d01 * d21) / den, tv = (d00 * d21 - d01 * d20) / den;
    auto seg = [&](const double* x, const double* y) {
      double xy[3], xp[3];
      for (int k = 0; k < 3; ++k) xy[k] = y[k] - x[k], xp[k] = p[k] - x[k];
      double t = std::clamp(dot3(xp, xy) / dot3(xy, xy), 0.0, 1.0), r = 0;
      for (int k = 0; k < 3; ++k) r += (x[k] + t * xy[k] - p[k]) * (x[k] + t * xy[k] - p[k]);
      return std::sqrt(r);
    };
    if (sv >= 0 && tv >= 0 && sv + tv <= 1) {
      double r = 0;
      for (int k = 0; k < 3; ++k) r += (a[k] + sv * e0[k] + tv * e1[k] - p[k]) * (a[k] + sv * e0[k] + tv * e1[k] - p[k]);
      return std::sqrt(r);
    }
    return std::min({seg(a, b), seg(b, c), seg(c, a)});
  };
  int checked = 0;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k) {
        double px = -1 + i * 2.0 / n, py = -1 + j * 2.0 / n, pz = -1 + k * 2.0 / n;
        // inside the exact band: the triangle's bbox grown by one cell
        if (px < -0.3 - 0.25 || px > 0.4 + 0.25 || py < -0.2 - 0.25 || py > 0.5 + 0.25 || pz < -0.2 - 0.25 ||
            pz > 0.3 + 0.25)
          continue;
        ++checked;
        CHECK(std::fabs(d[size_t((i * n + j) * n + k)]) == Approx(exact(px, py, pz)).margin(1e-6));
      }
  CHECK(checked > 50);

  // A closed sphere: negative inside, positive outside, |value| = | |p| - r | near the surface.
  test::Mesh s = test::sphere({0, 0, 0}, 0.6f, 3);
  std::vector<float> g = sdf_values(mesh_sdf(s.positions, s.triangles, 20));
  int wrong = 0;
  double worst = 0;
  for (int i = 0; i < 20; ++i)
    for (int j = 0; j < 20; ++j)
      for (int k = 0; k < 20; ++k) {
        double px = -1 + i * 0.1, py = -1 + j * 0.1, pz = -1 + k * 0.1;
        double r = std::sqrt(px * px + py * py + pz * pz);
        float val = g[size_t((i * 20 + j) * 20 + k)];
        if (std::fabs(r - 0.6) > 0.02) wrong += (r < 0.6) != (val < 0);
        if (std::fabs(r - 0.6) < 0.1) worst = std::max(worst, std::fabs(std::fabs(val) - std::fabs(r - 0.6)));
      }
  CHECK(wrong == 0);
  CHECK(worst < 0.01);  // the icosphere's facets sit up to ~0.005 inside the sphere
}

TEST_CASE("skeleton.sdf: bad input is a clear error") {
  std::vector<Vec3> v = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  CHECK_THROWS_WITH(mesh_sdf(v, {{0, 1, 3}}, 8), Catch::Contains("[mesh_sdf] triangle 0 vertex index: got 3"));
  v[1][0] = NAN;
  CHECK_THROWS_WITH(mesh_sdf(v, {{0, 1, 2}}, 8), Catch::Contains("non-finite"));
  CHECK_THROWS_WITH(mesh_sdf(v, {{0, 1, 2}}, 0), Catch::Contains("grid size: got 0"));
}

TEST_CASE("skeleton.mc: generated tables join every crossing into closed loops") {
  int bad = 0;
  for (int c = 0; c < 256; ++c)
    for (int j = 0; j < 64; ++j) {
      std::vector<int8_t> e = marching_cubes_case(c, j);
      if (e.size() % 3 != 0) ++bad;
      // Crossed cube edges: one endpoint above, one not.
      int crossed = 0;
      for (int a = 0; a < 3; ++a)
        for (int m = 0; m < 4; ++m) {
          int u = (a + 1) % 3, w = (a + 2) % 3;
          int lo = ((m & 1) << u) | (((m >> 1) & 1) << w), hi = lo | (1 << a);
          crossed += ((c >> lo) & 1) != ((c >> hi) & 1);
        }
      // Fans: loops of L crossings give L - 2 triangles, so triangles = crossings - 2 * loops.
      std::vector<int> uses(12, 0);
      for (int8_t x : e) ++uses[size_t(x)];
      int used = 0;
      for (int k = 0; k < 12; ++k) used += uses[size_t(k)] > 0;
      if (used != crossed || (crossed - int(e.size() / 3)) % 2 != 0 || e.size() / 3 > 10) ++bad;
    }
  CHECK(bad == 0);
  CHECK(marching_cubes_case(0, 0).empty());
  CHECK(marching_cubes_case(255, 0).empty());
  CHECK(marching_cubes_case(1, 0).size() == 3);    // one corner: one triangle
  CHECK(marching_cubes_case(3, 0).size() == 6);    // an edge: a quad
  CHECK(marching_cubes_case(15, 0).size() == 6);   // a face: a quad
  CHECK(marching_cubes_case(0x81, 0).size() == 6); // opposite corners: two separate triangles
}

namespace {

// Trilinear interpolation of a [n,n,n] grid at index-space point p.
double trilinear(const std::vector<float>& g, int64_t n, const Vec3& p) {
  double x = std::clamp(double(p[0]), 0.0, double(n - 1) - 1e-9), y = std::clamp(double(p[1]), 0.0, double(n - 1) - 1e-9),
         z = std::clamp(double(p[2]), 0.0, double(n - 1) - 1e-9);
  int64_t i = int64_t(x), j = int64_t(y), k = int64_t(z);
  double fx = x - i, fy = y - j, fz = z - k, r = 0;
  for (int c = 0; c < 8; ++c) {
    int a = c & 1, b = (c >> 1) & 1, d = (c >> 2) & 1;
    r += (a ? fx : 1 - fx) * (b ? fy : 1 - fy) * (d ? fz : 1 - fz) * g[size_t(((i + a) * n + (j + b)) * n + (k + d))];
  }
  return r;
}

}  // namespace

TEST_CASE("skeleton.mc: random fields give closed surfaces wound toward higher values") {
  Generator gen(7);
  const int64_t n = 24;
  for (int trial = 0; trial < 3; ++trial) {
    // Smooth random blobs; the border stays above the level so every surface closes.
    Tensor r = uniform({12, 4}, 0.0, 1.0, gen, DType::F64);
    std::vector<double> b = r.to_vector<double>();
    std::vector<float> g(size_t(n * n * n));
    for (int64_t i = 0; i < n; ++i)
      for (int64_t j = 0; j < n; ++j)
        for (int64_t k = 0; k < n; ++k) {
          double v = 1.0;
          for (int q = 0; q < 12; ++q) {
            double cx = 4 + b[size_t(4 * q)] * (n - 8), cy = 4 + b[size_t(4 * q + 1)] * (n - 8),
                   cz = 4 + b[size_t(4 * q + 2)] * (n - 8), s = 1.5 + 2.5 * b[size_t(4 * q + 3)];
            double d2 = (i - cx) * (i - cx) + (j - cy) * (j - cy) + (k - cz) * (k - cz);
            v -= 0.8 * std::exp(-d2 / (2 * s * s));
          }
          bool border = i == 0 || j == 0 || k == 0 || i == n - 1 || j == n - 1 || k == n - 1;
          g[size_t((i * n + j) * n + k)] = float(border ? 1.0 : v);
        }
    IsoSurface iso = marching_cubes(from_vector<float>(g, {n, n, n}), 0.5f);
    INFO("trial " << trial << ": " << iso.faces.size() << " faces");
    REQUIRE(iso.faces.size() > 100);
    CHECK(open_edges(iso.faces) == 0);
    int64_t uphill = 0, counted = 0;
    for (const Tri& t : iso.faces) {
      const Vec3 &a = iso.vertices[size_t(t[0])], &c = iso.vertices[size_t(t[1])], &d = iso.vertices[size_t(t[2])];
      double u[3], w[3], nn[3];
      for (int k = 0; k < 3; ++k) {
        u[k] = double(c[k]) - a[k];
        w[k] = double(d[k]) - a[k];
      }
      nn[0] = u[1] * w[2] - u[2] * w[1];
      nn[1] = u[2] * w[0] - u[0] * w[2];
      nn[2] = u[0] * w[1] - u[1] * w[0];
      double l = std::sqrt(nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]);
      if (l < 1e-6) continue;
      Vec3 plus, minus;
      for (int k = 0; k < 3; ++k) {
        double m = (double(a[k]) + c[k] + d[k]) / 3;
        plus[size_t(k)] = float(m + 0.2 * nn[k] / l);
        minus[size_t(k)] = float(m - 0.2 * nn[k] / l);
      }
      ++counted;
      uphill += trilinear(g, n, plus) > trilinear(g, n, minus);
    }
    CHECK(uphill > 0.99 * double(counted));
  }
}

TEST_CASE("skeleton.mc: vertices of a sphere's distance field sit on the sphere") {
  const int64_t n = 32;
  std::vector<float> g(size_t(n * n * n));
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j)
      for (int64_t k = 0; k < n; ++k)
        g[size_t((i * n + j) * n + k)] = float(std::sqrt((i - 15.3) * (i - 15.3) + (j - 16.1) * (j - 16.1) + (k - 15.7) * (k - 15.7)));
  IsoSurface iso = marching_cubes(from_vector<float>(g, {n, n, n}), 10.0f);
  REQUIRE(iso.vertices.size() > 1000);
  double worst = 0;
  for (const Vec3& p : iso.vertices)
    worst = std::max(worst, std::fabs(std::sqrt((p[0] - 15.3) * (p[0] - 15.3) + (p[1] - 16.1) * (p[1] - 16.1) +
                                                (p[2] - 15.7) * (p[2] - 15.7)) - 10.0));
  CHECK(worst < 0.06);  // linear interpolation of a curved distance along a cell edge
  CHECK(open_edges(iso.faces) == 0);
  Mesh m;
  m.positions = iso.vertices;
  m.triangles = iso.faces;
  CHECK(signed_volume(m) == Approx(4.0 / 3.0 * M_PI * 1000).epsilon(0.01));  // outward: positive
  // Same output for 1 and 2 threads.
  int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  IsoSurface one = marching_cubes(from_vector<float>(g, {n, n, n}), 10.0f);
  omp_set_num_threads(threads);
  CHECK(one.faces == iso.faces);
  CHECK(one.vertices == iso.vertices);
  CHECK_THROWS_WITH(marching_cubes(zeros({4, 4}), 0.5f), Catch::Contains("[marching_cubes] volume shape: got [4, 4]"));
}

TEST_CASE("skeleton.watertight: skinning-scale (0.9) shell matches the reference geometry") {
  REQUIRE_SHARED_OR_SKIP("fixtures/watertight_shell");
  auto in = io::read_safetensors(shell_dir() + "inputs.safetensors");
  auto ex = io::read_safetensors(shell_dir() + "expected.safetensors");
  Mesh m;
  m.positions = to_points(in.tensors.at("vertices"));
  m.triangles = to_tris(in.tensors.at("faces"));
  WatertightOptions o;
  o.scale_factor = 0.9;
  WatertightShell sh = watertight_shell(m, o);
  CHECK(sh.mesh.positions.size() == 35964);  // one vertex per crossed grid edge, as skimage
  CHECK(sh.mesh.triangles.size() == Approx(71916).epsilon(0.002));
  double voxel = 2.0 / 128 / sh.to_grid.scale;
  std::vector<Vec3> subset = to_points(ex.tensors.at("skin_shell_vertex_subset"));
  CHECK(mean_nn_distance(subset, sh.mesh.positions, voxel) < 0.25 * voxel);
  double area = mesh_area(sh.mesh), want_area = ex.tensors.at("skin_shell_area").item();
  double vol = signed_volume(sh.mesh), want_vol = ex.tensors.at("skin_shell_signed_volume").item();
  CHECK(std::fabs(area - want_area) < 0.005 * want_area);
  CHECK(std::fabs(vol - want_vol) < 0.02 * std::fabs(want_vol));
  std::vector<double> bb = ex.tensors.at("skin_shell_bbox").to_vector<double>();
  Bounds b = bounds(sh.mesh.positions);
  for (int a = 0; a < 3; ++a) {
    CHECK(std::fabs(b.min[size_t(a)] - bb[size_t(a)]) < voxel);
    CHECK(std::fabs(b.max[size_t(a)] - bb[size_t(3 + a)]) < voxel);
  }
  CHECK(open_edges(sh.mesh.triangles) == 0);
}

TEST_CASE("skeleton.watertight: closed, open, multi-part and degenerate meshes all give closed two-sheet shells") {
  // At 48^3 the grid's last point is 1 - 2/48, so the shell (s + 2/48 from the centre) fits only
  // with the skinning scale; the reference's grid has the same reach.
  WatertightOptions o;
  o.resolution = 48;
  o.scale_factor = 0.9;
  const double r = 0.6;
  // Closed sphere: two sheets one level (2/n in the grid frame) either side of the surface, the
  // outer wound outward and the inner inward, so the signed volume is ~ area x thickness > 0.
  test::Mesh s = test::sphere({0.2f, -1.0f, 3.0f}, float(r), 3);
  WatertightShell sh = watertight_shell(s, o);
  CHECK(open_edges(sh.mesh.triangles) == 0);
  double level = 2.0 / 48 / sh.to_grid.scale;  // iso distance in mesh units
  CHECK(sh.to_grid.scale == Approx(2 * 0.9 / (2 * r)).epsilon(1e-3));
  int outer = 0, inner = 0, off = 0;
  for (const Vec3& p : sh.mesh.positions) {
    double d = std::sqrt((p[0] - 0.2) * (p[0] - 0.2) + (p[1] + 1.0) * (p[1] + 1.0) + (p[2] - 3.0) * (p[2] - 3.0));
    if (std::fabs(d - (r + level)) < 0.3 * level) ++outer;
    else if (std::fabs(d - (r - level)) < 0.3 * level) ++inner;
    else ++off;
  }
  CHECK(outer > 1000);
  CHECK(inner > 500);
  CHECK(off < 0.01 * double(sh.mesh.positions.size()));
  double want = 4 * M_PI * (std::pow(r + level, 3) - std::pow(r - level, 3)) / 3;
  CHECK(signed_volume(sh.mesh) == Approx(want).epsilon(0.03));

  // Open sheet: still a closed shell (a flat pillow), about twice the sheet's area.
  test::Mesh q = test::sheet(0.5f, 0.0f, 4);
  WatertightShell qs = watertight_shell(q, o);
  CHECK(open_edges(qs.mesh.triangles) == 0);
  CHECK(mesh_area(qs.mesh) == Approx(2 * 1.0).epsilon(0.15));
  Bounds qb = bounds(qs.mesh.positions);
  double ql = 2.0 / 48 / qs.to_grid.scale;
  CHECK(qb.max[2] - qb.min[2] == Approx(2 * ql).epsilon(0.1));

  // Two separate parts: both get their own shell; the part order does not matter.
  test::Mesh two = test::merge(test::sphere({-1, 0, 0}, 0.4f, 2), test::box({0.6f, -0.3f, -0.3f}, {1.2f, 0.3f, 0.3f}));
  WatertightShell ts = watertight_shell(two, o);
  CHECK(open_edges(ts.mesh.triangles) == 0);
  int left = 0, right = 0;
  for (const Vec3& p : ts.mesh.positions) (p[0] < 0 ? left : right)++;
  CHECK(left > 200);
  CHECK(right > 200);
  test::Mesh swapped = test::merge(test::box({0.6f, -0.3f, -0.3f}, {1.2f, 0.3f, 0.3f}), test::sphere({-1, 0, 0}, 0.4f, 2));
  CHECK(mesh_area(watertight_shell(swapped, o).mesh) == Approx(mesh_area(ts.mesh)).epsilon(1e-4));

  // Degenerate triangles (repeated vertices, zero area) leave the shell as it was.
  test::Mesh d = s;
  d.triangles.push_back({0, 0, 1});
  d.triangles.push_back({5, 5, 5});
  d.positions.push_back(d.positions[3]);
  d.triangles.push_back({3, int32_t(d.positions.size()) - 1, 3});
  WatertightShell ds = watertight_shell(d, o);
  CHECK(ds.mesh.positions.size() == sh.mesh.positions.size());
  CHECK(mesh_area(ds.mesh) == Approx(mesh_area(sh.mesh)).epsilon(1e-5));

  // Bad input.
  test::Mesh none = s;
  none.triangles.clear();
  CHECK_THROWS_WITH(watertight_shell(none, o), Catch::Contains("no triangles"));
  test::Mesh nan = s;
  nan.positions[2][1] = NAN;
  CHECK_THROWS_WITH(watertight_shell(nan, o), Catch::Contains("non-finite"));
  test::Mesh point = s;
  for (auto& p : point.positions) p = {1, 2, 3};
  CHECK_THROWS_WITH(watertight_shell(point, o), Catch::Contains("mesh extent: got 0"));
}

// Timings for the report; hidden (run with the [bench] tag).
TEST_CASE("skeleton.watertight: timing of 128^3 shells", "[.][bench]") {
  auto time_shell = [](const Mesh& m, const char* name) {
    for (int threads : {1, 2}) {
      int old = omp_get_max_threads();
      omp_set_num_threads(threads);
      auto t0 = std::chrono::steady_clock::now();
      WatertightShell sh = watertight_shell(m);
      double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      omp_set_num_threads(old);
      WARN(name << " (" << m.triangles.size() << " faces), " << threads << " thread(s): " << ms << " ms -> "
                << sh.mesh.triangles.size() << " shell faces");
    }
  };
  time_shell(test::bumpy_torus(250, 200), "bumpy torus");
  if (test::have_shared("fixtures/watertight_shell")) {
    auto in = io::read_safetensors(shell_dir() + "inputs.safetensors");
    Mesh m;
    m.positions = to_points(in.tensors.at("vertices"));
    m.triangles = to_tris(in.tensors.at("faces"));
    time_shell(m, "fixture");
  }
}
