#pragma once
// The two neural stages end to end on a user's mesh: SkeletonGPT from mesh to skeleton, and the
// skinning network from mesh + skeleton to per-vertex weights. Both take bound models (weights
// arrive as a TensorMap elsewhere; nothing here reads files) and give results in the input
// mesh's own frame, in its vertex order.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "nn/skeleton_gpt.h"
#include "nn/skinning_model.h"
#include "rig/bone_heat.h"
#include "rig/mesh.h"
#include "rig/skeleton.h"
#include "rig/skeleton_decode.h"
#include "rig/skeleton_tokens.h"

namespace pup::rig {

// Progress of a stage: `stage` names the step ("sampling", "encoding", "decoding", ...),
// `fraction` in [0, 1] within it.
using StageProgress = std::function<void(const std::string& stage, float fraction)>;

struct SkeletonOptions {
  DecodeMode mode = DecodeMode::Constrained;
  uint64_t seed = 0;           // the point sampling and, in Sample mode, the token draws
  double temperature = 1.0;    // Sample mode
  int64_t top_k = 50;
  double top_p = 0.95;
  int64_t max_new_tokens = -1;  // <= 0: the model's whole budget
  // Input cloud (the reference demo: 8192 points on a 128^3 marching-cubes shell).
  int64_t num_points = 8192;
  int64_t resolution = 128;
  bool watertight = true;
  StageProgress progress;
  // Per generated token (count, budget, joints so far), for a detailed decode report; called
  // alongside `progress`'s "decoding" fraction.
  std::function<void(const DecodeProgress&)> decode_progress;
};

struct SkeletonResult {
  Skeleton skeleton;    // parents first, joints in the input mesh's frame
  std::string rig_txt;  // the RigNet text the reference writes
  DecodeResult decode;  // the generated tokens
};

// Throws when the generated tokens give no skeleton (the reference's None), with the reason.
SkeletonResult generate_skeleton_full(const Mesh& mesh, const nn::SkeletonGPT& model, const SkeletonOptions& options = {});
Skeleton generate_skeleton(const Mesh& mesh, const nn::SkeletonGPT& model, const SkeletonOptions& options = {});

// How the reference picks the root for a checkpoint kind: joint tokens by its set rule, the
// Puppeteer bone-token model by the first bone (hier order), MagicArticulate spatially.
RootRule root_rule_for(const nn::SkeletonDecoderConfig& cfg);

// What predict_skin_full does with a skeleton that has more joints than the skinning model's
// slots (70 in the official models; the reference silently skips such skeletons).
enum class JointLimitPolicy {
  Fallback,  // bone heat on the whole skeleton, with a warning naming both counts
  Error,     // throw naming both counts
};

struct SkinOptions {
  uint64_t seed = 0;
  int64_t num_points = 8192;  // shell samples = query points (the reference uses all of them)
  int64_t resolution = 128;
  bool watertight = true;
  bool post_filter = true;    // the demos pass --post_filter
  float threshold = 0.35f;
  StageProgress progress;
  JointLimitPolicy joint_limit = JointLimitPolicy::Fallback;  // predict_skin_full only
  BoneHeatOptions bone_heat;  // the fallback's settings (warnings also reach the prediction's)
};

// [V, J] weights in mesh vertex order and skeleton joint order; every row sums to 1 (up to
// float rounding). A skeleton with more joints than the model's slots throws naming both counts,
// whatever the policy: this call cannot tell its caller that another method ran.
SkinWeights predict_skin(const Mesh& mesh, const Skeleton& skeleton, const nn::SkinningModel& model,
                         const SkinOptions& options = {});

struct SkinPrediction {
  SkinWeights weights;                // as predict_skin's
  std::string method;                 // "network" or "bone_heat"
  std::string reason;                 // why that method ran, one sentence for reports
  std::vector<std::string> warnings;  // the fallback's (first) and bone heat's own
  int32_t joints = 0;                 // the skeleton's
  int64_t slots = 0;                  // the model's
};

// predict_skin with options.joint_limit applied: a skeleton over the model's slots gets bone heat
// (Fallback) or throws (Error); any other skeleton the network.
SkinPrediction predict_skin_full(const Mesh& mesh, const Skeleton& skeleton, const nn::SkinningModel& model,
                                 const SkinOptions& options = {});

// The message of a skeleton over the limit, shared by the warning and the error.
std::string joint_limit_message(int64_t joints, int64_t slots);

}  // namespace pup::rig
