#include "rig/normalization.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace pup::rig {

Affine unit_cube(const std::vector<Vec3d>& points, double s) {
  PUP_CHECK(!points.empty(), "unit_cube", "point count: got 0, expected > 0");
  Vec3d lo = points[0], hi = points[0];
  for (const Vec3d& p : points)
    for (int a = 0; a < 3; ++a) {
      lo[size_t(a)] = std::min(lo[size_t(a)], p[size_t(a)]);
      hi[size_t(a)] = std::max(hi[size_t(a)], p[size_t(a)]);
    }
  Affine t;
  for (int a = 0; a < 3; ++a) t.center[size_t(a)] = (hi[size_t(a)] + lo[size_t(a)]) / 2.0;
  double m = 0;
  for (const Vec3d& p : points)
    for (int a = 0; a < 3; ++a) m = std::max(m, std::fabs(p[size_t(a)] - t.center[size_t(a)]));
  PUP_CHECK(m > 0 && std::isfinite(m), "unit_cube", "point spread: got ", m, ", expected a positive finite extent");
  t.scale = 1.0 / m * s;
  return t;
}

const char* space_name(Space s) {
  switch (s) {
    case Space::Mesh: return "mesh";
    case Space::Shell: return "shell";
    case Space::Cloud: return "cloud";
    case Space::Joint: return "joint";
  }
  return "?";
}

Vec3d Normalization::map(const Vec3d& p, Space from, Space to) const {
  if (from == to) return p;
  Vec3d m = p;  // to the Mesh frame first
  switch (from) {
    case Space::Mesh: break;
    case Space::Shell: m = to_shell.invert(p); break;
    case Space::Cloud: m = to_cloud.invert(p); break;
    case Space::Joint: m = to_cloud.invert(cloud_to_joint.invert(p)); break;
  }
  switch (to) {
    case Space::Mesh: return m;
    case Space::Shell: return to_shell.apply(m);
    case Space::Cloud: return to_cloud.apply(m);
    case Space::Joint: return cloud_to_joint.apply(to_cloud.apply(m));
  }
  return m;
}

Vec3 Normalization::map(const Vec3& p, Space from, Space to) const {
  Vec3d r = map(Vec3d{p[0], p[1], p[2]}, from, to);
  return {float(r[0]), float(r[1]), float(r[2])};
}

std::vector<Vec3> Normalization::map(const std::vector<Vec3>& p, Space from, Space to) const {
  std::vector<Vec3> r(p.size());
  for (size_t i = 0; i < p.size(); ++i) r[i] = map(p[i], from, to);
  return r;
}

Tensor Normalization::map(const Tensor& points, Space from, Space to) const {
  PUP_CHECK(points.defined() && points.dim() == 2 && points.size(1) >= 3, "Normalization::map",
            "points shape: got ", points.defined() ? shape_str(points.shape()) : std::string("undefined"),
            ", expected [N, >= 3]");
  PUP_CHECK(points.dtype() == DType::F32 || points.dtype() == DType::F64, "Normalization::map", "points dtype: got ",
            dtype_name(points.dtype()), ", expected f32 or f64");
  std::vector<double> v = points.to_vector<double>();
  const int64_t n = points.size(0), c = points.size(1);
  for (int64_t i = 0; i < n; ++i) {
    double* row = &v[size_t(i * c)];
    Vec3d r = map(Vec3d{row[0], row[1], row[2]}, from, to);
    row[0] = r[0];
    row[1] = r[1];
    row[2] = r[2];
  }
  return from_vector<double>(v, points.shape(), points.dtype());
}

Vec3d Normalization::mesh_to_joint_via_vertex_cube(const Vec3d& p) const {
  PUP_CHECK(has_vertex_cube, "Normalization", "vertex cube: not recorded (only the skinning input has one)");
  return cloud_to_joint.apply(to_vertex_cube.apply(p));
}

Vec3d Normalization::joint_to_mesh_via_vertex_cube(const Vec3d& p) const {
  PUP_CHECK(has_vertex_cube, "Normalization", "vertex cube: not recorded (only the skinning input has one)");
  return to_vertex_cube.invert(cloud_to_joint.invert(p));
}

}  // namespace pup::rig
