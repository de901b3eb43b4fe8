#pragma once
// glTF 2.0 (.gltf with external or data-URI buffers, .glb) in and rigged/animated GLB out.
//
// Frames: everything comes out in one scene frame, the bind pose as viewers show it. The skinned
// vertices are the stored POSITIONs mapped by the root joint's rest skinning matrix
// (world(root) * IBM(root): exporters fold the mesh node's transform, which the spec ignores for
// skinned meshes, into it, and some files offset the whole rig that way); the joints are where the
// inverse bind matrices put them, mapped the same way ("ground-truth joints come from the inverse
// bind matrices"). Unskinned meshes are baked by their node transforms; below a joint, by that
// joint's bind transform, so rigid parts on bones line up with the bind skeleton. A mesh
// instanced by several nodes gives several copies.
#include <string>
#include <vector>

#include "rig/animation.h"
#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::io {

struct GltfReadOptions {
  bool animations = true;
  // Times to sample each animation at: 0 = the union of its keyframe times (exact for LINEAR and
  // STEP), > 0 = uniformly at this rate from the first to the last key.
  float animation_fps = 0.0f;
};

struct GltfModel {
  rig::Mesh mesh;
  rig::Skeleton skeleton;              // 0 joints when the file has no skin
  rig::SkinWeights weights;            // [V, J] all JOINTS_n/WEIGHTS_n sets, rows renormalised
  // [J] the file's inverse bind matrices re-based onto the frame above (skeleton order):
  // joints[j] is the translation of inverse(inverse_bind[j]).
  std::vector<rig::Mat4> inverse_bind;
  std::vector<int32_t> joint_node;     // [J] glTF node index of each joint
  // Clips re-expressed on `skeleton` (rig/animation.h convention), so that FK + LBS with
  // inverse bind = translate(-joint) reproduces the file's animation on `mesh`.
  std::vector<rig::AnimationClip> animations;
  std::vector<std::string> warnings;   // what was approximated or dropped (also in mesh.warnings)

  bool has_skin() const { return skeleton.num_joints() > 0; }
};

// Reads .gltf or .glb (told apart by the magic bytes).
GltfModel read_gltf(const std::string& path, const GltfReadOptions& opts = {});

struct GlbWriteOptions {
  // Influences per vertex: the strongest ones, renormalised, in JOINTS_n/WEIGHTS_n sets of 4
  // (4 -> one set, 8 -> two, ...).
  int influences = 4;
  std::vector<rig::AnimationClip> animations;
  // Files the output must not replace (the mesh's own source is always protected).
  std::vector<std::string> inputs;
  std::string generator = "puppeteer-cpp";
};

// Writes a GLB of `mesh` (every vertex in its original order, UVs, normals, vertex colours,
// materials and textures) skinned to `skeleton` (one node per joint, named, local translations,
// inverse bind matrices translate(-joint)), plus the clips in `opts.animations` (a rotation
// channel per joint, translation for the root and for joints that move off their rest offset,
// scale where it is not 1). Vertices without any weight are bound to their nearest joint (glTF
// requires normalised weights). An empty skeleton writes a static GLB. Atomic; never overwrites
// the mesh's source or any of `opts.inputs`.
void write_glb(const std::string& path, const rig::Mesh& mesh, const rig::Skeleton& skeleton,
               const rig::SkinWeights& weights, const GlbWriteOptions& opts = {});

// The GLB bytes write_glb would write.
std::vector<uint8_t> encode_glb(const rig::Mesh& mesh, const rig::Skeleton& skeleton,
                                const rig::SkinWeights& weights, const GlbWriteOptions& opts = {});

}  // namespace pup::io
