#pragma once
// Meshes and skeletons built in code for the bone heat tests and bench.
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::test {

// Closed cylinder around the y axis from y0 to y1: `rings` rings of `segments` vertices plus a
// centre vertex per cap, outward winding. split_seam duplicates the first column of vertices (as a
// UV seam does in a file), so only welding joins the surface across it.
inline rig::Mesh cylinder(float radius, float y0, float y1, int rings, int segments, bool split_seam = false,
                          float x = 0, float z = 0) {
  rig::Mesh m;
  const int cols = segments + (split_seam ? 1 : 0);
  for (int r = 0; r < rings; ++r) {
    const float y = y0 + (y1 - y0) * float(r) / float(rings - 1);
    for (int s = 0; s < cols; ++s) {
      const double a = 2 * std::numbers::pi * double(s % segments) / segments;
      m.positions.push_back({x + radius * float(std::cos(a)), y, z + radius * float(std::sin(a))});
    }
  }
  auto at = [&](int r, int s) { return int32_t(r * cols + (split_seam ? s : s % segments)); };
  for (int r = 0; r + 1 < rings; ++r)
    for (int s = 0; s < segments; ++s) {
      int32_t a = at(r, s), b = at(r, s + 1), c = at(r + 1, s), d = at(r + 1, s + 1);
      m.triangles.push_back({a, c, b});
      m.triangles.push_back({b, c, d});
    }
  const int32_t bottom = int32_t(m.positions.size());
  m.positions.push_back({x, y0, z});
  const int32_t top = int32_t(m.positions.size());
  m.positions.push_back({x, y1, z});
  for (int s = 0; s < segments; ++s) {
    m.triangles.push_back({bottom, at(0, s), at(0, s + 1)});
    m.triangles.push_back({top, at(rings - 1, s + 1), at(rings - 1, s)});
  }
  return m;
}

// Axis-aligned box [lo, hi], 12 triangles.
inline rig::Mesh box(rig::Vec3 lo, rig::Vec3 hi) {
  rig::Mesh m;
  for (int i = 0; i < 8; ++i)
    m.positions.push_back({(i & 1) ? hi[0] : lo[0], (i & 2) ? hi[1] : lo[1], (i & 4) ? hi[2] : lo[2]});
  m.triangles = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                 {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

inline void append(rig::Mesh& into, const rig::Mesh& part) {
  const int32_t base = int32_t(into.positions.size());
  into.positions.insert(into.positions.end(), part.positions.begin(), part.positions.end());
  for (const rig::Tri& t : part.triangles) into.triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
}

// A straight chain of joints at the given heights on the y axis (x, z offsets shared).
inline rig::Skeleton chain(const std::vector<float>& ys, float x = 0, float z = 0) {
  rig::Skeleton s;
  for (size_t i = 0; i < ys.size(); ++i) {
    // Appending, not "j" + to_string: GCC 12 warns falsely (-Wrestrict) on the latter at -O3.
    std::string name = "j";
    name += std::to_string(i);
    s.names.push_back(name);
    s.joints.push_back({x, ys[i], z});
    s.parents.push_back(int32_t(i) - 1);
  }
  return s;
}

}  // namespace pup::test
