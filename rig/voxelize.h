#pragma once
// A solid voxel volume of any triangle soup (open, non-manifold, self-intersecting, several parts):
// the voxels the triangles touch (triangle-box overlap), the exterior found by a flood fill from the
// grid border, and small holes closed by running that fill on a dilated shell and growing the
// exterior back by the same amount (a morphological closing of the exterior's complement).
#include <array>
#include <cstdint>
#include <vector>

#include "rig/mesh.h"

namespace pup::rig {

using Vec3d = std::array<double, 3>;

// Voxel (i, j, k) covers origin + h * [i, i + 1) x [j, j + 1) x [k, k + 1); k varies fastest.
struct VoxelGrid {
  std::array<int32_t, 3> dims{0, 0, 0};
  Vec3d origin{0, 0, 0};
  double h = 1.0;
  std::vector<uint8_t> v;  // [dims[0] * dims[1] * dims[2]], 0 or 1

  int64_t size() const { return int64_t(dims[0]) * dims[1] * dims[2]; }
  int64_t index(int32_t i, int32_t j, int32_t k) const { return (int64_t(i) * dims[1] + j) * dims[2] + k; }
  std::array<int32_t, 3> coords(int64_t idx) const {
    return {int32_t(idx / (int64_t(dims[1]) * dims[2])), int32_t((idx / dims[2]) % dims[1]), int32_t(idx % dims[2])};
  }
  bool inside(int32_t i, int32_t j, int32_t k) const {
    return i >= 0 && j >= 0 && k >= 0 && i < dims[0] && j < dims[1] && k < dims[2];
  }
  Vec3d center(int32_t i, int32_t j, int32_t k) const {
    return {origin[0] + (i + 0.5) * h, origin[1] + (j + 0.5) * h, origin[2] + (k + 0.5) * h};
  }
  Vec3d center(int64_t idx) const {
    auto c = coords(idx);
    return center(c[0], c[1], c[2]);
  }
  int64_t count() const;
};

// Akenine-Moller's separating-axis test (box centre c, half size hs).
bool triangle_box_overlap(const Vec3d& c, double hs, const Vec3d& a, const Vec3d& b, const Vec3d& d);

// A grid of `dims` voxels of size h at `origin`, with every voxel some triangle overlaps set.
VoxelGrid voxelize_surface(const std::vector<Vec3d>& positions, const std::vector<Tri>& triangles,
                           const Vec3d& origin, double h, std::array<int32_t, 3> dims);

// The solid: every voxel not reachable (6-connected) from the grid border without crossing the
// shell dilated `close_iterations` times (26-neighbourhood), after the exterior is grown back by
// the same amount (never into the shell itself). The grid should leave an empty border layer.
VoxelGrid solid_from_shell(const VoxelGrid& shell, int close_iterations);

// One 26-neighbourhood dilation.
VoxelGrid dilate(const VoxelGrid& g);

// Squared Euclidean distance (in voxels) from every voxel centre to the nearest voxel where
// `g.v == 0` (0 there); separable lower-envelope algorithm of Felzenszwalb & Huttenlocher 2012.
// Voxels with no zero voxel in the grid get a large value.
std::vector<double> squared_distance_to_empty(const VoxelGrid& g);
// Brute force twin for the tests.
std::vector<double> squared_distance_to_empty_naive(const VoxelGrid& g);

}  // namespace pup::rig
