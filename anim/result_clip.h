#pragma once
// The optimiser's result (normalised frame, reference parameterisation) as a clip on the rig's own
// skeleton in asset units, which write_glb exports, and back.
//
// The reference poses joint j with G_j = [R(root_q) | root_t] . [R(g_j) | x_j] in the normalised
// frame, the root rotation acting about the world origin (the bbox centre). With axis-aligned rest
// frames this is, per joint, a local rotation q_j and the rest offset for non-roots, and for the
// root the rotation root_q q_root and translation R(root_q) p_root + root_t. Mapping the
// normalised frame back to the asset (a = v / scale + center) keeps rotations and multiplies
// translations by 1 / scale, plus the centre on the root.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "anim/kinematics.h"
#include "anim/optimize.h"
#include "rig/animation.h"
#include "rig/skeleton.h"

namespace pup::anim {

// normalised = (asset - center) * scale, the reference's (v - bbox centre) / longest side.
struct Normalization {
  std::array<double, 3> center{0, 0, 0};
  double scale = 1;
};

// The reference normalisation of a point set (bbox centre, 1 / longest side; scale 1 when flat).
Normalization bbox_normalization(const std::vector<rig::Vec3>& points);

// `order[i]` is the Kinematics joint that becomes clip / skeleton joint i (rig::sort_parents_first
// gives it); empty = the same indices. The clip has result.local_quats' T frames at t / fps.
rig::AnimationClip result_to_clip(const AnimationResult& result, const Kinematics& kin, const Normalization& n,
                                  double fps, const std::vector<int32_t>& order = {},
                                  const std::string& name = "animate");

// The Kinematics' rest skeleton in asset units in the same joint order, so that the clip above
// plays on it; `names` in Kinematics order (empty: joint_<i>).
rig::Skeleton kinematics_skeleton(const Kinematics& kin, const Normalization& n,
                                  const std::vector<int32_t>& order = {},
                                  const std::vector<std::string>& names = {});

// The inverse: local quaternions [T, J, 4] (x, y, z, w; the root joint's own rotation carries the
// whole root rotation), identity root_quats [T, 4] and root_trans [T, 3] such that the reference
// FK of the result reproduces the clip's joint transforms. Throws if the clip moves a non-root
// joint off its rest offset (the parameterisation cannot express it).
AnimationResult clip_to_result(const rig::AnimationClip& clip, const Kinematics& kin, const Normalization& n,
                               const std::vector<int32_t>& order = {});

}  // namespace pup::anim
