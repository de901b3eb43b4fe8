#pragma once
// Meshes written straight to disk for the CLI tests: a height-field grid of any size (binary PLY,
// so two million faces stay a ~40 MB file) and small hand-made OBJs.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

namespace pup::test {

struct SimpleMesh {
  std::vector<float> v;     // x y z per vertex
  std::vector<int32_t> f;   // three per triangle
};

// (nx + 1) x (ny + 1) vertices on a bumpy sheet spanning `size`, 2 nx ny triangles.
inline SimpleMesh grid_mesh(int nx, int ny, float size = 1.0f) {
  SimpleMesh m;
  m.v.reserve(size_t(nx + 1) * size_t(ny + 1) * 3);
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) {
      float x = size * float(i) / float(nx), y = size * float(j) / float(ny);
      m.v.insert(m.v.end(), {x, y, 0.05f * size * std::sin(6.0f * x / size) * std::cos(4.0f * y / size)});
    }
  m.f.reserve(size_t(nx) * size_t(ny) * 6);
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      int32_t a = j * (nx + 1) + i, b = a + 1, c = a + nx + 1, d = c + 1;
      m.f.insert(m.f.end(), {a, b, d, a, d, c});
    }
  return m;
}

inline void write_binary_ply(const std::filesystem::path& p, const SimpleMesh& m) {
  std::ofstream o(p, std::ios::binary);
  o << "ply\nformat binary_little_endian 1.0\nelement vertex " << m.v.size() / 3
    << "\nproperty float x\nproperty float y\nproperty float z\nelement face " << m.f.size() / 3
    << "\nproperty list uchar int vertex_indices\nend_header\n";
  o.write(reinterpret_cast<const char*>(m.v.data()), std::streamsize(m.v.size() * sizeof(float)));
  std::vector<char> faces(m.f.size() / 3 * 13);
  for (size_t t = 0; t < m.f.size() / 3; ++t) {
    faces[t * 13] = 3;
    std::memcpy(&faces[t * 13 + 1], &m.f[t * 3], 12);
  }
  o.write(faces.data(), std::streamsize(faces.size()));
}

inline void write_obj(const std::filesystem::path& p, const SimpleMesh& m) {
  std::ofstream o(p);
  char buf[128];
  for (size_t i = 0; i < m.v.size(); i += 3) {
    std::snprintf(buf, sizeof buf, "v %.9g %.9g %.9g\n", double(m.v[i]), double(m.v[i + 1]), double(m.v[i + 2]));
    o << buf;
  }
  for (size_t t = 0; t < m.f.size(); t += 3) o << "f " << m.f[t] + 1 << ' ' << m.f[t + 1] + 1 << ' ' << m.f[t + 2] + 1 << '\n';
}

}  // namespace pup::test
