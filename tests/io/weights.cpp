#include <catch2/catch.hpp>

#include "core/pup.h"
#include "fixtures.h"
#include "io/safetensors.h"
#include "io/weights.h"

using namespace pup;

namespace {
std::string fx(const std::string& rel) { return pup::test::shared_dir() + "/fixtures/" + rel; }
}  // namespace

TEST_CASE("io.weights: a .pth and its safetensors load to the same tensors") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  TensorMap a = io::load_weights(fx("torch_pth/skeleton_tiny_fp32.pth"));
  TensorMap b = io::load_weights(fx("skeleton_tiny/weights.safetensors"));
  REQUIRE(a.size() == b.size());
  for (const auto& [name, t] : b) {
    REQUIRE(a.count(name));
    CHECK(amax(abs(sub(a.at(name).to(DType::F32), t.to(DType::F32)))).item() == 0.0);
  }
  TensorMap legacy = io::load_weights(fx("torch_pth/skeleton_tiny_fp32_legacy.pth"));
  CHECK(legacy.size() == b.size());
}

TEST_CASE("io.weights: checkpoints are recognised and checked against their model") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  TensorMap sk = io::load_weights(fx("torch_pth/skeleton_tiny_fp32.pth"));
  io::ModelCheck c = io::check_model_weights(sk, "auto", "skeleton_tiny_fp32.pth");
  CHECK(c.variant == "skeleton-joint");
  CHECK(c.metadata.at("puppeteer.bone_per_token") == "4");
  CHECK(c.parameters > 0);
  TensorMap skin = io::load_weights(fx("torch_pth/skinning_tiny_fp32.pth"));
  io::ModelCheck s = io::check_model_weights(skin, "auto", "skinning_tiny_fp32.pth");
  CHECK((s.variant == "skin-depth1" || s.variant == "skin-depth2"));
  CHECK(s.metadata.at("puppeteer.depth") == (s.variant == "skin-depth2" ? "2" : "1"));
}

TEST_CASE("io.weights: a damaged checkpoint lists every bad name in one error naming the file") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  TensorMap sk = io::load_weights(fx("torch_pth/skeleton_tiny_fp32.pth"));
  sk.erase("transformer.model.decoder.layers.0.fc1.bias");
  Tensor w = sk.at("transformer.model.decoder.layers.1.fc2.weight");
  sk["transformer.model.decoder.layers.1.fc2.weight"] = zeros({w.size(0), w.size(1) + 1});
  sk["stray.tensor"] = zeros({3});
  try {
    io::check_model_weights(sk, "auto", "broken.pth");
    FAIL("expected an error");
  } catch (const Error& e) {
    std::string m = e.what();
    INFO(m);
    CHECK(m.find("broken.pth") != std::string::npos);
    CHECK(m.find("layers.0.fc1.bias") != std::string::npos);
    CHECK(m.find("layers.1.fc2.weight") != std::string::npos);
    CHECK(m.find("stray.tensor") != std::string::npos);
  }
  TensorMap skin = io::load_weights(fx("torch_pth/skinning_tiny_fp32.pth"));
  CHECK_THROWS_WITH(io::check_model_weights(skin, "skeleton-joint", "skin.pth"), Catch::Contains("skin.pth"));
  CHECK_THROWS_WITH(io::check_model_weights(skin, "vae", "skin.pth"), Catch::Contains("--variant: got 'vae'"));
  TensorMap junk;
  junk["a"] = zeros({1});
  CHECK_THROWS_WITH(io::check_model_weights(junk, "auto", "junk.safetensors"),
                    Catch::Contains("not a checkpoint of any model"));
}
