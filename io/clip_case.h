#pragma once
// One reference clip of ../shared/clips (format refvideo-gt-v1, see its README): camera.json,
// gt.json and the gt.bin arrays it indexes by offset, plus the frame and mask paths, as plain
// structs and tensors. Errors name the file and the field.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "anim/camera.h"
#include "core/tensor.h"

namespace pup::io {

struct ClipCaseOptions {
  int64_t max_frames = 0;  // > 0: keep only the first max_frames frames of every per-frame array
};

struct ClipCase {
  std::string dir, name;
  std::string asset, asset_file, clip, mode;  // mode: "rest" or "clipstart"
  double fps = 10, speed = 1;
  int64_t num_frames = 0, num_joints = 0, num_vertices = 0, num_faces = 0;
  std::vector<std::string> joint_names;  // [J]
  std::vector<int32_t> parents;          // [J], -1 for roots; not necessarily parents-first
  int32_t root_joint = -1;
  std::vector<uint8_t> joint_visible0, joint_visible0_strict;  // [J]
  std::vector<std::string> frame_files, mask_files;            // [T] each, sorted
  std::string frames_dir, masks_dir;

  anim::CameraDesc camera;
  int64_t image_size = 512;
  std::array<double, 3> norm_center{0, 0, 0};  // normalised = (asset - center) * scale
  double norm_scale = 1;

  // gt.bin, every per-frame array cut to num_frames.
  Tensor vertices;          // [T, V, 3] f32
  Tensor joint_positions;   // [T, J, 3] f32
  Tensor joint_world_matrices;  // [T, J, 4, 4] f32 row-major
  Tensor local_quats_delta;     // [T, J, 4] f32 x, y, z, w
  Tensor global_quats_delta;    // [T, J, 4] f32
  Tensor joints_2d;         // [T, J, 2] f32 pixels
  Tensor joints_depth;      // [T, J] f32
  Tensor faces;             // [F, 3] i64
  Tensor skin_joints;       // [V, 4] i64
  Tensor skin_weights;      // [V, 4] f32
  Tensor vertex_visible0;   // [V] u8

  bool clipstart() const { return mode == "clipstart"; }
};

// Throws pup::Error naming the file: a missing or malformed camera.json / gt.json, an array whose
// offset, dtype or size does not fit gt.bin, missing frames.
ClipCase read_clip_case(const std::string& dir, const ClipCaseOptions& opts = {});

// Dense skinning weights [V, J] f32 from skin_joints / skin_weights (rows as stored: sum 1, or 0
// for static vertices).
Tensor clip_case_dense_weights(const ClipCase& c);

}  // namespace pup::io
