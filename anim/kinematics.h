#pragma once
// Skeletal kinematics of the reference optimiser (spec 5.3): per-frame local joint quaternions
// composed down the tree with the Hamilton product, a global root transform applied about the
// world origin on top of the root joint's own rotation, and linear blend skinning with the
// inverse bind matrices of the world-aligned rest pose. Plus the three regularisers of spec 5.4.
//
// Quaternions are (x, y, z, w) as in core/ops/quat.h. The reference and its fixtures store
// (w, x, y, z): convert with quat_from_wxyz / quat_to_wxyz at the boundary.
//
// The fused ops (joint_transforms, linear_blend_skinning) run in double per frame with a
// closed-form backward; each has a *_composite twin built from small core ops that computes the
// same function and is what the fused ops are tested against.
#include <cstdint>
#include <utility>
#include <vector>

#include "core/tensor.h"
#include "rig/skeleton.h"

namespace pup::anim {

// The joint tree and its rest pose. Rest joint frames have the identity rotation, so the bind
// matrix of joint j is [I | p_j] (the reference's FK of identity quaternions).
struct Kinematics {
  std::vector<int32_t> parents;  // [J], -1 for the root; any index order
  int32_t root = -1;
  // Breadth-first from the root, children in index order (the reference's traversal), so
  // parents always come before their children here even when the indices do not.
  std::vector<int32_t> order;
  std::vector<double> rest_joints;   // [J*3] rest positions
  std::vector<double> rest_offsets;  // [J*3] p_j - p_parent; the root keeps its position

  int32_t num_joints() const { return int32_t(parents.size()); }
};

// Throws unless `parents` is one tree (a single -1, every joint reachable from it).
Kinematics make_kinematics(const std::vector<int32_t>& parents, const Tensor& joints_rest);
Kinematics make_kinematics(const rig::Skeleton& s);

Tensor rest_local_positions(const Kinematics& k, DType t = DType::F32);  // [J, 3]
Tensor bind_matrices_inv(const Kinematics& k, DType t = DType::F32);     // [J, 4, 4]

// [..., 4, 4] of [R(normalize(q)) | t]: the reference quat_to_transform_matrix.
Tensor rigid_transforms(const Tensor& q, const Tensor& t);

// The reference forward_kinematics: global quaternions [T, J, 4] (products, not re-normalised)
// and positions [T, J, 3] of local quaternions [T, J, 4], before any root transform.
std::pair<Tensor, Tensor> forward_kinematics(const Kinematics& k, const Tensor& local_quats);

// World transform of every joint, [T, J, 4, 4] = [R(root_q) | root_t] . [R(g_j) | x_j] with
// (g, x) from forward_kinematics. root_quat [T, 4] and root_trans [T, 3] may be undefined
// (identity / zero). Fused: one node, differentiable in all three tensors.
Tensor joint_transforms(const Kinematics& k, const Tensor& local_quats, const Tensor& root_quat,
                        const Tensor& root_trans);
Tensor joint_transforms_composite(const Kinematics& k, const Tensor& local_quats,
                                  const Tensor& root_quat, const Tensor& root_trans);

// Translation column of transforms [..., 4, 4] -> [..., 3] (the tracked joint positions).
Tensor joint_positions(const Tensor& transforms);

// LBS, [T, V, 3]: v' = sum_j w_vj (G_j B_j^-1) [v; 1] for transforms G [T, J, 4, 4], inverse
// binds [J, 4, 4] (a constant), weights [V, J] and rest vertices [V, 3]. Fused: zero weights are
// skipped, differentiable in the transforms, the weights and the vertices.
Tensor linear_blend_skinning(const Tensor& transforms, const Tensor& bind_inv, const Tensor& weights,
                             const Tensor& vertices);
Tensor linear_blend_skinning_composite(const Tensor& transforms, const Tensor& bind_inv,
                                       const Tensor& weights, const Tensor& vertices);

// ---- Regularisers (spec 5.4). Inputs are the normalised quaternions of all T frames. ----------

// The reference quat_log [..., 4] -> [..., 3] with its clamps kept: q normalised (norm clamped at
// 1e-6), w clamped to +-(1 - 1e-6), half-angle acos|w| times xyz / |xyz| (xyz itself when
// |xyz| < 1e-6), sign of w. Unlike core quat_log it saturates at a half-angle of ~1.4e-3 for small
// rotations, which the reference's acceleration term sees; kept for fidelity.
Tensor quat_log_reference(const Tensor& q);

// The reference geodesic_loss: 2 acos(|<n(a), n(b)>|), dot clamped to +-(1 - 1e-6), [...].
Tensor geodesic_angle(const Tensor& a, const Tensor& b);

// mean(theta^2) over frames t -> t+1 of quats [T, J, 4].
Tensor rotation_smoothness(const Tensor& quats);
// mean((omega_{t+1} - omega_t)^2), omega_t = quat_log_reference(q_t^-1 q_{t+1}).
Tensor rotation_acceleration(const Tensor& quats);
// Sum over non-root joints of mean_{t,4}((r_{t+1} - r_t)^2), r_t = q_parent^-1 q_j (local quats).
Tensor joint_coherence(const Kinematics& k, const Tensor& quats);
// (mean((p_{t+1} - p_t)^2) over all elements, mean(theta^2) of the root quaternions [T, 4]).
std::pair<Tensor, Tensor> root_motion(const Tensor& root_quats, const Tensor& root_trans);

struct Regularizers {
  Tensor rot_smooth, rot_acc, coherence, root_pos, root_quat;
};
Regularizers regularizers(const Kinematics& k, const Tensor& quats, const Tensor& root_quats,
                          const Tensor& root_trans);

// The reference CLI defaults.
struct RegularizerWeights {
  double smooth = 0.2;     // --smooth_weight
  double coherence = 10;   // --coherence_weight
  double root = 1.0;       // --root_smooth_weight
};
// smooth (rot_smooth + 10 rot_acc) + coherence coherence + root (root_pos + root_quat).
Tensor regularizer_total(const Regularizers& r, const RegularizerWeights& w = {});

}  // namespace pup::anim
