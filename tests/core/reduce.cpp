#include <catch2/catch.hpp>

#include "core/pup.h"
#include "gradcheck.h"

using namespace pup;
using pup::test::rand64;
using V = std::vector<Tensor>;

TEST_CASE("core.reduce: values over axes with keepdim") {
  Tensor x = reshape(arange(24, DType::F64), {2, 3, 4});
  CHECK(sum(x).item() == 276);
  Tensor s = sum(x, {0, 2}, true);
  CHECK(s.shape() == Shape{1, 3, 1});
  CHECK(s.at({0, 1, 0}) == (4 + 5 + 6 + 7) + (16 + 17 + 18 + 19));
  CHECK(mean(x, {-1}).at({1, 2}) == 21.5);
  CHECK(var(x, {2}).at({0, 0}) == Approx(5.0 / 3.0));
  CHECK(var(x, {2}, 0).at({0, 0}) == Approx(1.25));
  auto [mv, mi] = max(x, 1);
  CHECK(mv.at({1, 3}) == 23);
  CHECK(mi.dtype() == DType::I64);
  CHECK(mi.at({1, 3}) == 2);
  CHECK(argmin(x, 2).at({1, 0}) == 0);
  CHECK(amax(x, {0, 1}).to_vector<double>() == std::vector<double>{20, 21, 22, 23});
  CHECK(norm(from_vector<double>({3, 4}, {2})).item() == 5);
  Tensor big = from_vector<double>({1000, 1000}, {2});
  CHECK(logsumexp(big, 0).item() == Approx(1000 + std::log(2.0)));
  Tensor ties = from_vector<double>({1, 3, 3}, {3});
  CHECK(argmax(ties, 0).item() == 1);  // first of the tied maxima
  CHECK(sum(ones({3}, DType::I64)).dtype() == DType::I64);
}

TEST_CASE("core.reduce: gradient checks") {
  Tensor x = rand64({2, 3, 4}, 31);
  CHECK_GRAD([](const V& v) { return sum(v[0], {1}); }, {x});
  CHECK_GRAD([](const V& v) { return sum(v[0], {0, 2}, true); }, {x});
  CHECK_GRAD([](const V& v) { return mean(v[0], {2}); }, {x});
  CHECK_GRAD([](const V& v) { return var(v[0], {0, 2}); }, {x});
  CHECK_GRAD([](const V& v) { return max(v[0], 1).first; }, {x});
  CHECK_GRAD([](const V& v) { return min(v[0], -1, true).first; }, {x});
  CHECK_GRAD([](const V& v) { return amax(v[0], {1, 2}); }, {x});
  CHECK_GRAD([](const V& v) { return norm(v[0], 2, {2}); }, {x});
  CHECK_GRAD([](const V& v) { return norm(v[0], 1, {0}); }, {x});
  CHECK_GRAD([](const V& v) { return norm(v[0], 3, {1}); }, {x});
  CHECK_GRAD([](const V& v) { return logsumexp(v[0], 1); }, {x});
  CHECK_GRAD([](const V& v) { return sum(transpose(v[0], 0, 2), {0}); }, {x});
}
