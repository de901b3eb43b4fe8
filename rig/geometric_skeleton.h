#pragma once
// An animation skeleton for any mesh without model weights: the mesh is voxelised in its own
// principal-axes frame (so the result follows the mesh through any rotation or reflection), thinned
// to a curve skeleton (rig/curve_skeleton.h), and the branch graph becomes joints: branch points
// and ends, plus joints along each branch where its direction or thickness changes
// (Douglas-Peucker on position and radius) and where it runs long. The root sits at the most
// central, thickest point; other connected parts hang from the nearest joint of the main one.
// When the shape has a mirror plane (a principal plane through the box centre, refined locally,
// scored by the mean distance of the mirrored surface to the surface), mirrored chains are paired,
// snapped to exact mirror images and named with _L / _R.
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::rig {

struct GeometricSkeletonOptions {
  enum class Detail { Low, Medium, High };
  int joints = 0;  // target joint count; 0 = automatic from `detail`
  Detail detail = Detail::Medium;
  int resolution = 96;       // voxels along the longest principal extent
  int close_iterations = 1;  // hole closing of the voxel shell (open meshes)
  double prune_factor = 1.5;
  bool symmetry = true;
  double symmetry_tolerance = 1.0;  // accepted mean mirrored-surface distance, in voxels
  // Parts whose skeleton is smaller than this fraction of the largest get no joints (0 = keep all).
  double min_part_fraction = 0.0;
  // Used for names only (a mirrored pair pointing down is named leg, otherwise arm); the geometry
  // never depends on it. glTF's convention is +Y up.
  std::array<double, 3> up{0, 1, 0};
  std::function<void(float)> progress;  // fraction done in [0, 1]
};

struct SymmetryPlane {
  bool found = false;
  std::array<double, 3> normal{1, 0, 0};  // unit, mesh frame
  double offset = 0;                      // plane: normal . x = offset
  double score = 0;                       // mean mirrored-surface distance in voxels
  std::array<double, 3> mirror(const std::array<double, 3>& p) const;
};

struct GeometricSkeletonResult {
  Skeleton skeleton;
  SymmetryPlane symmetry;      // the best plane even when not found (score above tolerance)
  std::vector<int32_t> mirror;  // [J] mirrored joint, itself on the plane, -1 when unpaired
  double voxel_size = 0;        // mesh units
  int parts = 0;                // connected parts that got joints
};

GeometricSkeletonResult geometric_skeleton_full(const Mesh& mesh, const GeometricSkeletonOptions& options = {});
Skeleton geometric_skeleton(const Mesh& mesh, const GeometricSkeletonOptions& options = {});

}  // namespace pup::rig
