#pragma once
// Mesh -> network input point clouds, as the reference prepares them.
//
// Skeleton stage (skeleton/demo.py with --apply_marching_cubes, spec 2.1): watertight shell at
// scale 0.95, K area-weighted samples with face normals, cast to float16, then
// normalize_to_unit_cube(points, 0.9995) in float16 arithmetic; the decoder's joints live in the
// Joint frame of the returned Normalization.
//
// Skinning stage (skinning/utils/util.py process_mesh_to_pc + SkinData, spec 3.1): shell at scale
// 0.9, K samples, normalize_to_unit_cube(points, 0.9995) in double, then the float16 cast; the
// Normalization also records the vertex cube the rig and mesh vertices go through and the
// sample-bbox Joint frame (+-0.5) of _process_data. The skinning fixtures sample the raw mesh instead
// of the shell (their README, stand-in 5): watertight = false does that.
#include <cstdint>
#include <functional>

#include "core/tensor.h"
#include "rig/mesh.h"
#include "rig/normalization.h"

namespace pup::rig {

struct PreprocessOptions {
  int64_t num_points = 8192;
  uint64_t seed = 0;
  bool watertight = true;     // sample the marching-cubes shell (reference); false: the mesh itself
  int64_t resolution = 128;   // shell grid
  double shell_scale = 0;     // 0 = the stage's own (0.95 skeleton, 0.9 skinning)
  bool round_f16 = true;      // float16 points and normals like the reference
  std::function<void(float)> progress;  // fraction done, on the calling thread
};

struct PointCloud {
  Tensor points;               // f32 [K, 6]: xyz in Space::Cloud (+-0.9995), face normal
  Normalization normalization;
  Mesh surface;                // what was sampled (the shell, or the input), in the input's frame
  std::vector<int32_t> faces;  // [K] triangle of `surface` under each point
};

// Both throw on a mesh without triangles or area, bad indices, non-finite coordinates, and (with
// round_f16) coordinates beyond the float16 range, naming the option that avoids it.
PointCloud prepare_skeleton_input(const Mesh& mesh, const PreprocessOptions& options = {});
PointCloud prepare_skinning_input(const Mesh& mesh, const PreprocessOptions& options = {});

}  // namespace pup::rig
