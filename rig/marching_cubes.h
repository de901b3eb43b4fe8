#pragma once
// Marching cubes on a scalar grid, standing in for scikit-image's marching_cubes in the reference
// shell pipeline. One vertex per grid edge that crosses the level (shared by the cubes around it,
// linearly interpolated, in grid-index units like skimage's output); faces are wound so that
// (v1 - v0) x (v2 - v0) points toward increasing values (skimage's default `descent` winding as the
// reference sees it: on an |sdf| shell, away from the original surface on both sheets).
//
// Case tables are built at first use from the cube's geometry, not typed in: on every cube face the
// crossing points are joined so the region above the level lies to the left (seen from outside),
// faces with two crossings per diagonal pair are resolved with the asymptotic decider (the saddle of
// the bilinear interpolant, computed from the face's four values only, so the two cubes sharing a face
// always agree and the surface has no cracks), and the resulting loops are fanned into triangles.
// Unlike Lewiner's tables there is no interior test, so a cube never gets a tunnel between two of
// its loops; that changes a few triangles in rare ambiguous cubes, not the geometry's extent.
#include <cstdint>
#include <vector>

#include "core/tensor.h"
#include "rig/mesh.h"

namespace pup::rig {

struct IsoSurface {
  std::vector<Vec3> vertices;  // [V] in grid-index units: (i, j, k) along the volume's axes 0, 1, 2
  std::vector<Tri> faces;      // [F]
};

// `volume` is f32 [X, Y, Z] (any strides). A corner counts as above when its value > level.
// Deterministic, the same for any thread count.
IsoSurface marching_cubes(const Tensor& volume, float level);

// The triangles (as cube edge ids 0..11, three per triangle) of one cube configuration: bit c of
// `corner_above` is corner c = x + 2y + 4z, bit f of `faces_joined` (f = 2 * axis + side) says that
// an ambiguous face joins its two above-level corners. Edge e = 4 * axis + (bit of the next axis) +
// 2 * (bit of the one after), running from the corner with the axis bit 0 to the one with 1.
// Exposed for the table tests.
std::vector<int8_t> marching_cubes_case(int corner_above, int faces_joined);

}  // namespace pup::rig
