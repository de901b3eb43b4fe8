#include <catch2/catch.hpp>

#include <fstream>
#include <sstream>

#include "io/weights_doc.h"
#include "nn/module.h"
#include "nn/param_table.h"

using namespace pup;

TEST_CASE("io.weights_doc: repeated layers fold into index ranges") {
  nn::ParamRegistry reg("t");
  Tensor a[3], b[3], c;
  for (int i = 0; i < 3; ++i) {
    reg.param("layers." + std::to_string(i) + ".fc.weight", &a[i], {4, 2});
    reg.param("layers." + std::to_string(i) + ".fc.bias", &b[i], {4});
  }
  reg.buffer("basis", &c, {6, 24});
  std::string t = nn::param_table_markdown(reg);
  CHECK(t.find("| `layers.{0..2}.fc.weight` | [4, 2] | param |") != std::string::npos);
  CHECK(t.find("| `layers.{0..2}.fc.bias` | [4] | param |") != std::string::npos);
  CHECK(t.find("| `basis` | [6, 24] | buffer |") != std::string::npos);
  CHECK(t.find("7 tensors, 180 elements.") != std::string::npos);
  std::string only = nn::param_table_markdown(reg, {{"layers."}, {"layers.1."}});
  CHECK(only.find("`layers.{0,2}.fc.weight`") != std::string::npos);
  CHECK(only.find("basis") == std::string::npos);
  CHECK(only.find("4 tensors, 24 elements.") != std::string::npos);
}

TEST_CASE("io.weights_doc: weights_format.md is up to date with the model registries") {
  std::ifstream in(std::string(PUP_SOURCE_DIR) + "/weights_format.md", std::ios::binary);
  REQUIRE(in.good());
  std::stringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str();
  INFO("regenerate with: ./build/puppeteer weights-doc weights_format.md");
  CHECK(io::render_weights_doc(text) == text);
  for (const std::string& m : io::weights_doc_models())
    CHECK(text.find("<!-- generated:" + m + " -->") != std::string::npos);
}
