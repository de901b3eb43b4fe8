#pragma once
// Shared by the anim tests: fixture loading and element-wise comparisons that name the worst
// element, so a failing golden check says where it fails.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <string>

#include "core/pup.h"
#include "fixtures.h"
#include "io/safetensors.h"

namespace pup::test {

inline TensorMap load_fixture(const std::string& name, const std::string& file) {
  return io::read_safetensors(shared_dir() + "/fixtures/" + name + "/" + file).tensors;
}

struct Diff {
  double worst = 0;      // max |a - b| - tol(b), > 0 means a failure
  double max_abs = 0;
  int64_t index = -1;
  double a = 0, b = 0;
};

// |a - b| <= atol + rtol |b| element-wise (b is the reference).
inline Diff compare(const Tensor& a, const Tensor& b, double atol, double rtol = 0) {
  REQUIRE(a.shape() == b.shape());
  auto va = a.to_vector<double>(), vb = b.to_vector<double>();
  Diff d;
  d.worst = -1e300;
  for (size_t i = 0; i < va.size(); ++i) {
    double e = std::abs(va[i] - vb[i]);
    if (std::isnan(va[i]) != std::isnan(vb[i])) e = 1e300;
    d.max_abs = std::max(d.max_abs, e);
    double over = e - (atol + rtol * std::abs(vb[i]));
    if (over > d.worst) {
      d.worst = over;
      d.index = int64_t(i);
      d.a = va[i];
      d.b = vb[i];
    }
  }
  return d;
}

inline double max_abs_diff(const Tensor& a, const Tensor& b) { return compare(a, b, 0).max_abs; }

}  // namespace pup::test

// CHECK_CLOSE(name, got, expected, atol, rtol): names the tensor and its worst element.
#define CHECK_CLOSE(name, got, expected, atol, rtol)                                          \
  do {                                                                                        \
    auto _d = ::pup::test::compare((got), (expected), (atol), (rtol));                        \
    INFO(name << ": worst element " << _d.index << " got " << _d.a << " expected " << _d.b    \
              << " (max abs diff " << _d.max_abs << ")");                                     \
    CHECK(_d.worst <= 0);                                                                     \
  } while (0)
