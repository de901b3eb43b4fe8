#include <catch2/catch.hpp>

#include "core/pup.h"
#include "nn/layers.h"

using namespace pup;

TEST_CASE("core.layers: layers register reference names and bind a checkpoint") {
  struct Tiny {
    nn::ParamRegistry reg{"Tiny"};
    nn::Linear fc;
    nn::LayerNorm ln;
    nn::Embedding emb;
    Tiny() {
      fc.declare(reg.scope("block.fc"), 3, 2);
      ln.declare(reg.scope("block.ln"), 2);
      emb.declare(reg.scope("tok"), 5, 3);
    }
  } m;
  TensorMap ck;
  ck["block.fc.weight"] = from_vector<float>({1, 0, 0, 0, 1, 0}, {2, 3});
  ck["block.fc.bias"] = from_vector<float>({0.5f, -0.5f}, {2});
  ck["block.ln.weight"] = ones({2});
  ck["block.ln.bias"] = zeros({2});
  ck["tok.weight"] = reshape(arange(15, DType::F32), {5, 3});
  m.reg.bind(ck);
  Tensor x = m.emb(from_vector<int64_t>({2}, {1}));  // row 2 = [6, 7, 8]
  Tensor y = m.fc(x);                                // [6.5, 6.5]
  CHECK(y.at({0, 0}) == 6.5f);
  CHECK(y.at({0, 1}) == 6.5f);
  Tensor z = m.ln(from_vector<float>({1, 3}, {1, 2}));
  CHECK(z.at({0, 0}) == Approx(-1).epsilon(1e-4));
  ck.erase("block.ln.bias");
  ck["block.fc.weight"] = zeros({3, 3});
  CHECK_THROWS_WITH(m.reg.bind(ck), Catch::Contains("block.ln.bias") && Catch::Contains("block.fc.weight"));
}
