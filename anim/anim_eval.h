#pragma once
// Errors of a recovered animation against ground truth, as ../shared/clips/README.md defines
// them: mean per-vertex error and MPJPE in the normalised frame (longest side of the frame-0 bbox
// = 1), and the mean 2D joint reprojection error in pixels (optionally over the joints visible at
// frame 0). Reported per frame and averaged over t = 1..T-1 (frame 0 is the optimiser's input).
#include <cstdint>
#include <vector>

#include "anim/camera.h"
#include "core/tensor.h"

namespace pup::anim {

struct AnimGroundTruth {
  Tensor vertices;   // [T, V, 3]
  Tensor joints;     // [T, J, 3]
  Tensor joints_2d;  // [T, J, 2] pixels; undefined: projected from `joints` with the camera
  Tensor joint_visible;  // [J] 0/1 (frame-0 visibility); undefined: every joint
};

struct AnimErrors {
  std::vector<double> vertex, mpjpe, joint_2d, joint_2d_visible;  // [T] per frame
  double mean_vertex = 0, mean_mpjpe = 0, mean_joint_2d = 0, mean_joint_2d_visible = 0;  // t >= 1
  int64_t frames = 0, visible_joints = 0;
};

// pred_vertices [T, V, 3] and pred_joints [T, J, 3] in the normalised frame (any float dtype);
// `cam` projects them to pixels of the ground truth's image size. Throws on shape mismatches.
AnimErrors evaluate_animation(const Tensor& pred_vertices, const Tensor& pred_joints, const AnimGroundTruth& gt,
                              const Camera& cam);

// The trivial baseline: every frame held at the rest pose (rest_vertices [V, 3], rest_joints [J, 3]).
AnimErrors evaluate_rest_pose(const Tensor& rest_vertices, const Tensor& rest_joints, const AnimGroundTruth& gt,
                              const Camera& cam);

}  // namespace pup::anim
