#include "api/budget.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "core/error.h"

namespace puppeteer::detail {

namespace {

constexpr double kMiB = 1024.0 * 1024.0;

// What any call holds for the mesh it was given: the caller's copy is not ours, but every job
// builds tensors and adjacency of it.
double mesh_bytes(const Mesh& m) { return double(m.num_vertices()) * 160.0 + double(m.num_triangles()) * 96.0; }

double cube(double r) { return r * r * r; }

size_t to_size(double b) { return size_t(std::max(0.0, b)); }

}  // namespace

// The constants are measured peaks (VmHWM growth in a fresh process, 1 thread) of small jobs,
// where code pages touched for the first time, thread stacks and allocator slack dominate.
size_t estimate_skin_geometric(const Mesh& mesh, int32_t joints) {
  const double V = double(mesh.num_vertices()), J = std::max(1, joints);
  // Bone heat: the Laplacian (about 7 entries a row) and its factorisation, dense [V, J] right-hand
  // sides, solutions and visibility.
  return to_size(1.5 * kMiB + mesh_bytes(mesh) + V * 7 * 48 + V * J * 24);
}

size_t estimate_rig_geometric(const Mesh& mesh, const RigOptions& o) {
  const double J = o.joints > 0 ? o.joints : o.detail == Detail::High ? 60 : 30;
  // The voxel grid (96 along the longest extent) at about a byte a voxel, then bone heat.
  return to_size(double(estimate_skin_geometric(mesh, int32_t(J))) + cube(96));
}

size_t estimate_checkpoint(const std::string& path, const std::string& precision, int points, bool skinning) {
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(path, ec);
  if (ec) return 0;  // the loader reports the missing file
  // Files hold f32 (the official checkpoints and `puppeteer convert` output). Measured at full size
  // (bench_memory): f32 tensors are the mapped file itself plus ~10 % (norms, copies), bf16/int8
  // keep the packed copies and release the f32 pages, 0.6 / 0.4 of the file in all.
  const double resident = precision == "bf16" ? 0.6 : precision == "int8" ? 0.4 : 1.1;
  // The skinning forward's activations grow with the network's width, which the file size stands
  // for: 1.8 GB beside 1.35 GB of f32 weights at 8192 points (PartField's planes, attention over
  // every point). The skeleton model's are in neural_work.
  const double acts = skinning ? 1.33 * (double(std::max(1, points)) / 8192.0) : 0.0;
  return to_size(double(bytes) * (resident + acts));
}

namespace {

// The point-cloud models: about 6 KB a sampled point (encoder activations, attention kept
// linear by batching) and 16 bytes a voxel of the watertight shell grid, over a 40 MiB base
// (the models' code, thread stacks, the sampled mesh).
double neural_work(const Mesh& mesh, int points, int resolution) {
  return 40 * kMiB + mesh_bytes(mesh) + double(std::max(1, points)) * 6000 + cube(std::max(8, resolution)) * 16;
}

}  // namespace

size_t estimate_rig_neural(const Mesh& mesh, const NeuralRigOptions& o) {
  const size_t skel = estimate_checkpoint(o.skeleton_weights, o.precision, o.points, false);
  const size_t skin = estimate_checkpoint(o.skin_weights, o.precision, o.points, true);
  // The models are loaded one after the other: the larger one counts.
  return to_size(neural_work(mesh, o.points, o.resolution) + 8 * kMiB) + std::max(skel, skin);
}

size_t estimate_skin_neural(const Mesh& mesh, int32_t joints, const NeuralSkinOptions& o) {
  const double J = std::max(1, joints);
  return to_size(neural_work(mesh, o.points, o.resolution) + double(mesh.num_vertices()) * J * 8) +
         estimate_checkpoint(o.skin_weights, o.precision, o.points, true);
}

size_t estimate_animate(const Mesh& mesh, int32_t joints, const Video& video, const AnimateOptions& o) {
  const double T = double(video.frames.size()), S = std::max(16, o.size), J = std::max(1, joints);
  double src = 0;
  for (const Image& f : video.frames) src = std::max(src, double(f.width) * double(f.height));
  // Measured: about 30 bytes a source pixel per frame (the frames' copies, the tracker's frames
  // near the source size, capped at 1024^2, and its pyramids), 40 bytes a working pixel per frame
  // (RGB, mask, the renderer's buffers and gradients), and the posed vertices' autograd graph.
  const double track = T * std::min(src, 1024.0 * 1024.0) * 30;
  const double work = T * S * S * 40;
  const double pose = T * double(mesh.num_vertices()) * (J * 8 + 200);
  return to_size(8 * kMiB + mesh_bytes(mesh) + track + work + pose);
}

void check_budget(const char* where, size_t need, size_t budget) {
  if (budget == 0 || need <= budget) return;
  char b[160];
  std::snprintf(b, sizeof b, "needs about %.0f MiB, budget %.1f MiB", std::ceil(double(need) / kMiB),
                double(budget) / kMiB);
  throw pup::MemoryLimitError(std::string("[") + where + "] " + b +
                              " (raise memory_budget, or lower points, resolution, size or frames)");
}

}  // namespace puppeteer::detail
