#include <catch2/catch.hpp>

#include <fstream>
#include <nlohmann/json.hpp>

#include "core/pup.h"
#include "io/mesh_io.h"
#include "io/safetensors.h"
#include "nn/skeleton_gpt.h"
#include "rig/neural_rig.h"
#include "tests/fixtures.h"

using namespace pup;

namespace {

const char* kFixture = "fixtures/skeleton_tiny";
const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";

// The tiny checkpoint with the head counts of its config.json (the shapes give the rest).
struct Tiny {
  TensorMap weights;
  std::unique_ptr<nn::SkeletonGPT> model;
  Tiny() {
    std::string dir = test::shared_dir() + "/" + kFixture;
    weights = io::read_safetensors(dir + "/weights.safetensors").tensors;
    nlohmann::json j;
    std::ifstream(dir + "/config.json") >> j;
    nn::SkeletonGPTConfig base;
    base.encoder.heads = j["michelangelo"]["heads"].get<int64_t>();
    base.decoder.num_heads = j["opt_effective"]["num_attention_heads"].get<int64_t>();
    model = std::make_unique<nn::SkeletonGPT>(nn::SkeletonGPTConfig::from_weights(weights, base));
    model->registry.bind(weights);
  }
};

rig::SkeletonOptions fast(rig::DecodeMode mode, uint64_t seed) {
  rig::SkeletonOptions o;
  o.mode = mode;
  o.seed = seed;
  o.num_points = 1024;
  o.resolution = 64;
  return o;
}

}  // namespace

TEST_CASE("skeleton.neural: the tiny SkeletonGPT rigs the crow into a valid tree near the mesh") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny t;
  rig::Mesh mesh = io::read_mesh(kCrow);
  std::vector<std::string> stages;
  rig::SkeletonOptions o = fast(rig::DecodeMode::Constrained, 0);
  o.progress = [&](const std::string& s, float f) {
    CHECK(f >= 0.0f);
    CHECK(f <= 1.0f);
    if (stages.empty() || stages.back() != s) stages.push_back(s);
  };
  rig::SkeletonResult r = rig::generate_skeleton_full(mesh, *t.model, o);
  const rig::Skeleton& s = r.skeleton;
  REQUIRE(s.num_joints() >= 2);
  CHECK_NOTHROW(rig::validate(s, "test"));
  CHECK(s.parents[0] == -1);
  for (int32_t j = 1; j < s.num_joints(); ++j) {
    CHECK(s.parents[size_t(j)] >= 0);
    CHECK(s.parents[size_t(j)] < j);
  }
  // Decoded coordinates are bins of the joint frame's [-0.5, 0.5) cube, which is the cube around
  // the cloud's bounding box (longest side). The tiny weights are random, so joints may sit
  // anywhere in that cube, but mapped back they must stay inside the mesh's enclosing cube plus
  // the shell's small dilation; a wrong frame (scale or centre) lands far off.
  rig::Bounds b = rig::bounds(mesh.positions);
  const float half = 0.5f * b.max_extent() * 1.1f;
  for (const rig::Vec3& p : s.joints)
    for (int k = 0; k < 3; ++k) CHECK(std::abs(p[k] - b.center()[k]) <= half);
  CHECK(r.rig_txt.rfind("joints ", 0) == 0);
  CHECK(std::find(stages.begin(), stages.end(), "decoding") != stages.end());
  CHECK(std::find(stages.begin(), stages.end(), "sampling") != stages.end());
}

TEST_CASE("skeleton.neural: a seed gives the same skeleton, another seed another cloud") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Tiny t;
  rig::Mesh mesh = io::read_mesh(kCrow);
  rig::SkeletonResult a = rig::generate_skeleton_full(mesh, *t.model, fast(rig::DecodeMode::Sample, 7));
  rig::SkeletonResult b = rig::generate_skeleton_full(mesh, *t.model, fast(rig::DecodeMode::Sample, 7));
  CHECK(a.decode.tokens == b.decode.tokens);
  CHECK(a.rig_txt == b.rig_txt);
  rig::SkeletonResult c = rig::generate_skeleton_full(mesh, *t.model, fast(rig::DecodeMode::Sample, 8));
  CHECK(a.decode.tokens != c.decode.tokens);
  // Greedy and constrained agree whenever greedy alone already gives a valid skeleton.
  rig::SkeletonOptions g = fast(rig::DecodeMode::Greedy, 0);
  try {
    rig::SkeletonResult gr = rig::generate_skeleton_full(mesh, *t.model, g);
    rig::SkeletonResult cr = rig::generate_skeleton_full(mesh, *t.model, fast(rig::DecodeMode::Constrained, 0));
    CHECK(gr.decode.tokens == cr.decode.tokens);
  } catch (const Error& e) {
    CHECK(std::string(e.what()).find("generate_skeleton") != std::string::npos);
  }
}

TEST_CASE("skeleton.neural: root rules follow the checkpoint kind") {
  CHECK(rig::root_rule_for(nn::SkeletonDecoderConfig::joint_token()) == rig::RootRule::JointToken);
  CHECK(rig::root_rule_for(nn::SkeletonDecoderConfig::bone_token()) == rig::RootRule::Hierarchical);
  CHECK(rig::root_rule_for(nn::SkeletonDecoderConfig::magicarticulate()) == rig::RootRule::Spatial);
}
