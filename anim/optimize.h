#pragma once
// The video-guided animation optimiser (spec 5.3-5.5): per-frame local joint quaternions, root
// quaternion and root translation for frames 1..T-1 (frame 0 fixed at the rest pose), fitted so
// that the skinned, rendered mesh follows the video. Losses: RGB, mask BCE, optional depth and
// flow, joint and vertex reprojection against 2D tracks with frame-0 visibility, plus the
// regularisers of anim/kinematics.h; weights calibrated at iteration 0 from the ratios; AdamW with
// warm-up and linear decay, global gradient clipping, adaptive reset to the best parameters (which
// are what is returned). Everything lives in the normalised frame: rest mesh centred on its bbox
// with longest side 1, as the reference does.
#include <cstdint>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "anim/camera.h"
#include "anim/kinematics.h"
#include "anim/raster.h"
#include "core/tensor.h"

namespace pup::anim {

// The rig the optimiser poses, already normalised.
struct RiggedMesh {
  Tensor vertices;  // [V, 3] rest positions (f32 or f64)
  Tensor faces;     // [F, 3] i64
  Tensor colors;    // [V, 3] vertex colours in [0, 1] (undefined: 0.8 grey)
  Tensor weights;   // [V, J] skinning weights, rows summing to 1
  Kinematics kin;   // rest joints and parents
};

// What the video says. Every image tensor is [T, S, S, ...] at the camera's image size.
struct VideoTargets {
  Camera camera;
  Tensor rgb;             // [T, S, S, 3] in [0, 1]; undefined: no RGB term
  Tensor mask;            // [T, S, S] foreground in {0, 1} (required)
  Tensor joint_tracks;    // [T, J, 2] pixels (u right, v down); undefined: no joint term
  Tensor joint_visible;   // [J] 0/1; undefined: from frame-0 ray casting (anim/visibility.h)
  Tensor vert_tracks;     // [T, N, 2] pixels; undefined: no vertex term
  Tensor vert_track_ids;  // [N] i64 rest-vertex index of each vertex track
  Tensor vert_visible;    // [N] 0/1; undefined: from frame-0 ray casting
  Tensor track_valid;     // optional [T, J] / ignored when undefined: tracker confidence per frame
  Tensor vert_track_valid;  // optional [T, N]: the same for the vertex tracks
  Tensor flow;            // [T-1, S, S, 2] optional, pixels, frame t -> t+1
  Tensor depth;           // [T, S, S] optional, relative (inverse-depth-like) as mono depth nets give
  double fps = 10;
  int64_t num_frames() const;
};

// Loss-weight ratios of the calibration (the reference CLI defaults): each term starts at
// ratio x L_rgb. When there is no RGB term, the mask term is the reference (weight 1).
struct LossRatios {
  double mask = 1.0, joint = 1.5, vert = 3.0, depth = 0.8, flow = 0.8;
};

struct OptimizeProgress {
  int iter = 0, iters = 0;
  double loss = 0, best = 0;
  std::vector<std::pair<std::string, double>> terms;  // weighted value of every active term
  int resets = 0;
  double elapsed_s = 0, eta_s = 0;
};

struct OptimizeOptions {
  int iters = 200;             // the reference demo's --iter
  double lr = 2e-3, min_lr = 1e-5;
  // Not in the reference: the peak lr when there is no RGB term (masks + tracks), 0: lr. On the
  // eight ../shared/clips cases (128^2, 120 iterations, built-in tracks) 5e-3 lowered the mean 2D
  // joint error from 10.99 to 10.70 px and the 3D vertex error from 0.0557 to 0.0548; 1e-2 gave
  // 10.89 px and 0.0559. The reference's 2e-3 stays for RGB, where it was tuned.
  double lr_masks = 5e-3;
  int warmup = 20;
  double weight_decay = 0.01;  // AdamW, on quaternions and translations as the reference does
  double clip_norm = 1.0;
  double reset_factor = 2.0;   // restore the best when the loss exceeds factor x best ...
  int patience = 40;           // ... or after this many iterations without improvement
  LossRatios ratios;
  RegularizerWeights reg;
  bool use_rgb = true, use_mask = true, use_depth = true, use_flow = true;
  // Not in the reference: weight of mean sin^2(theta / 2) of every local and root rotation of
  // frames 1..T-1 against the rest pose, meant for masks + 2D tracks, which leave rotations
  // towards and away from the camera unconstrained. Off by default: on Fox_Walk (12 frames, 128^2,
  // ground-truth tracks) weights 1 and 10 did not lower the 3D error, and on the synthetic tube
  // it tripled it.
  double rest_prior = 0;
  // Not in the reference: a prior against the root sliding along the view ray, which masks and 2D
  // tracks barely see (the silhouette only changes scale). The term is view_depth_drift
  // (anim/losses.h) of the normalised frame's origin, which the root translation moves and the
  // root rotation (about that origin) leaves in place: the mean over frames 1..T-1 of the squared
  // relative change of its camera-space depth against frame 0. Its weight is depth_drift x the
  // reference term's iteration-0 value (the term itself starts at 0, so it cannot be calibrated
  // from its own value) and it is listed in AnimationResult::calibration as "depth_drift". 0: off.
  // On the eight ../shared/clips cases (masks + built-in tracks, 128^2, 120 iterations, with
  // lr_masks 5e-3) weights 30 / 100 / 300 gave a mean 3D vertex error of 0.0497 / 0.0492 /
  // 0.0495 against 0.0548 without, and a 2D joint error of 10.67 / 10.63 / 10.61 px against
  // 10.70 (Fox_Walk 0.0708 -> 0.0583). The same prior on the skeleton's mean depth instead of the
  // root's lowered the 3D error as much but raised the 2D error with the weight.
  double depth_drift = 100;
  RasterSettings raster;
  Shading shading;
  // Called after every iteration; return false to cancel (the best parameters so far are kept).
  std::function<bool(const OptimizeProgress&)> progress;
  // Iterations whose loss is replaced by NaN: exercises the recovery path (tests only).
  std::vector<int> inject_nan_at;
};

struct AnimationResult {
  Tensor local_quats;  // [T, J, 4] x, y, z, w (frame 0 identity), normalised
  Tensor root_quats;   // [T, 4]
  Tensor root_trans;   // [T, 3]
  double best_loss = 0;
  int best_iter = 0, iters_run = 0, resets = 0, nan_resets = 0;
  bool cancelled = false;
  std::vector<double> loss_history;                          // total per iteration
  std::vector<std::pair<std::string, double>> calibration;   // term -> weight chosen at iteration 0
  std::vector<std::pair<std::string, double>> initial_terms; // term -> unweighted value at iteration 0
  std::vector<double> lr_history;                            // lr used at each iteration's step
  // Seconds spent per phase over the whole run: "pose" (FK + LBS), "render", "losses" (data terms
  // and regularisers), "backward" (the whole reverse sweep, render included), "step" (clip + AdamW);
  // the same names prefixed "cpu." give process CPU seconds (all threads).
  std::vector<std::pair<std::string, double>> timing;
};

// Terms are named "rgb", "mask", "depth", "flow", "proj_joint", "proj_vert" (the reference's keys).
double loss_ratio(const LossRatios& r, const std::string& term);
// The iteration-0 calibration: the reference term gets weight 1 and every other term with value
// > 1e-8 gets L_ref / L_term x ratio, so that it starts at ratio x L_ref; terms at or below 1e-8
// (or all of them when L_ref itself is) keep their ratio as weight.
std::vector<std::pair<std::string, double>> calibrate_loss_weights(
    const std::vector<std::pair<std::string, double>>& values, const LossRatios& r, const std::string& reference);
// The lr of the reference schedule at scheduler step k (warm-up from min_lr to lr over `warmup`
// steps, then linear decay to min_lr at step iters).
double schedule_lr(const OptimizeOptions& o, int64_t step);

// Throws pup::Error for inconsistent inputs (sizes, frames, joints, tracks out of range).
AnimationResult optimize_animation(const RiggedMesh& rig, const VideoTargets& video,
                                   const OptimizeOptions& opts = {});

// FK + LBS of a result on the rig: vertices [T, V, 3] and joint positions [T, J, 3].
std::pair<Tensor, Tensor> pose_result(const RiggedMesh& rig, const AnimationResult& r);

}  // namespace pup::anim
