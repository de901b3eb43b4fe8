#pragma once
// Surface point sampling as the reference does it with trimesh (area-weighted face choice, uniform
// point in the triangle, the face's normal), but seeded with pup::Generator: the same seed gives
// the same points on every run and for any thread count. Plus the float16 helpers that reproduce
// the reference's half-precision point clouds bit for bit.
#include <cstdint>
#include <vector>

#include "core/rng.h"
#include "rig/mesh.h"
#include "rig/normalization.h"

namespace pup::rig {

// Unit (v1 - v0) x (v2 - v0) per triangle in double (trimesh.face_normals); zero where the cross
// product vanishes (degenerate faces).
std::vector<Vec3d> face_normals(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles);

struct SurfaceSamples {
  std::vector<Vec3d> points;   // [K]
  std::vector<Vec3d> normals;  // [K] unit normal of the face each point lies on
  std::vector<int32_t> faces;  // [K]
};

// K points, face i chosen with probability area_i / total area (zero-area faces never), the point
// uniform in the triangle (two uniforms, folded back when their sum exceeds 1). Consumes 3K
// positions of `gen`'s stream. Throws when the surface has no area.
SurfaceSamples sample_surface(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles, int64_t count,
                              Generator& gen);

// Rounds to the nearest float16 (ties to even, overflow to inf) straight from double, as NumPy's
// astype(float16) does; returned as a double holding that half value.
double round_to_f16(double x);

// normalize_to_unit_cube(points, s) run on a float16 NumPy array (the skeleton demo): every step
// rounds to half as NumPy's float16 loops do, and the scale multiplies as a half. `points` must hold
// half values; they are normalised in place. The returned transform is what the reference records
// (centre in half, scale as f32 of the double 1/max*s).
Affine unit_cube_f16(std::vector<Vec3d>& points, double s);

}  // namespace pup::rig
