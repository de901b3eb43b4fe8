#include "rig/mesh.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <unordered_map>

#include "core/error.h"

namespace pup::rig {

float Bounds::max_extent() const {
  return std::max({max[0] - min[0], max[1] - min[1], max[2] - min[2], 0.0f});
}

Bounds bounds(const std::vector<Vec3>& points) {
  Bounds b;
  for (const Vec3& p : points)
    for (int a = 0; a < 3; ++a) {
      b.min[a] = std::min(b.min[a], p[a]);
      b.max[a] = std::max(b.max[a], p[a]);
    }
  return b;
}

void validate(const Mesh& m) {
  std::string where = m.source.empty() ? "mesh" : m.source;
  PUP_CHECK(!m.positions.empty(), where, "mesh has no vertices");
  PUP_CHECK(!m.triangles.empty(), where, "mesh has no triangles");
  for (size_t v = 0; v < m.positions.size(); ++v)
    for (int a = 0; a < 3; ++a)
      PUP_CHECK(std::isfinite(m.positions[v][a]), where, "vertex ", v, " has a non-finite coordinate: got ",
                m.positions[v][a]);
  int64_t n = m.num_vertices();
  for (size_t f = 0; f < m.triangles.size(); ++f)
    for (int c = 0; c < 3; ++c)
      PUP_CHECK(m.triangles[f][c] >= 0 && m.triangles[f][c] < n, where, "triangle ", f,
                " vertex index: got ", m.triangles[f][c], ", expected in [0, ", n, ")");
  PUP_CHECK(m.normals.empty() || m.normals.size() == m.positions.size(), where, "normal count: got ",
            m.normals.size(), ", expected ", m.positions.size());
  PUP_CHECK(m.uvs.empty() || m.uvs.size() == m.positions.size(), where, "uv count: got ", m.uvs.size(),
            ", expected ", m.positions.size());
}

WeldedMesh weld(const Mesh& m, float tolerance) {
  WeldedMesh w;
  w.from_original.resize(m.positions.size());
  Bounds b = bounds(m.positions);
  float diag = std::sqrt(std::pow(b.max[0] - b.min[0], 2.f) + std::pow(b.max[1] - b.min[1], 2.f) +
                         std::pow(b.max[2] - b.min[2], 2.f));
  float cell = tolerance > 0 ? tolerance * std::max(diag, 1e-30f) : 0;
  // Hash grid: exact positions when cell == 0, else quantised cells checked with their neighbours.
  struct Key {
    int64_t x, y, z;
    bool operator==(const Key& o) const { return x == o.x && y == o.y && z == o.z; }
  };
  struct Hash {
    size_t operator()(const Key& k) const {
      return size_t(k.x * 73856093) ^ size_t(k.y * 19349663) ^ size_t(k.z * 83492791);
    }
  };
  std::unordered_map<Key, std::vector<int32_t>, Hash> grid;
  auto key_of = [&](const Vec3& p) {
    if (cell == 0) {
      Key k;
      int32_t bits[3];
      for (int a = 0; a < 3; ++a) {
        float f = p[a] == 0.0f ? 0.0f : p[a];  // -0 and +0 weld
        std::memcpy(&bits[a], &f, 4);
      }
      k.x = bits[0];
      k.y = bits[1];
      k.z = bits[2];
      return k;
    }
    return Key{int64_t(std::floor(p[0] / cell)), int64_t(std::floor(p[1] / cell)),
               int64_t(std::floor(p[2] / cell))};
  };
  for (size_t v = 0; v < m.positions.size(); ++v) {
    const Vec3& p = m.positions[v];
    Key k = key_of(p);
    int32_t found = -1;
    if (cell == 0) {
      auto it = grid.find(k);
      if (it != grid.end()) found = it->second[0];
    } else {
      for (int64_t dx = -1; dx <= 1 && found < 0; ++dx)
        for (int64_t dy = -1; dy <= 1 && found < 0; ++dy)
          for (int64_t dz = -1; dz <= 1 && found < 0; ++dz) {
            auto it = grid.find(Key{k.x + dx, k.y + dy, k.z + dz});
            if (it == grid.end()) continue;
            for (int32_t c : it->second) {
              const Vec3& q = w.positions[size_t(c)];
              float d2 = (p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) +
                         (p[2] - q[2]) * (p[2] - q[2]);
              if (d2 <= cell * cell) {
                found = c;
                break;
              }
            }
          }
    }
    if (found < 0) {
      found = int32_t(w.positions.size());
      w.positions.push_back(p);
      w.to_original.push_back(int32_t(v));
      grid[k].push_back(found);
    }
    w.from_original[v] = found;
  }
  for (const Tri& t : m.triangles) {
    Tri u{w.from_original[size_t(t[0])], w.from_original[size_t(t[1])], w.from_original[size_t(t[2])]};
    if (u[0] == u[1] || u[1] == u[2] || u[0] == u[2]) continue;
    w.triangles.push_back(u);
  }
  return w;
}

}  // namespace pup::rig
