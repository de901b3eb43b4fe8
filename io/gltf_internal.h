#pragma once
// Internals shared by the glTF reader's translation units (io/gltf_*.cpp only: this includes
// tinygltf, which nothing outside io/ may see).
#include <tiny_gltf.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "core/error.h"
#include "rig/animation.h"

namespace pup::io::gltf {

constexpr const char* kRead = "read_gltf";
using Md = std::array<double, 16>;  // column-major, like rig::Mat4

inline Md md_identity() { return {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}; }
inline Md md_mul(const Md& a, const Md& b) {
  Md r{};
  for (int c = 0; c < 4; ++c)
    for (int k = 0; k < 4; ++k)
      for (int rr = 0; rr < 4; ++rr) r[size_t(c * 4 + rr)] += a[size_t(k * 4 + rr)] * b[size_t(c * 4 + k)];
  return r;
}
inline Md md_from(const rig::Mat4& m) {
  Md r;
  for (int i = 0; i < 16; ++i) r[size_t(i)] = m[size_t(i)];
  return r;
}
inline rig::Mat4 mf_from(const Md& m) {
  rig::Mat4 r;
  for (int i = 0; i < 16; ++i) r[size_t(i)] = float(m[size_t(i)]);
  return r;
}
inline Md md_trs(const std::array<double, 3>& t, const std::array<double, 4>& q0, const std::array<double, 3>& s) {
  double n = std::sqrt(q0[0] * q0[0] + q0[1] * q0[1] + q0[2] * q0[2] + q0[3] * q0[3]);
  std::array<double, 4> q = n > 0 ? std::array<double, 4>{q0[0] / n, q0[1] / n, q0[2] / n, q0[3] / n}
                                  : std::array<double, 4>{0, 0, 0, 1};
  double x = q[0], y = q[1], z = q[2], w = q[3];
  double r[9] = {1 - 2 * (y * y + z * z), 2 * (x * y + z * w),     2 * (x * z - y * w),
                 2 * (x * y - z * w),     1 - 2 * (x * x + z * z), 2 * (y * z + x * w),
                 2 * (x * z + y * w),     2 * (y * z - x * w),     1 - 2 * (x * x + y * y)};
  Md m{};
  for (int c = 0; c < 3; ++c)
    for (int rr = 0; rr < 3; ++rr) m[size_t(c * 4 + rr)] = r[c * 3 + rr] * s[size_t(c)];
  m[12] = t[0];
  m[13] = t[1];
  m[14] = t[2];
  m[15] = 1;
  return m;
}
// Gauss-Jordan with partial pivoting; false for a (numerically) singular matrix, which corrupt
// files and scale-to-zero animations both produce.
inline bool md_try_inverse(const Md& m, Md* out) {
  double a[4][8];
  double big = 0;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) {
      a[r][c] = m[size_t(c * 4 + r)];
      a[r][c + 4] = r == c ? 1.0 : 0.0;
      big = std::max(big, std::fabs(a[r][c]));
    }
  if (!(big > 0) || !std::isfinite(big)) return false;
  for (int c = 0; c < 4; ++c) {
    int piv = c;
    for (int r = c + 1; r < 4; ++r)
      if (std::fabs(a[r][c]) > std::fabs(a[piv][c])) piv = r;
    if (!(std::fabs(a[piv][c]) > 1e-12 * big)) return false;
    if (piv != c)
      for (int k = 0; k < 8; ++k) std::swap(a[c][k], a[piv][k]);
    double d = a[c][c];
    for (int k = 0; k < 8; ++k) a[c][k] /= d;
    for (int r = 0; r < 4; ++r) {
      if (r == c || a[r][c] == 0) continue;
      double f = a[r][c];
      for (int k = 0; k < 8; ++k) a[r][k] -= f * a[c][k];
    }
  }
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) (*out)[size_t(c * 4 + r)] = a[r][c + 4];
  return true;
}
inline std::array<double, 3> md_point(const Md& m, const rig::Vec3& p) {
  std::array<double, 3> r;
  for (int i = 0; i < 3; ++i)
    r[size_t(i)] = m[size_t(i)] * p[0] + m[size_t(4 + i)] * p[1] + m[size_t(8 + i)] * p[2] + m[size_t(12 + i)];
  return r;
}
inline double md_det3(const Md& m) {
  return m[0] * (m[5] * m[10] - m[6] * m[9]) - m[4] * (m[1] * m[10] - m[2] * m[9]) +
         m[8] * (m[1] * m[6] - m[2] * m[5]);
}
// Inverse transpose of the linear part, for normals.
inline std::array<double, 9> normal_matrix(const Md& m) {
  double a = m[0], b = m[4], c = m[8], d = m[1], e = m[5], f = m[9], g = m[2], h = m[6], i = m[10];
  double det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g);
  if (std::fabs(det) < 1e-300) det = 1;
  // Cofactor matrix / det = inverse transpose (row-major result).
  return {(e * i - f * h) / det, -(d * i - f * g) / det, (d * h - e * g) / det,
          -(b * i - c * h) / det, (a * i - c * g) / det, -(a * h - b * g) / det,
          (b * f - c * e) / det, -(a * f - c * d) / det, (a * e - b * d) / det};
}

struct Accessor {
  int64_t count = 0;
  int ncomp = 0;
  std::vector<double> v;  // [count * ncomp], normalised integers already mapped to [0,1]/[-1,1]
  double at(int64_t i, int c) const { return v[size_t(i * ncomp + c)]; }
};

// Typed access to one parsed file: every index, byte range, stride and count is checked before
// any byte is read, and errors name the file.
class Access {
 public:
  Access(const tinygltf::Model& g, std::string file, size_t file_size)
      : g_(g), file_(std::move(file)), file_size_(file_size) {}

  template <class... A>
  [[noreturn]] void bad(const A&... parts) const {
    fail(kRead, str("'", file_, "': ", parts...));
  }
  // The accessor's elements as doubles (normalised integers mapped as the spec says, sparse
  // substitutions applied); `types` lists the TINYGLTF_TYPE_* the caller accepts.
  Accessor accessor(int index, const std::string& what, std::initializer_list<int> types) const;
  // Throws unless `view` and its byte range lie inside an existing buffer.
  void check_view(int view, const std::string& what) const;
  const tinygltf::Model& model() const { return g_; }

 private:
  const tinygltf::Model& g_;
  std::string file_;
  size_t file_size_;
};

// The node forest: parent of every node (-1 for roots) and an order with parents first.
struct NodeTree {
  std::vector<int> parent;
  std::vector<int> order;
};

// Samples animation `index` of the file on `skeleton`, whose joint j is node joint_node[j] with
// inverse bind matrix inverse_bind[j] (re-based as GltfModel documents); the clip follows the
// rig/animation.h convention. Returns false (and leaves `clip` alone) when the animation moves
// no node. `fps` as GltfReadOptions::animation_fps.
bool sample_animation(const Access& acc, const NodeTree& nodes, const rig::Skeleton& skeleton,
                      const std::vector<int32_t>& joint_node, const std::vector<rig::Mat4>& inverse_bind,
                      int index, float fps, rig::AnimationClip* clip, std::vector<std::string>* warnings);

}  // namespace pup::io::gltf
