#pragma once
// Small meshes built in code for the preprocessing tests.
#include <array>
#include <cmath>
#include <map>
#include <utility>
#include <vector>

#include "rig/mesh.h"

namespace pup::test {

using rig::Mesh;
using rig::Tri;
using rig::Vec3;

// Icosphere: an icosahedron subdivided `levels` times, outward winding.
inline Mesh sphere(Vec3 c, float r, int levels) {
  const float t = (1.0f + std::sqrt(5.0f)) / 2.0f;
  std::vector<std::array<double, 3>> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                                          {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<Tri> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                        {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                        {3, 8, 9},  {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto middle = [&](int a, int b) {
      auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back({(v[size_t(a)][0] + v[size_t(b)][0]) / 2, (v[size_t(a)][1] + v[size_t(b)][1]) / 2,
                   (v[size_t(a)][2] + v[size_t(b)][2]) / 2});
      return mid[key] = int(v.size()) - 1;
    };
    std::vector<Tri> g;
    for (const Tri& q : f) {
      int a = middle(q[0], q[1]), b = middle(q[1], q[2]), c = middle(q[2], q[0]);
      g.push_back({q[0], a, c});
      g.push_back({q[1], b, a});
      g.push_back({q[2], c, b});
      g.push_back({a, b, c});
    }
    f = g;
  }
  Mesh m;
  for (const auto& p : v) {
    double l = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    m.positions.push_back({float(c[0] + r * p[0] / l), float(c[1] + r * p[1] / l), float(c[2] + r * p[2] / l)});
  }
  m.triangles = f;
  return m;
}

// Axis-aligned box [lo, hi], 12 triangles, outward winding.
inline Mesh box(Vec3 lo, Vec3 hi) {
  Mesh m;
  for (int i = 0; i < 8; ++i)
    m.positions.push_back({(i & 1) ? hi[0] : lo[0], (i & 2) ? hi[1] : lo[1], (i & 4) ? hi[2] : lo[2]});
  m.triangles = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                 {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

// An open surface: a square sheet in z = z0 split into n x n quads (two triangles each).
inline Mesh sheet(float half, float z0, int n) {
  Mesh m;
  for (int i = 0; i <= n; ++i)
    for (int j = 0; j <= n; ++j) m.positions.push_back({-half + 2 * half * i / n, -half + 2 * half * j / n, z0});
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      int a = i * (n + 1) + j, b = a + n + 1;
      m.triangles.push_back({a, b, b + 1});
      m.triangles.push_back({a, b + 1, a + 1});
    }
  return m;
}

// A bumpy closed torus (major radius 0.6, tube 0.25 +- 0.05) with 2 * nu * nv triangles.
inline Mesh bumpy_torus(int nu, int nv) {
  Mesh m;
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      double u = 2 * M_PI * i / nu, v = 2 * M_PI * j / nv;
      double r = 0.25 + 0.05 * std::sin(5 * u) * std::sin(7 * v);
      m.positions.push_back({float((0.6 + r * std::cos(v)) * std::cos(u)), float((0.6 + r * std::cos(v)) * std::sin(u)),
                             float(r * std::sin(v))});
    }
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      int a = i * nv + j, b = ((i + 1) % nu) * nv + j, c = ((i + 1) % nu) * nv + (j + 1) % nv, d = i * nv + (j + 1) % nv;
      m.triangles.push_back({a, b, c});
      m.triangles.push_back({a, c, d});
    }
  return m;
}

inline Mesh merge(const Mesh& a, const Mesh& b) {
  Mesh m = a;
  int32_t o = int32_t(a.positions.size());
  m.positions.insert(m.positions.end(), b.positions.begin(), b.positions.end());
  for (const Tri& t : b.triangles) m.triangles.push_back({t[0] + o, t[1] + o, t[2] + o});
  return m;
}

}  // namespace pup::test
