#include <catch2/catch.hpp>

#include <fstream>
#include <nlohmann/json.hpp>

#include "core/pup.h"
#include "io/mesh_io.h"
#include "io/safetensors.h"
#include "nn/skinning_model.h"
#include "rig/neural_rig.h"
#include "tests/fixtures.h"

using namespace pup;

namespace {

const char* kFixture = "fixtures/skinning_tiny";
const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";

// Head counts from the fixtures' config.json files; every size from the shapes.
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

// A three-joint chain across the crow's longest extent.
rig::Skeleton chain(const rig::Mesh& mesh, int joints) {
  rig::Bounds b = rig::bounds(mesh.positions);
  int axis = 0;
  for (int k = 1; k < 3; ++k)
    if (b.max[k] - b.min[k] > b.max[axis] - b.min[axis]) axis = k;
  rig::Skeleton s;
  for (int j = 0; j < joints; ++j) {
    rig::Vec3 p = b.center();
    p[axis] = b.min[axis] + (b.max[axis] - b.min[axis]) * (float(j) + 0.5f) / float(joints);
    s.joints.push_back(p);
    s.names.push_back("j" + std::to_string(j));
    s.parents.push_back(j - 1);
  }
  return s;
}

}  // namespace

TEST_CASE("skin.neural: the tiny skinning model gives normalised weights for every vertex") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  REQUIRE_SHARED_OR_SKIP("fixtures/michelangelo_tiny");
  auto model = tiny_model();
  rig::Mesh mesh = io::read_mesh(kCrow);
  rig::Skeleton s = chain(mesh, 3);
  rig::SkinOptions o;
  o.num_points = 1024;
  o.resolution = 64;
  rig::SkinWeights w = rig::predict_skin(mesh, s, *model, o);
  REQUIRE(w.num_vertices == mesh.num_vertices());
  REQUIRE(w.num_joints == 3);
  std::vector<int> used(3, 0);
  for (int64_t v = 0; v < w.num_vertices; ++v) {
    double sum = 0;
    for (int32_t j = 0; j < 3; ++j) {
      CHECK(w.at(v, j) >= 0.0f);
      sum += w.at(v, j);
      used[size_t(j)] += w.at(v, j) > 0.5f;
    }
    CHECK(sum == Approx(1.0).margin(1e-5));
  }
  // Same inputs, same weights.
  rig::SkinWeights again = rig::predict_skin(mesh, s, *model, o);
  CHECK(again.w == w.w);
  // Post-filter off changes the result (the 1-ring mean smooths it).
  o.post_filter = false;
  rig::SkinWeights raw = rig::predict_skin(mesh, s, *model, o);
  CHECK(raw.w != w.w);
}

TEST_CASE("skin.neural: more joints than the model's slots is an error naming both counts") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  REQUIRE_SHARED_OR_SKIP("fixtures/michelangelo_tiny");
  auto model = tiny_model();
  rig::Mesh mesh = io::read_mesh(kCrow);
  const int64_t slots = model->config().net.max_joints;
  rig::Skeleton s = chain(mesh, int(slots) + 1);
  CHECK_THROWS_WITH(rig::predict_skin(mesh, s, *model),
                    Catch::Contains(std::to_string(slots + 1)) && Catch::Contains("at most " + std::to_string(slots)));
}
