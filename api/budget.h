#pragma once
// Memory budgets of the API calls: an up-front estimate of a call's peak, compared with its
// memory_budget before any work, and a limit on the tensor allocator while the call runs.
//
// The estimates are deliberately simple sums calibrated on measured peaks (VmHWM growth of a fresh
// process, tests/api/budget.cpp checks them within 2x): the mesh and its derived arrays, the grids
// (resolution^3), the point clouds, the [V, J] weights, the checkpoint's tensors at the chosen
// precision, and for animation the frames and the renderer's per-pixel buffers.
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/allocator.h"
#include "puppeteer/puppeteer.h"

namespace puppeteer::detail {

size_t estimate_rig_geometric(const Mesh& mesh, const RigOptions& o);
size_t estimate_skin_geometric(const Mesh& mesh, int32_t joints);
// A checkpoint's resident weights as loaded at `precision` ("f32", "bf16", "int8"), from the file's
// size; for the skinning model also its forward's width-dependent activations at `points`.
size_t estimate_checkpoint(const std::string& path, const std::string& precision, int points, bool skinning);
size_t estimate_rig_neural(const Mesh& mesh, const NeuralRigOptions& o);
size_t estimate_skin_neural(const Mesh& mesh, int32_t joints, const NeuralSkinOptions& o);
size_t estimate_animate(const Mesh& mesh, int32_t joints, const Video& video, const AnimateOptions& o);

// Throws pup::MemoryLimitError "[where] needs about X MiB, budget Y MiB" when need > budget > 0.
void check_budget(const char* where, size_t need, size_t budget);

// The running limit: tensor memory held by the allocator may grow by at most `budget` bytes over
// what it held when the call started (0 = no limit).
class BudgetScope {
 public:
  explicit BudgetScope(size_t budget)
      : limit_(budget > 0 ? pup::allocator_held_bytes() + budget : 0) {}

 private:
  pup::ScopedMemoryLimit limit_;
};

}  // namespace puppeteer::detail
