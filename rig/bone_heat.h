#pragma once
// Bone heat skinning: I. Baran and J. Popovic, "Automatic rigging and animation of 3D characters",
// ACM SIGGRAPH 2007 (section 4, the method behind Blender's Automatic Weights). Weight w_j of
// joint j is the equilibrium of heat diffusing over the surface from the bones:
//
//     (-Delta + H) w_j = H p_j
//
// with Delta the cotangent Laplacian of the welded mesh, H_ii = c / d_i^2 where d_i is the
// distance from vertex i to the nearest bone *visible* from it (the segment from the vertex to the
// bone's closest point crosses no triangle; H_ii = 0 when none is), and p_ij = 1 when bone j is
// that bone (1/k when k joints tie). Every deform joint shares one factorisation of -Delta + H.
// Discretised with a lumped mass matrix A (a third of the incident triangle areas), the system
// solved is the symmetric (K + A H) w_j = A H p_j, K the cotangent stiffness matrix, with Eigen's
// SimplicialLDLT. Two refinements Blender adds to the paper are on by default: distances weighted
// by the vertex normal, and only front-facing triangles blocking a view (with them, and c = 4,
// the mean L1 to the artists' weights of ../shared/assets went from 0.47 to 0.42). The result is
// pruned like an artist's weights (under 0.1 dropped, at most 4 per vertex).
//
// Where the method breaks (Blender leaves such vertices unweighted) this implementation does not:
//   - a connected component from which no bone is visible (a shell behind another surface, a
//     separate accessory) gets heat from its nearest bones ignoring visibility, with a warning;
//   - vertices in no triangle, or that the solve leaves without weight (a part joined only by
//     degenerate triangles), get inverse-square falloff from their nearest joints, with a warning;
//   - occluders default to the vertex's own component, so separate overlapping parts (clothes,
//     eyes, armour, intersecting body parts) do not hide the bones inside each other;
//   - needle triangles, whose cotangents blow up and break positive definiteness, fall back to
//     clamped non-negative weights; non-manifold edges and interior faces simply add their
//     triangles' terms.
// Results are deterministic and independent of the thread count.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "rig/mesh.h"
#include "rig/skeleton.h"
#include "rig/triangle_bvh.h"

namespace pup::rig {

// A segment heat comes from, owned by `joint` (the joint whose rotation moves it).
struct BoneSegment {
  int32_t joint = -1;
  Vec3 a{0, 0, 0}, b{0, 0, 0};
};

enum class ChildSegments {
  Each,      // a segment from the joint to each child (best on the shared assets)
  Centroid,  // one segment to the children's centroid (how Blender's glTF importer aims a bone)
};

struct SegmentOptions {
  ChildSegments children = ChildSegments::Each;
  // A leaf continues its parent bone's direction. With a surface, it runs leaf_reach of the way to
  // the last surface crossing of that ray within leaf_max parent bones (a head bone reaching into
  // the skull, a tail bone into the tail tip; the last crossing, since internal faces and separate
  // pieces give early ones); without one, or when the ray meets nothing, it is leaf_fraction of
  // the parent bone. A lone root is the point itself.
  float leaf_fraction = 0.5f;
  float leaf_reach = 0.75f;
  float leaf_max = 4.0f;
};

// Segments of the deform joints (deform empty = all), in joint order, children in index order.
std::vector<BoneSegment> bone_segments(const Skeleton& s, const std::vector<char>& deform = {},
                                       const SegmentOptions& o = {}, const TriangleBvh* surface = nullptr);

enum class Occluders {
  AllThenOwn,     // every triangle; a vertex that sees no bone that way retries with its own component's
  SameComponent,  // only triangles of the vertex's own connected component block its view
  AllTriangles,   // every triangle (the paper's and Blender's test)
  None,           // no visibility test: heat from the nearest bone
};

struct BoneHeatOptions {
  std::vector<char> deform;         // [J] joints that receive weight; empty = all
  float weld_tolerance = 1e-5f;     // x bbox diagonal (bone_heat() on a Mesh only)
  SegmentOptions segments;          // the bones heat comes from (see bone_segments)
  // c. The paper's c = 1 goes with its Laplacian's scale; Blender's row-scaled operator amounts
  // to about c = 2 on the lumped-mass system here. 4 matched the artists' weights of
  // ../shared/assets best (mean L1 within 1% over 3..5).
  double heat_scale = 4.0;
  Occluders occluders = Occluders::SameComponent;
  // true: a vertex gets heat only when its nearest bone (and the ones tied with it) is visible, as
  // in the paper and Blender; false: from the nearest of the bones it can see.
  bool nearest_only = false;
  // Blender's refinements of the paper's test (they assume consistently wound triangles): a bone
  // counts nearer when the vertex normal points away from it (the skin prefers the bone it wraps),
  // and only triangles facing the vertex block its view of a bone.
  bool normal_weighted_distance = true;
  bool front_faces_block = true;
  // Laplacian smoothing of the weights over the welded 1-ring: w <- (1 - f) w + f mean(neighbours).
  int smooth_iterations = 0;
  float smooth_factor = 0.5f;
  // Pruning after normalisation: weights below min_weight are dropped (the largest stays), then
  // the max_influences largest are kept (0 = all). Heat reaches every bone a little; artists'
  // weights do not, and glTF takes 4 per set.
  float min_weight = 0.1f;
  int max_influences = 4;
  std::function<void(const std::string&)> warn;  // receives every warning as it happens
};

struct BoneHeatReport {
  int64_t welded_vertices = 0;
  int64_t components = 0;
  int64_t blind_components = 0;     // no vertex saw a bone: heat without visibility
  int64_t blind_vertices = 0;       // vertices of those components
  int64_t unseeing_vertices = 0;    // vertices of other components that saw no bone (diffusion fills them)
  int64_t falloff_vertices = 0;     // weighted by distance falloff (isolated or left empty by the solve)
  int32_t deform_joints = 0;
  double seconds_visibility = 0, seconds_factor = 0, seconds_solve = 0;
  std::vector<std::string> warnings;
};

// Weights [V, J] for every vertex of `mesh` (welded at weld_tolerance for the computation and
// mapped back), zero columns for non-deform joints, each row summing to 1.
SkinWeights bone_heat(const Mesh& mesh, const Skeleton& s, const BoneHeatOptions& o = {},
                      BoneHeatReport* report = nullptr);

// The same on a mesh taken as is (already welded, or deliberately not).
SkinWeights bone_heat(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles, const Skeleton& s,
                      const BoneHeatOptions& o = {}, BoneHeatReport* report = nullptr);

// The cotangent stiffness matrix K (off-diagonal -(cot a + cot b) / 2 per edge, rows summing to
// 0) as (row, col, value) triplets summed over triangles, and the lumped vertex areas. Exposed for
// tests.
struct CotanLaplacian {
  std::vector<int32_t> rows, cols;
  std::vector<double> values;
  std::vector<double> areas;  // [V]
  int64_t clamped_triangles = 0;  // needles given clamped non-negative weights
};
CotanLaplacian cotan_laplacian(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles);

// Area-weighted unit vertex normals of the triangles' winding (zero for vertices in none).
std::vector<Vec3d> vertex_normals(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles);

// Connected components of the triangles' vertex graph: [V] component id, -1 for vertices in no
// triangle; ids by lowest vertex index.
std::vector<int32_t> vertex_components(int64_t num_vertices, const std::vector<Tri>& triangles, int32_t* count);

// Distance from p to segment [a, b] and the closest point.
double point_segment_distance(const Vec3d& p, const Vec3& a, const Vec3& b, Vec3d* closest);

}  // namespace pup::rig
