#pragma once
// Puppeteer as a library: load a mesh, rig it, skin it to a given skeleton, write a rigged GLB.
//
// Contract: no function here throws (every library error comes back as a Status with its
// message), prints, or keeps state between calls. `threads` applies to the calling thread for the
// duration of one call and is restored afterwards. Callbacks run on the calling thread.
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
  ProgressFn progress;
  LogFn log;
};

struct RigOptions {
  int joints = 0;  // target joint count; 0 = automatic from `detail`
  Detail detail = Detail::Medium;
  bool symmetry = true;  // pair and name mirrored limbs when the shape has a mirror plane
  int threads = 0;       // 0 = the calling thread's current OpenMP setting
  int max_influences = 4;
  ProgressFn progress;
  LogFn log;
};

// The neural rigger: Puppeteer's skeleton generator and skinning network, from checkpoints
// (.pth or safetensors: the official files or `puppeteer convert` output). Each model is loaded
// for the call and released before the next one, so peak memory is the larger of the two.
struct NeuralRigOptions {
  std::string skeleton_weights, skin_weights;  // required
  std::string precision = "f32";  // f32 | bf16 | int8: storage of the large weight matrices
  uint64_t seed = 0;              // point sampling
  int points = 8192;              // input point cloud size
  int resolution = 128;           // watertight shell grid
  int threads = 0;                // 0 = the calling thread's current OpenMP setting
  ProgressFn progress;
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

// Bone-heat weights binding `mesh` to a skeleton given by the caller (validated first).
Result<Rig> rig_neural(const Mesh& mesh, const NeuralRigOptions& options);
Result<SkinWeights> skin_geometric(const Mesh& mesh, const Skeleton& skeleton, const SkinOptions& options = {});

// A GLB keeping the mesh's materials, UVs and vertex order, skinned to the rig. Atomic.
Status write_rigged_glb(const std::string& path, const Mesh& mesh, const Rig& rig, const WriteOptions& options = {});

// The rig as RigNet text (joints, root, hier and skin lines in the file's vertex numbering).
Status write_rig_txt(const std::string& path, const Mesh& mesh, const Rig& rig);

}  // namespace puppeteer
