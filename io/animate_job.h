#pragma once
// The setup of an animation job, shared by `puppeteer animate` and the embedding API: the rig in
// the optimiser's normalised frame (from a skinned model or a ../shared/clips case), the video as
// working-size tensors (from a frames folder or from images already in memory, identically), the
// side inputs (tracks, flow, depth) and the built-in point tracking that turns them into the
// optimiser's VideoTargets. Nothing here prints.
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "anim/camera.h"
#include "anim/optimize.h"
#include "anim/result_clip.h"
#include "core/tensor.h"
#include "io/clip_case.h"
#include "io/frames.h"
#include "io/image.h"
#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::io {

// A rig as the optimiser poses it (rm, normalised) and as the output GLB gets it (asset units).
struct AnimationRig {
  anim::RiggedMesh rm;
  anim::Normalization norm;
  rig::Mesh mesh;              // what the GLB gets (asset units)
  rig::Skeleton skeleton;      // parents-first, asset units
  rig::SkinWeights weights;    // [V, J] in skeleton order
  std::vector<int32_t> order;  // skeleton joint i = Kinematics joint order[i]
  std::vector<std::string> warnings;
};

// Per-vertex albedo [V, 3]: material base colour x texture at the vertex's UV (nearest texel) x
// vertex colour, a per-vertex approximation of the reference's per-face texture atlas.
Tensor vertex_albedo(const rig::Mesh& m);

// The rig of a skinned model (a rigged GLB, or a mesh with the API's Rig); vertices without weight
// follow their nearest joint.
AnimationRig animation_rig(const rig::Mesh& mesh, const rig::Skeleton& skeleton, const rig::SkinWeights& weights);

// The case's own normalised rig (its README's "Rest mesh for the optimizer"); `glb_mesh` lends its
// materials when its vertices and triangles are the case's (may be null).
AnimationRig animation_rig_from_case(const ClipCase& c, const rig::Mesh* glb_mesh);

// A per-pixel field [H, W, C] at the source frames' size resampled (bilinear, zero outside) to the
// working square the frames were padded and resized to, values multiplied by `value_scale`.
Tensor to_working_size(const Tensor& field, const VideoFrames& vf, int64_t S, double value_scale);

// [T, J, 2] joint tracks from a CoTracker-style .npy ([T', J, 2] or [1, T', J, 2], T' >= T), mapped
// from source to working pixels.
Tensor load_joint_tracks(const std::string& path, int64_t T, int32_t J, const VideoFrames& vf);

struct AnimateTargetOptions {
  int64_t size = 256;            // working size (vf's)
  bool use_rgb = true;
  double fps = 10;
  int64_t vertex_tracks = 1000;  // built-in tracker: visible vertices to track
  uint64_t seed = 0;             // which visible vertices
  std::string tracks_file;       // CoTracker .npy instead of the built-in tracker
  std::string flow_dir;          // T-1 .flo files
  std::string depth_file;        // [T, H, W] .npy
};

struct AnimateTargets {
  anim::VideoTargets targets;
  int64_t vertex_tracks = 0;        // tracked vertices (built-in tracker)
  std::vector<std::string> inputs;  // side-input files the outputs must not replace
};

// The frames [T', s, s, 3] (T' >= T) at another working size s: the built-in tracker runs near the
// source resolution, where Lucas-Kanade is far more precise than at the optimiser's size.
using FramesAtSize = std::function<Tensor(int64_t s)>;

// The optimiser's targets for `vf` (its first T frames, T = vf.rgb.size(0)) seen by `cam` (image
// size = o.size): masks, RGB, flow, depth, frame-0 joint visibility and 2D tracks.
AnimateTargets animate_targets(const AnimationRig& r, const VideoFrames& vf, const anim::Camera& cam,
                               const AnimateTargetOptions& o, const FramesAtSize& frames_at);

// The first T frames of vf (rgb and mask), T >= 1.
void keep_frames(VideoFrames& vf, int64_t T);

}  // namespace pup::io
