#pragma once
// Skeletal animation as every stage exchanges it. A clip holds, per sampled time, the local
// transform of every joint of one Skeleton relative to its parent joint. The rest pose it is
// relative to is the skeleton itself with axis-aligned joint frames: identity rotation, unit
// scale, local translation = joint - parent joint (the root's = its position). This is the frame
// of the reference optimiser (rest local positions + local quaternions + root motion) and of the
// GLBs we write (joint nodes carry only translations; inverse bind = translate(-joint)), so a
// clip plays unchanged on any skeleton with the same joint positions.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "rig/skeleton.h"

namespace pup::rig {

using Quat = std::array<float, 4>;   // x, y, z, w (glTF order), unit length
using Mat4 = std::array<float, 16>;  // column-major like glTF: element (row r, col c) at [c * 4 + r]

struct AnimationClip {
  std::string name;
  int32_t num_joints = 0;
  std::vector<float> times;        // [T] seconds, strictly increasing, >= 0
  std::vector<Quat> rotations;     // [T*J] frame-major: (t, j) at t * J + j
  std::vector<Vec3> translations;  // [T*J] in the parent joint's frame
  std::vector<Vec3> scales;        // [T*J]
  std::string interpolation = "LINEAR";  // between samples: "LINEAR" (slerp/lerp) or "STEP"

  int32_t num_frames() const { return int32_t(times.size()); }
  float duration() const { return times.empty() ? 0.0f : times.back() - times.front(); }
  size_t at(int32_t t, int32_t j) const { return size_t(t) * size_t(num_joints) + size_t(j); }
  Quat& rotation(int32_t t, int32_t j) { return rotations[at(t, j)]; }
  const Quat& rotation(int32_t t, int32_t j) const { return rotations[at(t, j)]; }
  Vec3& translation(int32_t t, int32_t j) { return translations[at(t, j)]; }
  const Vec3& translation(int32_t t, int32_t j) const { return translations[at(t, j)]; }
  Vec3& scale(int32_t t, int32_t j) { return scales[at(t, j)]; }
  const Vec3& scale(int32_t t, int32_t j) const { return scales[at(t, j)]; }
};

// The skeleton standing still at `times` (every frame the rest pose).
AnimationClip rest_clip(const Skeleton& s, const std::vector<float>& times, const std::string& name);

// Root motion: how far the root has moved from its rest position at frame t (in the parent-less
// root frame, i.e. the mesh's frame), and the root's rotation.
Vec3 root_offset(const AnimationClip& c, const Skeleton& s, int32_t t);
Quat root_rotation(const AnimationClip& c, const Skeleton& s, int32_t t);

// Sizes, finite values, unit quaternions (within 1e-3), increasing non-negative times.
void validate(const AnimationClip& c, const Skeleton& s, const std::string& where);

// World transform of every joint at frame t (forward kinematics, parents first).
std::vector<Mat4> joint_world_transforms(const Skeleton& s, const AnimationClip& c, int32_t t);
// Linear-blend-skinning matrices at frame t: world_j * translate(-joint_j).
std::vector<Mat4> skinning_matrices(const Skeleton& s, const AnimationClip& c, int32_t t);
// Vertices deformed by LBS; rows of zero weight stay where they are.
std::vector<Vec3> skin_vertices(const std::vector<Vec3>& rest, const SkinWeights& w,
                                const std::vector<Mat4>& skinning);

// --- small transform helpers (double precision inside) ---
Mat4 mat4_identity();
Mat4 mat4_mul(const Mat4& a, const Mat4& b);
Mat4 mat4_inverse(const Mat4& m);  // general 4x4 inverse; throws on a singular matrix
Mat4 mat4_translation(const Vec3& t);
Mat4 compose_trs(const Vec3& t, const Quat& r, const Vec3& s);
// Splits an affine matrix into translation, rotation and per-axis scale (shear is lost; a
// mirroring matrix gets a negative x scale).
void decompose_trs(const Mat4& m, Vec3* t, Quat* r, Vec3* s);
Vec3 transform_point(const Mat4& m, const Vec3& p);
Vec3 transform_direction(const Mat4& m, const Vec3& d);  // no translation, not normalised
Quat quat_normalize(const Quat& q);                       // identity for a zero quaternion
Quat quat_slerp(const Quat& a, const Quat& b, float u);   // shortest path
Quat quat_mul(const Quat& a, const Quat& b);
Quat quat_from_matrix(const Mat4& m);  // rotation part, columns assumed orthonormal

}  // namespace pup::rig
