#pragma once
// Puppeteer as a library: load a mesh, rig it, skin it to a given skeleton, write a rigged GLB.
//
// Contract: no function here throws (every library error comes back as a Status with its
// message), prints, or keeps state between calls. `threads` applies to the calling thread for the
// duration of one call and is restored afterwards. Callbacks run on the calling thread.
//
// Memory: every job's options have `memory_budget` (bytes, 0 = unlimited). The call first
// estimates its peak (checkpoint tensors at the chosen precision plus activations from the mesh,
// points, resolution, frames and image size) and refuses with StatusCode::ResourceExhausted
// ("needs about X MiB, budget Y MiB") when it cannot fit; while it runs, a large tensor
// allocation that would take the library's tensor memory past the budget fails the call with the
// same code. That running count is process-wide: concurrent calls in one process share it (and
// the tightest active budget applies to all of them), so give concurrent jobs one budget for
// their sum, or run them in separate processes.
#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

// The value types are the library's own (std-only headers installed beside this one), so results
// pass to and from the rest of the code base without copies.
#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace puppeteer {

using Mesh = pup::rig::Mesh;
using Skeleton = pup::rig::Skeleton;
using SkinWeights = pup::rig::SkinWeights;

// A skeleton with the weights that bind `mesh` to it ([V, J], rows summing to 1).
struct Rig {
  Skeleton skeleton;
  SkinWeights weights;
  std::vector<std::string> warnings;  // what the rigger approximated (also sent to the log callback)
};

enum class StatusCode {
  Ok = 0,
  InvalidInput = 1,  // the input or an argument was rejected (bad file, bad option); see message
  Cancelled = 2,     // the progress callback returned false
  Internal = 3,      // an unexpected failure (out of memory, a bug)
  ResourceExhausted = 4,  // the call does not fit its memory_budget; see message
};

class Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}
  bool ok() const { return code_ == StatusCode::Ok; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }

 private:
  StatusCode code_ = StatusCode::Ok;
  std::string message_;
};

// A value or the Status saying why there is none. value() on a failed Result is a precondition
// violation (check ok() first).
template <class T>
class Result {
 public:
  Result(T value) : value_(std::move(value)) {}
  Result(Status status) : status_(std::move(status)) {}
  bool ok() const { return status_.ok() && value_.has_value(); }
  const Status& status() const { return status_; }
  T& value() & { return *value_; }
  const T& value() const& { return *value_; }
  T&& value() && { return std::move(*value_); }
  T* operator->() { return &*value_; }
  const T* operator->() const { return &*value_; }

 private:
  Status status_;
  std::optional<T> value_;
};

enum class LogLevel { Info, Warning };

// `stage` names the step ("skeleton", "skinning", "write"), `fraction` is in [0, 1] within it.
// Returning false cancels the call, which then returns StatusCode::Cancelled.
using ProgressFn = std::function<bool(const std::string& stage, float fraction)>;
using LogFn = std::function<void(LogLevel level, const std::string& message)>;

struct LoadOptions {
  LogFn log;  // receives the reader's warnings
};

enum class Detail { Low, Medium, High };

struct SkinOptions {
  int threads = 0;         // 0 = the calling thread's current OpenMP setting
  int max_influences = 4;  // per vertex after pruning (0 = all)
  size_t memory_budget = 0;  // bytes, 0 = unlimited (see the top of this file)
  ProgressFn progress;
  LogFn log;
};

struct RigOptions {
  int joints = 0;  // target joint count; 0 = automatic from `detail`
  Detail detail = Detail::Medium;
  bool symmetry = true;  // pair and name mirrored limbs when the shape has a mirror plane
  int threads = 0;       // 0 = the calling thread's current OpenMP setting
  int max_influences = 4;
  size_t memory_budget = 0;  // bytes, 0 = unlimited
  ProgressFn progress;
  LogFn log;
};

// The neural rigger: Puppeteer's skeleton generator and skinning network, from checkpoints
// (.pth or safetensors: the official files or `puppeteer convert` output). Each model is loaded
// for the call and released before the next one, so peak memory is the larger of the two.
// The skinning models have 70 joint slots. A larger skeleton is skinned by bone heat with a
// warning (Fallback; the reference silently skips it) or refused as InvalidInput (Error).
enum class JointLimit { Fallback, Error };

struct NeuralRigOptions {
  std::string skeleton_weights, skin_weights;  // required
  std::string precision = "f32";  // f32 | bf16 | int8: storage of the large weight matrices
  uint64_t seed = 0;              // point sampling
  int points = 8192;              // input point cloud size
  int resolution = 128;           // watertight shell grid
  int threads = 0;                // 0 = the calling thread's current OpenMP setting
  size_t memory_budget = 0;       // bytes, 0 = unlimited
  ProgressFn progress;
  LogFn log;
  JointLimit joint_limit = JointLimit::Fallback;  // a generated skeleton over the skinning slots
};

// The skinning network alone, for a skeleton the caller gives (over the model's joint slots:
// see joint_limit).
struct NeuralSkinOptions {
  std::string skin_weights;       // required: the skinning checkpoint (.pth or safetensors)
  std::string precision = "f32";  // f32 | bf16 | int8
  uint64_t seed = 0;              // point sampling
  int points = 8192;
  int resolution = 128;
  int threads = 0;
  size_t memory_budget = 0;       // bytes, 0 = unlimited
  ProgressFn progress;            // stage "skinning"
  LogFn log;
  JointLimit joint_limit = JointLimit::Fallback;
};

// An 8-bit RGBA image, row-major, row 0 at the top: rgba.size() == width * height * 4. Alpha that
// is not everywhere opaque marks the foreground; opaque frames are keyed from a white background.
struct Image {
  int width = 0, height = 0;
  std::vector<uint8_t> rgba;
};

// The camera of a video: a named reference view, or a pose (look-at or OpenGL world-to-camera
// matrix), in the frame of the rest mesh normalised to its bounding box (centre at the origin,
// longest side 1), the convention of the clips in ../shared/clips (their camera.json reads into
// this with load_video).
struct Camera {
  std::string view = "front";  // front back left right front_left front_right back_left back_right
  double fov_deg = 0;          // vertical field of view; 0 = the reference's
  int width = 0, height = 0;   // image size the camera was described for (square; 0 = unset)
  double znear = 0.1, zfar = 100;
  std::optional<std::array<double, 3>> position, look_at, up;
  std::optional<std::array<double, 16>> world_to_camera_gl;  // row-major, OpenGL axes
  std::optional<std::array<double, 9>> R_w2c;                // PyTorch3D axes, with T
  std::optional<std::array<double, 3>> T;
  std::optional<std::array<double, 16>> blender_matrix_world;  // with blender_x_fov
  double blender_x_fov = 0;
  std::optional<std::array<double, 3>> light_position;
};

// Frames of the model moving, in memory: all of one size (any, padded to a square and resized to
// AnimateOptions::size), optional masks (one per frame, same size, foreground where grey >= 128).
struct Video {
  std::vector<Image> frames;
  std::vector<Image> masks;
  Camera camera;
  double fps = 10;
  std::vector<std::string> names;  // optional, one per frame: used in messages (load_video: paths)
};

struct VideoLoadOptions {
  std::string masks_dir;    // optional folder of masks (sorted by name, one per frame)
  std::string camera_file;  // optional camera.json; default: the front view
  double fps = 10;
  int max_frames = 0;       // keep only the first N (0 = all)
};

// Per-frame local joint transforms on the rig's skeleton (its joint order), relative to the rest
// pose with axis-aligned joint frames (identity rotation, translation = joint - parent joint):
// frame t, joint j at [t * num_joints + j]. Only the root's translation moves (root motion);
// frame 0 is the rest pose.
struct Animation {
  std::string name = "animate";
  double fps = 10;
  int32_t num_joints = 0;
  std::vector<float> times;                         // [T] seconds
  std::vector<std::array<float, 4>> rotations;      // [T * J] x, y, z, w
  std::vector<std::array<float, 3>> translations;   // [T * J] in the parent joint's frame
  int32_t num_frames() const { return int32_t(times.size()); }
};

struct AnimateOptions {
  int iterations = 200;     // optimiser iterations
  int size = 256;           // working image size (frames are squared and resized to it)
  bool rgb = true;          // colour term (off: silhouette and tracks only)
  uint64_t seed = 0;        // which visible vertices are tracked
  int vertex_tracks = 1000; // visible vertices the built-in tracker follows
  int threads = 0;
  size_t memory_budget = 0; // bytes, 0 = unlimited
  ProgressFn progress;      // stages "tracking" then "optimising" (fraction = iterations done)
  LogFn log;
};

struct WriteOptions {
  int influences = 4;               // per vertex in the GLB (sets of 4)
  std::vector<std::string> inputs;  // files the output must never replace (the mesh's source always is)
  ProgressFn progress;
};

// "0.1.0"
const char* version();

// glTF/GLB, OBJ, PLY or STL, told apart by content then extension; the mesh is validated.
Result<Mesh> load_mesh(const std::string& path, const LoadOptions& options = {});

// Skeleton (geometric: curve skeleton of the voxelised mesh) and bone-heat weights for `mesh`.
Result<Rig> rig_geometric(const Mesh& mesh, const RigOptions& options = {});

// Skeleton (skeleton generator) and weights (skinning network) for `mesh`.
Result<Rig> rig_neural(const Mesh& mesh, const NeuralRigOptions& options);

// Bone-heat weights binding `mesh` to a skeleton given by the caller (validated first).
Result<SkinWeights> skin_geometric(const Mesh& mesh, const Skeleton& skeleton, const SkinOptions& options = {});

// The skinning network's weights binding `mesh` to a skeleton given by the caller (validated
// first; more joints than the model's slots is an InvalidInput naming both counts).
Result<SkinWeights> skin_neural(const Mesh& mesh, const Skeleton& skeleton, const NeuralSkinOptions& options);

// A camera.json (the ../shared/clips format or the reference's Blender camera json).
Result<Camera> load_camera(const std::string& path);

// A frames folder (PNG/JPEG sorted by name) read into memory, with its masks and camera.
Result<Video> load_video(const std::string& frames_dir, const VideoLoadOptions& options = {});

// Fits per-frame joint rotations and root motion so that the skinned mesh, rendered with the
// video's camera, follows the frames (silhouettes, colours, 2D point tracks from the built-in
// tracker). At least 2 frames. Cancelling keeps nothing (StatusCode::Cancelled).
Result<Animation> animate(const Mesh& mesh, const Rig& rig, const Video& video, const AnimateOptions& options = {});

// A GLB keeping the mesh's materials, UVs and vertex order, skinned to the rig. Atomic.
Status write_rigged_glb(const std::string& path, const Mesh& mesh, const Rig& rig, const WriteOptions& options = {});

// The rigged GLB with `animation` as its one clip. Atomic; never replaces an input.
Status write_animated_glb(const std::string& path, const Mesh& mesh, const Rig& rig, const Animation& animation,
                          const WriteOptions& options = {});

// The rig as RigNet text (joints, root, hier and skin lines in the file's vertex numbering).
Status write_rig_txt(const std::string& path, const Mesh& mesh, const Rig& rig);

}  // namespace puppeteer
