#pragma once
// Distance field of a triangle mesh on a regular grid, bit-compatible with mesh2sdf 1.1.0
// (`mesh2sdf.core.compute`, Batty's SDFGen make_level_set3), which the reference uses to build its
// watertight shell. The grid points are -1 + i * 2/n (i = 0..n-1) on every axis, so the mesh must
// already be normalised into [-1, 1]. Values are exact point-triangle distances within `exact_band`
// cells of each triangle's bounding box; further away they come from fast sweeping (closest
// triangle ids propagated from neighbours), i.e. the distance to *a* nearby triangle, not always the
// nearest one. The sign is x-ray parity along +x (negative where an odd number of triangles were
// crossed), meaningful only for closed meshes; the shell pipeline uses |value|.
#include <cstdint>
#include <functional>
#include <vector>

#include "core/tensor.h"
#include "rig/mesh.h"

namespace pup::rig {

struct SdfOptions {
  int exact_band = 1;                   // as mesh2sdf
  std::function<void(float)> progress;  // fraction done in [0, 1], called on the calling thread
};

// f32 [n, n, n] indexed [x][y][z] (z fastest), like the NumPy array mesh2sdf returns.
// Deterministic and identical for any OpenMP thread count.
Tensor mesh_sdf(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles, int64_t n,
                const SdfOptions& options = {});

// The sequential algorithm exactly as SDFGen runs it (triangle loop, then 2 x 8 Gauss-Seidel
// sweeps in order): the slow twin mesh_sdf is tested against, bit for bit.
Tensor mesh_sdf_naive(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles, int64_t n,
                      int exact_band = 1);

}  // namespace pup::rig
