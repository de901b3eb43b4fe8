#include <catch2/catch.hpp>

#include "core/pup.h"
#include "gradcheck.h"

using namespace pup;
using pup::test::rand64;

TEST_CASE("core.autograd: leaves accumulate, graphs release and retain_graph keeps them") {
  Tensor x = from_vector<double>({1, 2, 3}, {3}).requires_grad_();
  Tensor y = sum(mul(x, x));
  y.backward(Tensor(), true);
  CHECK(x.grad().to_vector<double>() == std::vector<double>{2, 4, 6});
  y.backward();  // accumulates
  CHECK(x.grad().to_vector<double>() == std::vector<double>{4, 8, 12});
  CHECK_THROWS_WITH(y.backward(), Catch::Contains("already released"));
  x.zero_grad();
  CHECK(!x.grad().defined());
}

TEST_CASE("core.autograd: NoGrad builds no graph") {
  Tensor x = ones({3}, DType::F64).requires_grad_();
  NoGrad ng;
  Tensor y = mul(x, 2.0);
  CHECK(!y.requires_grad());
  CHECK(y.is_leaf());
}

TEST_CASE("core.autograd: non-scalar outputs need a cotangent and a diamond graph sums paths") {
  Tensor x = from_vector<double>({1, 2}, {2}).requires_grad_();
  Tensor y = mul(x, 3.0);
  CHECK_THROWS_WITH(y.backward(), Catch::Contains("explicit cotangent"));
  Tensor z = add(mul(y, y), y);  // dz/dx = (2y + 1) * 3
  z.backward(from_vector<double>({1, 1}, {2}));
  CHECK(x.grad().to_vector<double>() == std::vector<double>{(2 * 3 + 1) * 3.0, (2 * 6 + 1) * 3.0});
}

TEST_CASE("core.autograd: deep chains do not overflow the stack") {
  Tensor x = ones({1}, DType::F64).requires_grad_();
  Tensor y = x;
  for (int i = 0; i < 100000; ++i) y = add(y, 1e-6);
  sum(y).backward();
  CHECK(x.grad().item() == 1.0);
}

TEST_CASE("core.autograd: broadcast gradients fold back to the input shape") {
  Tensor a = rand64({3, 1}, 1), b = rand64({4}, 2);
  CHECK_GRAD([](const std::vector<Tensor>& v) { return mul(v[0], v[1]); }, {a, b});
  Tensor c = rand64({2, 3}, 3);
  CHECK_GRAD([](const std::vector<Tensor>& v) { return expand(unsqueeze(v[0], 0), {4, 2, 3}); }, {c});
}

TEST_CASE("core.autograd: dropping a deep graph without backward does not recurse") {
  Tensor x = ones({1}, DType::F64).requires_grad_();
  {
    Tensor y = x;
    for (int i = 0; i < 300000; ++i) y = add(y, 1.0);
    CHECK(y.item() == 300001.0);
  }
  CHECK(x.is_leaf());
}
