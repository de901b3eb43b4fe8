#pragma once
// Input preparation of the skinning stage exactly as the reference's generate mode does it
// (skinning/utils/util.py loaders + SkinData._load_file_data / _process_data), including its
// number formats: the sampled cloud is float16 and normalised in float16 arithmetic, joints and
// mesh vertices are float64 until the final float32 tensors.
//
//   OBJ 'v' / 'f' lines (raw vertex order, polygons kept)  -> fan triangles, unique polygon edges
//   rig joints (file order), bones from 'hier', root       -> BFS hop counts (inf if unreachable)
//   vertices, joints -> normalize_to_unit_cube(vertices, 0.9995) of the vertices
//   the fp16 cloud [N, 6] (shell samples in their own +-0.9995 cube | face normals) and a query
//   permutation -> everything into the cloud's bbox frame (x - c) / (longest side + 1e-5) in
//   [-0.5, 0.5], bone coordinates [parent | self], padding to max_joints, Michelangelo's input.
//
// The reference skips skeletons with more than max_joints joints; prepare_skin_inputs throws
// instead (naming the count), so the caller decides what happens to such a skeleton.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "rig/mesh.h"
#include "rig/normalization.h"
#include "rig/skeleton.h"

namespace pup::rig {

// read_obj_file: 'v x y z' and 'f a[/..] b ...' lines only, 1-based indices, nothing merged.
struct ReferenceObj {
  std::vector<Vec3d> vertices;
  std::vector<std::vector<int32_t>> faces;  // polygons, 0-based
};
// Errors name `source` and the line. Negative (relative) indices and out-of-range ones are errors.
ReferenceObj parse_reference_obj(const std::string& text, const std::string& source = "obj");

// triangulate_faces: triangles kept, quads (0,1,2) (0,2,3), n-gons as fans (0,i,i+1).
std::vector<Tri> triangulate_fans(const std::vector<std::vector<int32_t>>& faces);
// get_tpl_edges: every polygon side as a sorted pair, unique, in ascending order. [E][2].
std::vector<std::array<int64_t, 2>> polygon_edges(const std::vector<std::vector<int32_t>>& faces);

// A rig as read_rig_file sees it: no tree checks, so disconnected joints and joints without a
// parent are fine (they get zeros as the parent in the bone coordinates).
struct SkinRig {
  std::vector<std::string> names;          // 'joints' lines in file order
  std::vector<Vec3d> joints;               // in the file's frame
  std::vector<std::array<int32_t, 2>> bones;  // (parent, child) per 'hier' line, file order
  int32_t root = -1;
  int32_t num_joints() const { return int32_t(joints.size()); }
};
// Errors name `source` and the line (unknown joint names, malformed lines, a missing root).
SkinRig parse_skin_rig(const std::string& text, const std::string& source = "rig");
// From a parents-first skeleton (bones in joint order).
SkinRig skin_rig_from_skeleton(const Skeleton& s);

// compute_graph_distance: BFS hop counts on the undirected bone graph, row-major [J*J], float32
// with +inf between disconnected joints.
std::vector<float> bone_graph_distances(int32_t num_joints, const std::vector<std::array<int32_t, 2>>& bones);

// process_mesh_to_pc's output format from sampled points and their face normals (any frame):
// normalize_to_unit_cube(points, 0.9995) in double, then both cast to float16. -> F32 [N, 6]
// holding float16 values.
Tensor reference_cloud_fp16(const std::vector<Vec3d>& points, const std::vector<Vec3d>& normals);

// Stage inputs in the vertex cube (after _load_file_data).
struct SkinStageData {
  Tensor cloud;                 // [N, 6] float16 values (F16, F32 or F64 storage)
  std::vector<Vec3d> vertices;  // mesh vertices, vertex cube
  std::vector<Vec3d> joints;    // rig joints, vertex cube
  std::vector<std::array<int32_t, 2>> bones;
  int32_t root = -1;
  std::vector<std::array<int64_t, 2>> edges;
};

struct SkinInputs {
  Tensor query_points_normal;  // F32 [Q, 6]: query xyz (clipped to +-0.5) | raw fp16 normals
  Tensor pc_w_norm;            // F32 [N, 6]: Michelangelo input, cloud / max|.| * 0.9995 | unit normals
  Tensor bone_coor;            // F32 [max_joints, 6]: [parent | self], root its own parent, padding 0
  Tensor valid_mask;           // Bool [max_joints]
  Tensor graph_dist;           // F32 [max_joints, max_joints]: hop counts, inf, 999 padding
  Tensor vertices;             // F32 [V, 3] in the skinning frame
  Tensor edges;                // I64 [E, 2]
  int32_t num_joints = 0;
  Affine to_skin;              // vertex cube -> skinning frame: (x - c) / (extent + 1e-5), double
};

// _process_data. query_index [Q] i64 picks the query rows of the cloud (the reference draws a
// permutation with an unseeded generator; any order gives the same weights up to rounding).
SkinInputs process_skin_data(const SkinStageData& d, const Tensor& query_index, int64_t max_joints = 70);

// The whole generate-mode preparation from the raw mesh and rig (both in the mesh's frame) and a
// cloud already in process_mesh_to_pc's format (reference_cloud_fp16 of the shell samples).
// Throws if the rig has more than max_joints joints.
SkinInputs prepare_skin_inputs(const ReferenceObj& mesh, const SkinRig& rig, const Tensor& cloud_fp16,
                               const Tensor& query_index, int64_t max_joints = 70);

// Mesh -> vertex cube of the reference (normalize_to_unit_cube(vertices, 0.9995)).
Affine skin_vertex_cube(const std::vector<Vec3d>& vertices);

}  // namespace pup::rig
