// Skeletons with more joints than the skinning model's slots: predict_skin_full falls back to
// bone heat (or throws, by policy) instead of skipping them as the reference does.
#include <catch2/catch.hpp>

#include <fstream>
#include <nlohmann/json.hpp>

#include "core/pup.h"
#include "heat_shapes.h"
#include "io/safetensors.h"
#include "nn/skinning_model.h"
#include "rig/bone_heat.h"
#include "rig/neural_rig.h"
#include "tests/fixtures.h"

using namespace pup;

namespace {

const char* kFixture = "fixtures/skinning_tiny";

std::unique_ptr<nn::SkinningModel> tiny_model() {
  TensorMap w = io::read_safetensors(test::shared_dir() + "/" + kFixture + "/weights.safetensors").tensors;
  nlohmann::json j, mj;
  std::ifstream(test::shared_dir() + "/" + kFixture + "/config.json") >> j;
  std::ifstream(test::shared_dir() + "/fixtures/michelangelo_tiny/config.json") >> mj;
  nn::SkinningModelConfig base;
  base.michelangelo.heads = mj["heads"].get<int64_t>();
  base.partfield.transformer_heads = j["partfield"]["triplane_transformer"]["transformer_heads"].get<int64_t>();
  auto m = std::make_unique<nn::SkinningModel>(nn::skinning_model_config_from_weights(w, base));
  m->load(w);
  return m;
}

// A tall tube, a ring of vertices per joint, and a chain of `joints` joints up its axis.
rig::Mesh tube(int joints) { return test::cylinder(0.05f, 0.0f, 1.0f, joints + 1, 8); }

rig::Skeleton chain(int joints) {
  rig::Skeleton s;
  for (int j = 0; j < joints; ++j) {
    s.joints.push_back({0.0f, (float(j) + 0.5f) / float(joints), 0.0f});
    s.names.push_back("j" + std::to_string(j));
    s.parents.push_back(j - 1);
  }
  return s;
}

rig::SkinOptions fast() {
  rig::SkinOptions o;
  o.num_points = 512;
  o.resolution = 48;
  return o;
}

}  // namespace

TEST_CASE("skin.joint_limit: over the slots, the fallback is exactly bone heat and says so") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  REQUIRE_SHARED_OR_SKIP("fixtures/michelangelo_tiny");
  auto model = tiny_model();
  const int64_t slots = model->config().net.max_joints;
  const int joints = int(slots) + 5;
  rig::Mesh mesh = tube(joints);
  rig::Skeleton s = chain(joints);

  std::vector<std::string> stages;
  rig::SkinOptions o = fast();
  o.progress = [&](const std::string& st, float) { stages.push_back(st); };
  rig::SkinPrediction p = rig::predict_skin_full(mesh, s, *model, o);
  CHECK(p.method == "bone_heat");
  CHECK(p.joints == joints);
  CHECK(p.slots == slots);
  CHECK(p.reason.find(std::to_string(joints) + " joints exceed") != std::string::npos);
  REQUIRE(!p.warnings.empty());
  CHECK_THAT(p.warnings.front(), Catch::Contains("got " + std::to_string(joints)) &&
                                     Catch::Contains("at most " + std::to_string(slots)) &&
                                     Catch::Contains("bone heat"));
  CHECK(std::find(stages.begin(), stages.end(), "bone heat") != stages.end());

  rig::SkinWeights heat = rig::bone_heat(mesh, s);
  REQUIRE(p.weights.num_vertices == mesh.num_vertices());
  REQUIRE(p.weights.num_joints == joints);
  CHECK(p.weights.w == heat.w);
  // A chain up a tube: the bottom and top caps follow the end joints (bone heat really ran).
  auto strongest = [&](int64_t v) {
    int32_t best = 0;
    for (int32_t j = 1; j < joints; ++j)
      if (p.weights.at(v, j) > p.weights.at(v, best)) best = j;
    return best;
  };
  CHECK(strongest(mesh.num_vertices() - 2) <= 1);
  CHECK(strongest(mesh.num_vertices() - 1) >= joints - 2);

  // The fallback's own settings reach bone heat.
  o.bone_heat.max_influences = 1;
  rig::BoneHeatOptions one;
  one.max_influences = 1;
  CHECK(rig::predict_skin_full(mesh, s, *model, o).weights.w == rig::bone_heat(mesh, s, one).w);
  CHECK(one.max_influences != rig::BoneHeatOptions{}.max_influences);
}

TEST_CASE("skin.joint_limit: the error policy and the weights-only call throw naming both counts") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  REQUIRE_SHARED_OR_SKIP("fixtures/michelangelo_tiny");
  auto model = tiny_model();
  const int64_t slots = model->config().net.max_joints;
  const int joints = int(slots) + 5;
  rig::Mesh mesh = tube(joints);
  rig::Skeleton s = chain(joints);
  rig::SkinOptions o = fast();
  o.joint_limit = rig::JointLimitPolicy::Error;
  const std::string got = "got " + std::to_string(joints), most = "at most " + std::to_string(slots);
  CHECK_THROWS_WITH(rig::predict_skin_full(mesh, s, *model, o), Catch::Contains(got) && Catch::Contains(most));
  o.joint_limit = rig::JointLimitPolicy::Fallback;
  CHECK_THROWS_WITH(rig::predict_skin(mesh, s, *model, o), Catch::Contains(got) && Catch::Contains(most));
  CHECK(rig::joint_limit_message(75, 70) ==
        "skeleton joints: got 75, expected at most 70 (the skinning model's joint slots)");
}

TEST_CASE("skin.joint_limit: a skeleton that fits runs the network whatever the policy") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  REQUIRE_SHARED_OR_SKIP("fixtures/michelangelo_tiny");
  auto model = tiny_model();
  const int joints = int(model->config().net.max_joints);  // exactly at the limit
  rig::Mesh mesh = tube(joints);
  rig::Skeleton s = chain(joints);
  rig::SkinOptions o = fast();
  o.joint_limit = rig::JointLimitPolicy::Error;
  rig::SkinPrediction p = rig::predict_skin_full(mesh, s, *model, o);
  CHECK(p.method == "network");
  CHECK(p.warnings.empty());
  CHECK(p.weights.w == rig::predict_skin(mesh, s, *model, o).w);
  CHECK(p.weights.w != rig::bone_heat(mesh, s).w);
}
