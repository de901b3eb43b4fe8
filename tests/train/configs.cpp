// The sample configurations in train/configs parse into valid models and loop options.
#include <catch2/catch.hpp>

#include "train/config.h"
#include "train/loop.h"
#include "train/skeleton_trainer.h"
#include "train/skin_trainer.h"

using namespace pup;

namespace {
train::FlatConfig read(const char* name) {
  return train::read_flat_json(std::string(PUP_SOURCE_DIR) + "/train/configs/" + name);
}
}  // namespace

TEST_CASE("train.configs: the skeleton configurations give the tiny and the official sizes") {
  train::FlatConfig tiny = read("skeleton_tiny.json");
  nn::SkeletonGPTConfig t = train::skeleton_model_config(train::sub_config(tiny, "model"));
  CHECK(t.decoder.hidden_size == 64);
  CHECK(t.decoder.num_layers == 2);
  CHECK(t.decoder.cond_length == 17);
  CHECK(t.decoder.cond_dim == 32);
  CHECK(t.decoder.max_groups == 16);
  CHECK(t.decoder.indicators);
  train::LoopOptions lo = train::loop_options_from(train::sub_config(tiny, "train"));
  CHECK(lo.steps == 200);
  CHECK(lo.lr == 3e-3);
  train::SkeletonTrainOptions so = train::skeleton_train_options_from(tiny);
  CHECK(so.freeze_encoder);
  CHECK(so.augment.pose_prob == 0.5);
  CHECK(so.augment.joint_prob == 0.3);
  CHECK(so.augment.max_angle_deg == 60);

  train::FlatConfig full = read("skeleton_full.json");
  nn::SkeletonGPTConfig f = train::skeleton_model_config(train::sub_config(full, "model"));
  nn::SkeletonGPTConfig official = nn::SkeletonGPTConfig::joint_token();
  CHECK(f.decoder.hidden_size == official.decoder.hidden_size);
  CHECK(f.decoder.num_layers == official.decoder.num_layers);
  CHECK(f.decoder.max_groups == official.decoder.max_groups);
  CHECK(f.decoder.cond_length == official.decoder.cond_length);
  CHECK(f.encoder.width == official.encoder.width);
  CHECK(f.decoder.generate_length() == 406);
  CHECK(train::loop_options_from(train::sub_config(full, "train")).batch_size == 8);
}

TEST_CASE("train.configs: the skinning configurations give the tiny and the official sizes") {
  nn::SkinningModelConfig t = train::skin_model_config(train::sub_config(read("skin_tiny.json"), "model"));
  CHECK(t.net.dim == 32);
  CHECK(t.net.max_joints == 12);
  CHECK(t.partfield.part_channels() == 16);
  CHECK(t.net.part_feature_dim == 16);
  CHECK(t.michelangelo.width == 32);
  nn::SkinningModelConfig f = train::skin_model_config(train::sub_config(read("skin_full.json"), "model"));
  nn::SkinningModelConfig official;
  CHECK(f.net.dim == official.net.dim);
  CHECK(f.net.max_joints == 70);
  CHECK(f.net.part_feature_dim == 448);
  CHECK(f.partfield.triplane_dim == official.partfield.triplane_dim);
  // A width the encoder cannot feed is refused.
  train::FlatConfig bad = train::sub_config(read("skin_tiny.json"), "model");
  bad["net.dim"] = "48";
  bad["net.dim_head"] = "24";
  CHECK_THROWS_WITH(train::skin_model_config(bad), Catch::Contains("encoder width"));
}
