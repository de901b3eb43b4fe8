#pragma once
// The reference's watertight shell (skeleton MeshProcessor.convert_to_watertight, skinning
// export_to_watertight): normalise the mesh into [-s, s] (bbox centre, longest side 2s), unsigned
// distance on an n^3 grid (mesh_sdf), marching cubes of |sdf| at 2/n, grid coordinates v/n*2-1,
// back to the input frame. The result is a closed two-sheet surface about one voxel either side of
// the input, whatever holes, self-intersections or loose parts the input had. The grid reaches only
// 1 - 2/n on the + sides, so the shell closes there only when s + 2/n < 1 - 2/n (n >= 82 at
// s = 0.95, n >= 41 at 0.9); coarser grids cut it open exactly as the reference's does.
#include <cstdint>
#include <functional>

#include "rig/mesh.h"
#include "rig/normalization.h"

namespace pup::rig {

struct WatertightOptions {
  int64_t resolution = 128;   // 2^octree_depth, 7 in the reference
  double scale_factor = 0.95;  // 0.95 skeleton stage, 0.9 skinning stage
  double level = 0;            // iso level of |sdf|; 0 = 2 / resolution (the reference)
  std::function<void(float)> progress;
};

struct WatertightShell {
  Mesh mesh;       // positions and triangles in the input's frame
  Affine to_grid;  // input frame -> the [-s, s] frame of the distance field
};

// Mesh -> Shell normalisation of the reference: centre and extent from the vertices the triangles
// use (trimesh's loader drops the others), computed in double.
Affine shell_normalization(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles,
                           double scale_factor);

// Throws on a mesh without triangles or with bad indices / non-finite coordinates.
WatertightShell watertight_shell(const Mesh& mesh, const WatertightOptions& options = {});

}  // namespace pup::rig
