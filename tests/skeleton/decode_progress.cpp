// The per-token decode report of generate_skeleton_full (SkeletonOptions::decode_progress), which
// the CLI turns into "decoding 120 tokens (30 joints), 41 ms/token".
#include <catch2/catch.hpp>

#include <fstream>
#include <nlohmann/json.hpp>

#include "cli/progress.h"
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

std::unique_ptr<nn::SkeletonGPT> tiny() {
  std::string dir = test::shared_dir() + "/" + kFixture;
  TensorMap w = io::read_safetensors(dir + "/weights.safetensors").tensors;
  nlohmann::json j;
  std::ifstream(dir + "/config.json") >> j;
  nn::SkeletonGPTConfig base;
  base.encoder.heads = j["michelangelo"]["heads"].get<int64_t>();
  base.decoder.num_heads = j["opt_effective"]["num_attention_heads"].get<int64_t>();
  auto m = std::make_unique<nn::SkeletonGPT>(nn::SkeletonGPTConfig::from_weights(w, base));
  m->registry.bind(w);
  return m;
}

}  // namespace

TEST_CASE("skeleton.decode_progress: one report per token, counts rising to the result's") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  auto model = tiny();
  rig::Mesh mesh = io::read_mesh(kCrow);
  for (int64_t budget : {int64_t(-1), int64_t(24)}) {
    INFO("max_new_tokens " << budget);
    rig::SkeletonOptions o;
    o.num_points = 1024;
    o.resolution = 64;
    o.max_new_tokens = budget;
    std::vector<rig::DecodeProgress> seen;
    std::vector<float> fractions;
    o.decode_progress = [&](const rig::DecodeProgress& p) { seen.push_back(p); };
    o.progress = [&](const std::string& stage, float f) {
      if (stage == "decoding") fractions.push_back(f);
    };
    rig::SkeletonResult r;
    try {
      r = rig::generate_skeleton_full(mesh, *model, o);
    } catch (const Error&) {
      // A short budget may give no skeleton; the reports up to there are what is tested.
      REQUIRE(budget > 0);
    }
    REQUIRE(!seen.empty());
    const int64_t expect_budget = budget > 0 ? budget : model->config().decoder.generate_length();
    for (size_t i = 0; i < seen.size(); ++i) {
      CHECK(seen[i].step == int64_t(i) + 1);
      CHECK(seen[i].max_steps == expect_budget);
      if (i > 0) CHECK(seen[i].groups >= seen[i - 1].groups);
    }
    CHECK(seen.back().step <= expect_budget);
    // The plain fractions still arrive, one per token plus the closing 1.
    CHECK(fractions.size() == seen.size() + 1);
    CHECK(fractions.back() == 1.0f);
    if (budget < 0) {
      // The whole sequence came through, and the last report counts the skeleton's joints
      // (the post-processing may merge duplicates, never add joints).
      CHECK(seen.size() == r.decode.tokens.size());
      CHECK(seen.back().token == r.decode.tokens.back());
      CHECK(seen.back().groups >= r.skeleton.num_joints());
      CHECK(seen.back().groups > 1);
    }
  }
}

TEST_CASE("skeleton.decode_progress: the CLI's line text") {
  CHECK(cli::decode_progress_text(120, 30, 1383, 41.0) == "120 tokens (30 joints), 41 ms/token, ETA <= 52 s");
  CHECK(cli::decode_progress_text(1, 0, 300, 0.0) == "1 tokens (0 joints)");
  CHECK(cli::decode_progress_text(40, 9, 30, 10.0, "bones") == "40 tokens (9 bones), 10 ms/token, ETA <= 0 s");
  CHECK(cli::decode_progress_text(10, 2, 1010, 2.04) == "10 tokens (2 joints), 2.0 ms/token, ETA <= 2 s");
}
