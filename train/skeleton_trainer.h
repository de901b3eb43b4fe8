#pragma once
// SkeletonGPT training (spec 2.8): teacher-forced next-token cross-entropy over
// [<bos>, joint tokens, <eos>] with the last shape-token position predicting <bos>.
//
// Sequences. Joints go in the hierarchical order (BFS depth, then z, y, x ascending of their bins
// within a depth); each joint is (x, y, z, parent) with parent 0 for the root and k + 1 for the
// joint fed k-th. With probability r(progress) the joint groups are fed in a random order instead
// (parents then name positions of that order), and the target-aware indicators tell the model
// which joint of the hierarchical order each group is: the tokens of the group holding canonical
// joint c get tape[c + 1] (no indicator for c >= max_groups - 1), which for the canonical order is
// exactly the inference formula (SkeletonDecoder: tape[1 + (t - 2) / G]). r is 1 until half the
// training and falls linearly to 0 at three quarters.
//
// Inputs. The augmented sample (train/augment.h) is normalised as the skeleton demo does it:
// float16 points, normalize_to_unit_cube(0.9995) in float16 arithmetic (the Cloud frame), joints
// through the same map and then into the Joint frame by the cloud's bounding box (centre, longest
// side + 1e-5), clipped to +-0.5, and quantised to the lower-edge bins the decoder detokenizes.
//
// The shape encoder is frozen (run under NoGrad, as at inference) or trained by option; the
// decoder's cond projections and everything after them always train.
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "nn/skeleton_gpt.h"
#include "rig/skeleton_tokens.h"
#include "train/augment.h"
#include "train/config.h"
#include "train/dataset.h"
#include "train/loop.h"

namespace pup::train {

// "michelangelo.*" (michelangelo_config_from_strings keys) and "decoder.*"
// (SkeletonDecoderConfig::from_strings keys) of the config's "model" section over the official
// joint-token defaults; cond_length and cond_dim follow the encoder.
nn::SkeletonGPTConfig skeleton_model_config(const FlatConfig& model);

struct SkeletonTrainOptions {
  AugmentOptions augment;
  bool freeze_encoder = true;
  bool permute = true;          // order randomisation
  double permute_hold = 0.5;    // r = 1 until this fraction of training
  double permute_zero = 0.75;   // r = 0 from this fraction on
};
SkeletonTrainOptions skeleton_train_options_from(const FlatConfig& c);

// r(progress): 1 until hold, linear to 0 at zero, 0 after.
double permutation_probability(double progress, double hold = 0.5, double zero = 0.75);

// Joint indices in the hierarchical order. parents[j] < 0 marks the root; coordinates in the
// Joint frame are binned with `bins` for the spatial tie-break.
std::vector<int32_t> hierarchical_order(const std::vector<rig::Vec3d>& joints, const std::vector<int32_t>& parents,
                                        int64_t bins = rig::kCoordBins);

struct TokenSequence {
  std::vector<int64_t> ids;        // [<bos>, 4 per joint, <eos>]
  std::vector<int64_t> tape_rows;  // per fed token (ids without the final <eos>): indicator row, -1 none
};
// `order` lists the joints in feeding order; `canonical` the hierarchical order (for the indicators).
TokenSequence joint_token_sequence(const std::vector<rig::Vec3d>& joints, const std::vector<int32_t>& parents,
                                   const std::vector<int32_t>& order, const std::vector<int32_t>& canonical,
                                   const nn::SkeletonDecoderConfig& cfg);

struct SkeletonInput {
  Tensor pc;                        // f32 [K, 6] Cloud frame, float16 values
  std::vector<rig::Vec3d> joints;   // Joint frame, clipped to +-0.5
  std::vector<int32_t> parents;
};
SkeletonInput skeleton_input(const AugmentedSample& a, const std::vector<int32_t>& parents);

// The teacher-forced forward composed from the decoder's public stages, so each fed token can carry
// its own indicator row: prefix [B, P, H], fed [B, T] ids, tape_rows [B, T] (-1: none) ->
// logits [B, T + 1, V], row k predicting generated token k + 1 (row 0 is the last prefix position).
Tensor teacher_forced_logits(const nn::SkeletonDecoder& dec, const Tensor& prefix, const Tensor& fed,
                             const Tensor& tape_rows);

struct SkeletonEvalResult {
  std::vector<int64_t> target;     // canonical ids
  std::vector<int64_t> generated;  // greedy ids
  double token_accuracy = 0;       // matches over the target length
  bool valid = false;              // the tokens detokenize to a skeleton
  double cd_j2j = 1e9, cd_j2b = 1e9, cd_b2b = 1e9;  // Joint frame (x100 for the paper's numbers)
};

class SkeletonTask final : public Task {
 public:
  SkeletonTask(const Dataset& data, const nn::SkeletonGPTConfig& cfg, const SkeletonTrainOptions& o,
               uint64_t init_seed, double init_std = 0);

  std::string kind() const override { return "skeleton"; }
  nn::ParamRegistry& registry() override { return model_->registry; }
  std::vector<std::pair<std::string, Tensor>> trainable() override;
  int64_t num_samples() const override { return data_.size(); }
  double accumulate(const std::vector<int64_t>& samples, const std::vector<uint64_t>& seeds, double progress,
                    double weight) override;
  std::map<std::string, double> evaluate() override;

  SkeletonEvalResult evaluate_sample(int64_t i) const;
  // The loss of samples without augmentation in canonical order (no graph).
  double canonical_loss(const std::vector<int64_t>& samples) const;
  nn::SkeletonGPT& model() { return *model_; }

 private:
  Tensor prefix(const Tensor& pcs, bool grad) const;
  double loss_of(const std::vector<SkeletonInput>& in, const std::vector<TokenSequence>& seq, double weight,
                 bool backward) const;

  const Dataset& data_;
  SkeletonTrainOptions o_;
  std::unique_ptr<nn::SkeletonGPT> model_;
};

}  // namespace pup::train
