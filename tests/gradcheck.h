#pragma once
// The shared finite-difference harness: every differentiable op's backward is compared with
// central differences in f64. The scalar checked is sum(f(x) * c) with a fixed random cotangent c,
// so every output element contributes and a wrong element cannot hide.
#include <catch2/catch.hpp>

#include <cmath>
#include <functional>
#include <string>

#include "core/pup.h"

namespace pup::test {

struct GradCheck {
  double worst_abs = 0, worst_rel = 0;
  std::string worst;  // "input 1 element 7: analytic 0.3, numeric 0.31"
  bool ok = true;
};

using Fn = std::function<Tensor(const std::vector<Tensor>&)>;

// Inputs must be contiguous f64 tensors; those with requires_grad are checked. f may build views
// (transpose, slices, broadcasts) inside, which is how non-contiguous paths get covered.
inline GradCheck gradcheck(const Fn& f, std::vector<Tensor> inputs, double eps = 1e-6,
                           double atol = 1e-6, double rtol = 1e-4, uint64_t seed = 7) {
  GradCheck r;
  Tensor out = f(inputs);
  Generator gen(seed);
  Tensor cot = uniform(out.shape(), -1, 1, gen, out.dtype());
  auto loss = [&](const std::vector<Tensor>& xs) {
    NoGrad ng;
    return sum(mul(f(xs), cot)).item();
  };
  for (auto& x : inputs) x.zero_grad();
  sum(mul(out, cot)).backward();
  for (size_t k = 0; k < inputs.size(); ++k) {
    Tensor x = inputs[k];
    if (!x.requires_grad()) continue;
    REQUIRE(x.dtype() == DType::F64);
    REQUIRE(x.is_contiguous());
    Tensor g = x.grad();
    double* p = x.data<double>();
    for (int64_t i = 0; i < x.numel(); ++i) {
      double keep = p[i];
      p[i] = keep + eps;
      double lp = loss(inputs);
      p[i] = keep - eps;
      double lm = loss(inputs);
      p[i] = keep;
      double num = (lp - lm) / (2 * eps);
      double ana = g.defined() ? g.contiguous().data<double>()[i] : 0.0;
      double err = std::abs(num - ana);
      double rel = err / std::max(1e-12, std::abs(num));
      bool bad = err > atol + rtol * std::abs(num);
      if (err > r.worst_abs) {
        r.worst_abs = err;
        r.worst_rel = rel;
        r.worst = "input " + std::to_string(k) + " element " + std::to_string(i) + ": analytic " +
                  std::to_string(ana) + ", numeric " + std::to_string(num);
      }
      if (bad) r.ok = false;
    }
  }
  return r;
}

inline Tensor rand64(const Shape& s, uint64_t seed, double lo = -1, double hi = 1, bool grad = true) {
  Generator g(seed);
  Tensor t = uniform(s, lo, hi, g, DType::F64);
  if (grad) t.requires_grad_();
  return t;
}

}  // namespace pup::test

// CHECK_GRAD(f, inputs...) fails with the worst element named.
#define CHECK_GRAD(fn, ...)                                              \
  do {                                                                   \
    auto _gc = ::pup::test::gradcheck((fn), __VA_ARGS__);                \
    INFO("worst: " << _gc.worst << " (abs " << _gc.worst_abs << ")");    \
    CHECK(_gc.ok);                                                       \
  } while (0)
