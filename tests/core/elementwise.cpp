#include <catch2/catch.hpp>

#include <cmath>

#include "core/pup.h"
#include "gradcheck.h"

using namespace pup;
using pup::test::rand64;
using V = std::vector<Tensor>;

TEST_CASE("core.elementwise: values against the C library") {
  Tensor x = from_vector<double>({-2, -0.5, 0.25, 1.5}, {4});
  auto v = [](const Tensor& t) { return t.to_vector<double>(); };
  CHECK(v(gelu(x))[0] == Approx(-2 * 0.5 * (1 + std::erf(-2 / std::sqrt(2.0)))));
  CHECK(v(sigmoid(x))[3] == Approx(1 / (1 + std::exp(-1.5))));
  CHECK(v(silu(x))[1] == Approx(-0.5 / (1 + std::exp(0.5))));
  CHECK(v(leaky_relu(x, 0.2))[0] == Approx(-0.4));
  CHECK(v(clamp(x, -1, 1)) == std::vector<double>{-1, -0.5, 0.25, 1});
  CHECK(v(acos(from_vector<double>({2.0}, {1})))[0] == Approx(std::acos(1 - 1e-7)));
  CHECK(v(pow(x, 2.0))[0] == 4);
  Tensor m = gt(x, 0.0);
  CHECK(m.dtype() == DType::Bool);
  CHECK(v(where(m, x, zeros({}, DType::F64))) == std::vector<double>{0, 0, 0.25, 1.5});
  CHECK(v(masked_fill(x, m, -9)) == std::vector<double>{-2, -0.5, -9, -9});
  CHECK(std::isnan(v(sqrt(x))[0]));
  CHECK(v(maximum(x, zeros({1}, DType::F64))) == std::vector<double>{0, 0, 0.25, 1.5});
  Tensor i = from_vector<int64_t>({1, 2}, {2});
  CHECK((i + i).to_vector<int64_t>() == std::vector<int64_t>{2, 4});
}

TEST_CASE("core.elementwise: gradient checks of every unary op") {
  Tensor x = rand64({3, 4}, 11, -0.9, 0.9);
  Tensor pos = rand64({3, 4}, 12, 0.2, 2.0);
  CHECK_GRAD([](const V& a) { return neg(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return exp(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return log(a[0]); }, {pos});
  CHECK_GRAD([](const V& a) { return sqrt(a[0]); }, {pos});
  CHECK_GRAD([](const V& a) { return rsqrt(a[0]); }, {pos});
  CHECK_GRAD([](const V& a) { return square(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return abs(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return sin(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return cos(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return acos(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return sigmoid(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return tanh(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return relu(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return leaky_relu(a[0], 0.1); }, {x});
  CHECK_GRAD([](const V& a) { return gelu(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return silu(a[0]); }, {x});
  CHECK_GRAD([](const V& a) { return clamp(a[0], -0.5, 0.5); }, {x});
  CHECK_GRAD([](const V& a) { return pow(a[0], 3.0); }, {x});
  CHECK_GRAD([](const V& a) { return pow(a[0], 0.5); }, {pos});
}

TEST_CASE("core.elementwise: gradient checks of binary ops with broadcasting and views") {
  Tensor a = rand64({2, 3}, 21), b = rand64({3}, 22), c = rand64({3, 2}, 23);
  Tensor pb = rand64({3}, 24, 0.5, 2.0);
  CHECK_GRAD([](const V& v) { return add(v[0], v[1]); }, {a, b});
  CHECK_GRAD([](const V& v) { return sub(v[0], v[1]); }, {a, b});
  CHECK_GRAD([](const V& v) { return mul(v[0], transpose(v[1], 0, 1)); }, {a, c});
  CHECK_GRAD([](const V& v) { return div(v[0], v[1]); }, {a, pb});
  CHECK_GRAD([](const V& v) { return pow(v[1], v[0]); }, {a, pb});
  CHECK_GRAD([](const V& v) { return maximum(v[0], v[1]); }, {a, b});
  CHECK_GRAD([](const V& v) { return minimum(v[0], v[1]); }, {a, b});
  CHECK_GRAD([](const V& v) { return where(gt(v[1], 0.0), v[0], mul(v[0], 3.0)); }, {a, b});
  CHECK_GRAD([](const V& v) { return rdiv(2.0, v[0]); }, {pb});
  CHECK_GRAD([](const V& v) { return slice(v[0], 1, 0, 3, 2); }, {a});
  CHECK_GRAD([](const V& v) { return reshape(permute(v[0], {1, 0}), {6}); }, {a});
}
