#pragma once
// Skinning-network training (spec 3.5): cross-entropy between the predicted weights (the
// network's softmax over every joint slot) and the ground-truth weights at the sample points,
// each sample point carrying the weights of its nearest mesh vertex; padded joint slots are
// masked in the network (valid mask) and have zero target. Both encoders (PartField,
// Michelangelo) are frozen as in the reference and run under NoGrad.
//
// Inputs are built by the inference path itself (rig::prepare_skin_inputs) from the augmented
// sample: posed vertices and joints, the posed sample cloud in process_mesh_to_pc's float16 format,
// and the query rows of a seeded permutation.
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "nn/skinning_model.h"
#include "rig/skeleton.h"
#include "train/augment.h"
#include "train/config.h"
#include "train/dataset.h"
#include "train/loop.h"

namespace pup::train {

// "net.*" (skinning_config_from_strings keys), "partfield.*" (partfield_config_from_strings) and
// "michelangelo.*" of the "model" section over the official defaults; the network's part-feature
// width follows PartField and its width must equal the encoder's.
nn::SkinningModelConfig skin_model_config(const FlatConfig& model);

struct SkinTrainOptions {
  AugmentOptions augment;
  int64_t num_query = 0;  // query points per sample; 0: every sample point
};
SkinTrainOptions skin_train_options_from(const FlatConfig& c);

struct SkinExample {
  Tensor query_points_normal;  // [Q, 6]
  Tensor pc_w_norm;            // [N, 6]
  Tensor bone_coor;            // [M, 6]
  Tensor valid;                // bool [M]
  Tensor graph_dist;           // [M, M]
  Tensor target;               // [Q, M] ground-truth weights, zero on padded slots
  int32_t num_joints = 0;
};
SkinExample skin_example(const PreparedSample& s, const AugmentedSample& a, int64_t max_joints, int64_t num_query,
                         Generator& gen);

// Soft-target cross-entropy -sum_j t log w per point, averaged over the points whose target row is
// not zero. weights, target [B, Q, M] -> [B].
Tensor skin_cross_entropy(const Tensor& weights, const Tensor& target);

class SkinTask final : public Task {
 public:
  SkinTask(const Dataset& data, const nn::SkinningModelConfig& cfg, const SkinTrainOptions& o, uint64_t init_seed,
           double init_std = 0);

  std::string kind() const override { return "skin"; }
  nn::ParamRegistry& registry() override { return model_->registry; }
  std::vector<std::pair<std::string, Tensor>> trainable() override;
  int64_t num_samples() const override { return data_.size(); }
  double accumulate(const std::vector<int64_t>& samples, const std::vector<uint64_t>& seeds, double progress,
                    double weight) override;
  // precision / recall / l1 (rig::skin_metrics_reference, filter 0.35, at the sample points, valid joints), the same for a
  // uniform prediction over the valid joints ("uniform_l1"), and the unaugmented loss.
  std::map<std::string, double> evaluate() override;

  Tensor predict(const std::vector<SkinExample>& ex) const;  // [B, Q, M], with grad if enabled
  nn::SkinningModel& model() { return *model_; }

 private:
  const Dataset& data_;
  SkinTrainOptions o_;
  std::unique_ptr<nn::SkinningModel> model_;
};

}  // namespace pup::train
