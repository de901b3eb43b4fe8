#pragma once
// SkeletonGPT's token vocabulary and the reference's way from generated ids to a RigNet rig
// (spec 2.5-2.7, PUP skeletongen.py, save_utils.py, demo.py), reproduced operation by operation so
// the joints, their order, the root and the text come out as the reference writes them:
//
//   ids: 0 <bos>, 1 <eos>, 2 <pad>, 3.. values v = id - 3 (coordinate bins and parent indices)
//   output_values   buffer of generate_length <eos>, ids copied in, first and last slot dropped,
//                   specials -> -1, values -> v
//   detokenize      groups of 4 (x, y, z, parent; parent 0 = root, p -> joint p-1) or 6 (bone:
//                   parent xyz, child xyz); coordinate -0.5 + v/128 stored as float16
//   unique          np.unique over the bone end points: joints re-sorted lexicographically by
//                   (x, y, z) and deduplicated, bones re-indexed, self-loops dropped
//   merge           duplicates closer than 0.0025 (float16 norm, as numpy computes it on the
//                   float16 joints), then connectivity: closest components merged below 0.02 or
//                   bridged by a bone
//   root / hier     joint tokens: first of Python's set(parents) - set(children) in CPython's
//                   iteration order; bone tokens: the first bone's parent (hier order) or the
//                   joint nearest the mesh centroid (MagicArticulate spatial order)
//   denormalise     (J * pc_scale in float16) + pc_center, / scale + center in float32
//   RigNet txt      joint{i} names in index order, %.8f, root line, hier lines
//
// Failures the reference reports as None (bad length, parent out of range, no bone) come back as
// valid = false with the reason; so does the case where the reference would crash (every bone a
// self-loop).
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::rig {

inline constexpr int64_t kTokenBos = 0, kTokenEos = 1, kTokenPad = 2, kTokenValueOffset = 3;
inline constexpr int64_t kCoordBins = 128;

enum class TokenLayout { Joint, Bone };
int64_t tokens_per_group(TokenLayout layout);  // 4 or 6
inline bool is_special_token(int64_t id) { return id == kTokenBos || id == kTokenEos || id == kTokenPad; }

// -0.5 + v / bins, computed in float32 and rounded to float16 (the reference's continuous_coors).
float coord_from_value(int64_t value, int64_t bins = kCoordBins);
// The bin whose lower edge is at or below c: floor((c + 0.5) bins), clamped to [0, bins).
int64_t value_from_coord(float c, int64_t bins = kCoordBins);

// SkeletonGPT.generate's buffer handling (see above): generate_length - 2 entries.
std::vector<int64_t> output_values(const std::vector<int64_t>& generated, int64_t generate_length);

using BoneCoords = std::vector<std::array<Vec3, 2>>;  // (parent, child) end points per bone

struct Detokenized {
  bool valid = false;
  std::string reason;  // why not, when invalid
  BoneCoords bones;
};
// values as output_values gives them; -1 entries are skipped before grouping.
Detokenized detokenize(const std::vector<int64_t>& values, TokenLayout layout, int64_t bins = kCoordBins);

using Bone = std::array<int32_t, 2>;  // (parent, child) joint indices

struct JointGraph {
  std::vector<Vec3> joints;
  std::vector<Bone> bones;
  int32_t root = -1;  // tracked through merges when >= 0 (hierarchical variants)
};

// pred_joints_and_bones: np.unique(rows) of all end points; self-loop bones dropped.
JointGraph unique_joints_and_bones(const BoneCoords& bones);
// merge_duplicate_joints_and_fix_bones (root-aware when g.root >= 0), which ends with
// ensure_connectivity(.., 8 * tolerance, joints.size()).
JointGraph merge_duplicate_joints(const JointGraph& g, double tolerance = 0.0025);
// ensure_skeleton_connectivity: cdist in float64, BFS components in index order, first strict
// minimum; gives up after max_iterations + 1 rounds as the reference does.
JointGraph ensure_connectivity(const JointGraph& g, double merge_threshold, int64_t max_iterations);

// The demo's transform_params: the mesh's normalisation to the +-0.9995 cloud (center, scale) and
// the cloud's bounding box relating it to joint space (pc_center, pc_scale).
struct JointFrame {
  Vec3 center{0, 0, 0};
  float scale = 1;
  Vec3 pc_center{0, 0, 0};
  float pc_scale = 1;
  static JointFrame from_params(const std::array<float, 8>& p);  // [center, scale, pc_center, pc_scale]
};
// (J * pc_scale + pc_center) / scale + center with numpy 1.26's types: the product is float16
// (pc_scale rounded to float16 first), the rest float32.
std::vector<Vec3> denormalize_joints(const std::vector<Vec3>& joints, const JointFrame& frame);

// A RigNet hierarchy: root and parent per joint (-1 for the root and for joints no bone reaches),
// and the hier lines (parent, child) in the order the reference writes them.
struct RigHierarchy {
  int32_t root = -1;
  std::vector<int32_t> parents;
  std::vector<Bone> hier;
};
// save_skeleton_to_txt_joint: root = first of set(parents) - set(children) in CPython 3.10's set
// order (else the first bone's parent); parent = first bone listing the child.
RigHierarchy hierarchy_joint_token(const std::vector<Bone>& bones, int32_t num_joints);
// save_skeleton_to_txt with hier_order: the given root, parents from the first bone listing each.
RigHierarchy hierarchy_from_bones(const std::vector<Bone>& bones, int32_t num_joints, int32_t root);
// save_skeleton_to_txt without hier_order: root = joint nearest `centroid` (float64 distances),
// parents by BFS over the bones in listing order.
RigHierarchy hierarchy_spatial(const std::vector<Vec3>& joints, const std::vector<Bone>& bones,
                               const std::array<double, 3>& centroid);
// The first element CPython 3.10 iterates from set(a) - set(b) (lists of non-negative ints), or
// -1 when the difference is empty. Exposed for tests.
int64_t python_set_difference_first(const std::vector<int64_t>& a, const std::vector<int64_t>& b);

// "joints joint{i} x y z" (%.8f), "root ...", "hier ..." lines, newline-terminated.
std::string format_rignet_txt(const std::vector<Vec3>& joints, const RigHierarchy& h);

// The rig as a parents-first Skeleton named joint{i} after the file order. Joints the hierarchy
// leaves unreachable (a parent cycle, or a disconnected part) are attached by BFS over the bones,
// then to the root, so the result is always a tree.
Skeleton to_skeleton(const std::vector<Vec3>& joints, const RigHierarchy& h, const std::vector<Bone>& bones);

enum class RootRule { JointToken, Hierarchical, Spatial };

struct PostprocessOptions {
  TokenLayout layout = TokenLayout::Joint;
  RootRule root = RootRule::JointToken;
  int64_t generate_length = 406;  // the decoder's max_length - cond_length
  int64_t bins = kCoordBins;
  double merge_tolerance = 0.0025;
  JointFrame frame;                          // identity: joints stay in the normalised frame
  std::array<double, 3> mesh_centroid{0, 0, 0};  // RootRule::Spatial: mean of the mesh vertices
};

struct SkeletonPostprocess {
  bool valid = false;
  std::string reason;
  std::vector<int64_t> values;  // output_values
  BoneCoords bone_coords;       // detokenized
  JointGraph unique, merged;    // normalised frame (float16 values)
  std::vector<Vec3> denorm_joints;
  RigHierarchy hierarchy;
  std::string rig_txt;
  Skeleton skeleton;  // parents first, denormalised
};

// The whole chain from generate()'s ids (the model's first prediction included) to the rig.
SkeletonPostprocess postprocess_tokens(const std::vector<int64_t>& generated, const PostprocessOptions& opts);

}  // namespace pup::rig
