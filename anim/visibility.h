#pragma once
// Frame-0 visibility of joints and vertices by ray casting from the camera centre against the rest
// mesh (spec 5.1). The reference counts, with libigl, the triangles a ray from the camera centre to
// the point crosses before it: a joint is kept unless more than two are crossed (the body that
// holds it is entered and left once, a third crossing means something else is in front); a vertex
// is kept when nothing but its own surface is in the way.
#include <cstdint>
#include <vector>

#include "anim/camera.h"
#include "core/tensor.h"

namespace pup::anim {

// Triangles of verts [V, 3] / faces [F, 3] crossed by the segment camera centre -> point, with the
// crossing closer to the camera than dist - tol (world units), for points [N, 3]. Two-sided; a
// crossing on an edge counts once per triangle, as a per-triangle test does.
std::vector<int32_t> ray_hit_counts(const Tensor& verts, const Tensor& faces, const Camera& cam,
                                    const Tensor& points, double tol = 1e-6);

// [J] f32 1/0: visible unless more than `max_hits` triangles lie in front (the reference: 2).
Tensor joint_visibility(const Tensor& verts, const Tensor& faces, const Camera& cam, const Tensor& joints,
                        int32_t max_hits = 2);

// [N] f32 1/0 for the vertices `ids` [N] i64 (undefined: all): visible when no triangle that does
// not use the vertex crosses the segment from the camera centre at a segment parameter below
// 1 - rel_tol (the vertex's own surface and coincident copies of it, as unwelded meshes have, do
// not hide it). Uses a BVH, so whole meshes are cheap.
Tensor vertex_visibility(const Tensor& verts, const Tensor& faces, const Camera& cam, const Tensor& ids = Tensor(),
                         double rel_tol = 1e-4);

}  // namespace pup::anim
