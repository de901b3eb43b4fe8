#pragma once
// Every coordinate frame the reference moves a mesh through on its way to the networks and back, in
// one value, so later stages map points with map() and never denormalise by hand.
//
//   Mesh   the input mesh's own frame (joints are written back in it)
//   Shell  the frame the distance field is computed in: bbox centre at 0, longest side 2 * s
//          (s = 0.95 skeleton, 0.9 skinning), i.e. inside [-s, s]
//   Cloud  normalize_to_unit_cube(points, 0.9995) of the sampled points: max |coordinate| = 0.9995;
//          this is the point cloud Michelangelo sees in the skeleton stage
//   Joint  the decoder's joint frame: (Cloud - pc_center) / pc_scale with the cloud's bbox centre and
//          longest side + 1e-5, so the cloud spans about [-0.5, 0.5] (joint coordinates ~ points / 2)
//
// Shell and Cloud both hang off Mesh; Joint follows Cloud. The skinning stage additionally puts mesh
// vertices and rig joints into Joint through their *own* bbox cube (to_vertex_cube) instead of the
// cloud's (reference quirk); mesh_to_joint_via_vertex_cube() is that path.
#include <array>
#include <vector>

#include "core/tensor.h"
#include "rig/mesh.h"

namespace pup::rig {

using Vec3d = std::array<double, 3>;

// y = (x - center) * scale, computed in double.
struct Affine {
  Vec3d center{0, 0, 0};
  double scale = 1.0;

  Vec3d apply(const Vec3d& x) const { return {(x[0] - center[0]) * scale, (x[1] - center[1]) * scale, (x[2] - center[2]) * scale}; }
  Vec3d invert(const Vec3d& y) const { return {y[0] / scale + center[0], y[1] / scale + center[1], y[2] / scale + center[2]}; }
};

// normalize_to_unit_cube(x, s) of the reference in double: centre = bbox centre, scale =
// s / max |x - centre| (over all coordinates). Throws on an empty or single-point set.
Affine unit_cube(const std::vector<Vec3d>& points, double s);

enum class Space { Mesh, Shell, Cloud, Joint };
const char* space_name(Space s);

struct Normalization {
  Affine to_shell;        // Mesh -> Shell
  Affine to_cloud;        // Mesh -> Cloud
  Affine cloud_to_joint;  // Cloud -> Joint
  bool has_vertex_cube = false;
  Affine to_vertex_cube;  // skinning only: Mesh -> the vertices' own +-0.9995 cube

  Vec3d map(const Vec3d& p, Space from, Space to) const;
  Vec3 map(const Vec3& p, Space from, Space to) const;
  std::vector<Vec3> map(const std::vector<Vec3>& p, Space from, Space to) const;
  // [N, 3] or [N, >= 3] (the first three columns are mapped, the rest copied), f32 or f64.
  Tensor map(const Tensor& points, Space from, Space to) const;

  // Skinning: Mesh -> Joint through to_vertex_cube, then cloud_to_joint (requires has_vertex_cube).
  Vec3d mesh_to_joint_via_vertex_cube(const Vec3d& p) const;
  Vec3d joint_to_mesh_via_vertex_cube(const Vec3d& p) const;
};

}  // namespace pup::rig
