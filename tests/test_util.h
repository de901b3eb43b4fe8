#pragma once
// Comparisons shared by the golden and twin tests.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "core/tensor.h"

namespace pup::test {

// Largest |a - b| over all elements (any dtypes, compared as double). Equal values count 0, so
// matching infinities pass; a NaN on either side makes the result +inf so no tolerance accepts it.
inline double max_abs_diff(const Tensor& a, const Tensor& b) {
  INFO("shapes " << a.str() << " vs " << b.str());
  REQUIRE(a.shape() == b.shape());
  auto x = a.to_vector<double>(), y = b.to_vector<double>();
  double m = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    if (x[i] == y[i]) continue;
    double d = std::abs(x[i] - y[i]);
    if (std::isnan(d)) return std::numeric_limits<double>::infinity();
    m = std::max(m, d);
  }
  return m;
}

}  // namespace pup::test

// CHECK_CLOSE(name, got, want, tol): max |got - want| <= tol, reporting the difference found.
#define CHECK_CLOSE(name, got, want, tol)                                          \
  do {                                                                             \
    double _d = ::pup::test::max_abs_diff((got), (want));                          \
    INFO(name << ": max |diff| " << _d << " (tol " << (tol) << ")");               \
    CHECK(_d <= (tol));                                                            \
  } while (0)
