#include <catch2/catch.hpp>

#include <omp.h>

#include <cmath>
#include <limits>

#include "core/ops/nn.h"
#include "core/pup.h"
#include "gradcheck.h"

using namespace pup;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {

std::vector<double> vec(const Tensor& t) { return t.to_vector<double>(); }

// Largest |a - b| (NaN counts as infinitely far), so one CHECK covers a whole tensor.
double max_diff(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return INFINITY;
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    double d = std::abs(a[i] - b[i]);
    m = std::isnan(d) ? INFINITY : std::max(m, d);
  }
  return m;
}

// [outer, n, inner] reading of a contiguous shape around axis `dim`.
struct Lay {
  int64_t outer = 1, n = 1, inner = 1;
  int64_t at(int64_t o, int64_t k, int64_t i) const { return (o * n + k) * inner + i; }
};
Lay lay(const Shape& s, int64_t dim) {
  Lay l;
  for (int64_t d = 0; d < int64_t(s.size()); ++d)
    (d < dim ? l.outer : d == dim ? l.n : l.inner) *= s[d];
  return l;
}

// The naive twins: textbook formulas in double with plain loops.
std::vector<double> naive_softmax(const std::vector<double>& x, Lay l, bool log) {
  std::vector<double> y(x.size());
  for (int64_t o = 0; o < l.outer; ++o)
    for (int64_t i = 0; i < l.inner; ++i) {
      double m = -INFINITY, s = 0;
      for (int64_t k = 0; k < l.n; ++k) m = std::max(m, x[l.at(o, k, i)]);
      for (int64_t k = 0; k < l.n; ++k) s += std::exp(x[l.at(o, k, i)] - m);
      for (int64_t k = 0; k < l.n; ++k) {
        double v = x[l.at(o, k, i)] - m;
        y[l.at(o, k, i)] = log ? v - std::log(s) : std::exp(v) / s;
      }
    }
  return y;
}

// x [N, C, S] normalised per (n, group); w/b per channel (empty: none).
std::vector<double> naive_group_norm(const std::vector<double>& x, int64_t N, int64_t C, int64_t S,
                                     int64_t G, const std::vector<double>& w,
                                     const std::vector<double>& b, double eps) {
  std::vector<double> y(x.size());
  const int64_t cg = C / G;
  for (int64_t n = 0; n < N; ++n)
    for (int64_t g = 0; g < G; ++g) {
      double s = 0, v = 0;
      for (int64_t c = g * cg; c < (g + 1) * cg; ++c)
        for (int64_t k = 0; k < S; ++k) s += x[(n * C + c) * S + k];
      double mu = s / double(cg * S);
      for (int64_t c = g * cg; c < (g + 1) * cg; ++c)
        for (int64_t k = 0; k < S; ++k) v += std::pow(x[(n * C + c) * S + k] - mu, 2);
      double rstd = 1 / std::sqrt(v / double(cg * S) + eps);
      for (int64_t c = g * cg; c < (g + 1) * cg; ++c)
        for (int64_t k = 0; k < S; ++k) {
          int64_t i = (n * C + c) * S + k;
          y[i] = (x[i] - mu) * rstd * (w.empty() ? 1 : w[c]) + (b.empty() ? 0 : b[c]);
        }
    }
  return y;
}

// Per-sample cross entropy with class targets, from log-probabilities (label smoothing e).
std::vector<double> naive_ce(const std::vector<double>& x, Lay l, const std::vector<int64_t>& t,
                             int64_t ignore, double e) {
  std::vector<double> lp = naive_softmax(x, l, true), loss;
  for (int64_t o = 0; o < l.outer; ++o)
    for (int64_t i = 0; i < l.inner; ++i) {
      int64_t c = t[o * l.inner + i];
      if (c == ignore) {
        loss.push_back(0);
        continue;
      }
      double all = 0;
      for (int64_t k = 0; k < l.n; ++k) all -= lp[l.at(o, k, i)];
      loss.push_back(-(1 - e) * lp[l.at(o, c, i)] + e / double(l.n) * all);
    }
  return loss;
}

Tensor i64(const std::vector<int64_t>& v, const Shape& s) { return from_vector<int64_t>(v, s); }

}  // namespace

// ---- softmax ---------------------------------------------------------------------------------

TEST_CASE("core.nn: softmax and log_softmax values by hand") {
  Tensor x = from_vector<double>({1, 2, 3}, {3});
  std::vector<double> sm = {0.09003057317038046, 0.24472847105479767, 0.6652409557748219};
  std::vector<double> lsm = {-2.40760596444438, -1.4076059644443801, -0.40760596444438013};
  CHECK(max_diff(vec(softmax(x, 0)), sm) < 1e-15);
  CHECK(max_diff(vec(log_softmax(x, -1)), lsm) < 1e-15);
  CHECK(max_diff(vec(softmax(x.to(DType::F32), 0)), sm) < 1e-7);
  CHECK(softmax(x.to(DType::F32), 0).dtype() == DType::F32);

  // Stable at large logits; -inf entries get probability 0 (attention masks).
  Tensor big = from_vector<double>({1000, 1000, -INFINITY}, {3});
  CHECK(vec(softmax(big, 0)) == std::vector<double>{0.5, 0.5, 0});
  CHECK(vec(log_softmax(big, 0))[0] == Approx(-std::log(2.0)));
  Tensor allinf = full({2}, -INFINITY, DType::F64);
  CHECK(std::isnan(vec(softmax(allinf, 0))[0]));  // PyTorch gives NaN for a fully masked row

  // Along a leading axis: columns sum to one.
  Tensor m = from_vector<double>({1, 2, 3, 4, 6, 8}, {2, 3});
  Tensor s0 = softmax(m, 0);
  CHECK(s0.shape() == Shape{2, 3});
  CHECK(s0.is_contiguous());
  CHECK(s0.at({0, 0}) == Approx(1 / (1 + std::exp(3.0))));
  CHECK(s0.at({1, 2}) == Approx(1 / (1 + std::exp(-5.0))));
  CHECK(softmax(scalar(3.0, DType::F64), 0).item() == 1);
  CHECK_THROWS_WITH(softmax(m, 2), Catch::Contains("[softmax] axis: got 2"));
  CHECK_THROWS_WITH(softmax(i64({1}, {1}), 0), Catch::Contains("dtype: got i64"));
}

TEST_CASE("core.nn: softmax matches its naive twin on every axis of a large tensor") {
  Generator gen(3);
  Shape s{6, 70, 80};  // 33600 elements: above the parallel threshold
  Tensor x = normal(s, 0, 3, gen, DType::F32);
  std::vector<double> xv = vec(x);
  for (int64_t d = 0; d < 3; ++d) {
    INFO("dim " << d);
    CHECK(max_diff(vec(softmax(x, d)), naive_softmax(xv, lay(s, d), false)) < 1e-6);
    CHECK(max_diff(vec(log_softmax(x, d)), naive_softmax(xv, lay(s, d), true)) < 1e-5);
  }
  // A transposed (non-contiguous) input reads the same values.
  Tensor xt = transpose(x, 0, 2);
  Tensor ref = transpose(softmax(x, 0), 0, 2).contiguous();
  CHECK(max_diff(vec(softmax(xt, 2)), vec(ref)) == 0);
}

TEST_CASE("core.nn: softmax gradient checks") {
  Tensor x = rand64({3, 4, 2}, 41, -2, 2);
  for (int64_t d : {0, 1, -1}) {
    CHECK_GRAD([d](const V& v) { return softmax(v[0], d); }, {x});
    CHECK_GRAD([d](const V& v) { return log_softmax(v[0], d); }, {x});
  }
  CHECK_GRAD([](const V& v) { return softmax(transpose(v[0], 0, 2), -1); }, {x});
  CHECK_GRAD([](const V& v) { return log_softmax(transpose(v[0], 1, 2), 1); }, {x});
  // Broadcast input: the gradient of an expanded row sums back.
  Tensor r = rand64({1, 5}, 42);
  CHECK_GRAD([](const V& v) { return log_softmax(expand(v[0], {3, 5}), 1); }, {r});
}

// ---- layer norm ------------------------------------------------------------------------------

TEST_CASE("core.nn: layer_norm values by hand and against its naive twin") {
  Tensor x = from_vector<double>({1, 2, 3, 4}, {1, 4});
  // mean 2.5, biased variance 1.25.
  std::vector<double> want;
  for (double v : {1.0, 2.0, 3.0, 4.0}) want.push_back((v - 2.5) / std::sqrt(1.25 + 1e-5));
  CHECK(max_diff(vec(layer_norm(x, {4})), want) < 1e-15);
  CHECK(vec(layer_norm(x, {4}))[0] == Approx(-1.3416354199689269));
  Tensor w = from_vector<double>({1, 2, 3, 4}, {4}), b = from_vector<double>({0, 1, 0, -1}, {4});
  std::vector<double> wb;
  for (int i = 0; i < 4; ++i) wb.push_back(want[i] * (i + 1) + std::vector<double>{0, 1, 0, -1}[i]);
  CHECK(max_diff(vec(layer_norm(x, {4}, w, b)), wb) < 1e-14);
  CHECK(vec(layer_norm(x, {4}, Tensor(), Tensor(), 0.75))[3] == Approx(1.5 / std::sqrt(2.0)));

  // Over the last two axes of a large f32 tensor: the twin is group_norm with one group.
  Generator gen(5);
  Tensor big = normal({300, 12, 10}, 1, 2, gen, DType::F32);
  Tensor bw = normal({12, 10}, 1, 1, gen, DType::F32), bb = normal({12, 10}, 0, 1, gen, DType::F32);
  std::vector<double> wv = vec(bw), bv = vec(bb),
                      ref = naive_group_norm(vec(big), 300, 1, 120, 1, {}, {}, 1e-5);
  for (size_t i = 0; i < ref.size(); ++i) ref[i] = ref[i] * wv[i % 120] + bv[i % 120];
  CHECK(max_diff(vec(layer_norm(big, {12, 10}, bw, bb)), ref) < 2e-5);

  CHECK_THROWS_WITH(layer_norm(x, {3}), Catch::Contains("[layer_norm] input shape: got [1, 4]"));
  CHECK_THROWS_WITH(layer_norm(x, {4}, ones({3}, DType::F64)),
                    Catch::Contains("weight shape: got [3], expected [4]"));
  CHECK_THROWS_WITH(layer_norm(x, {4}, ones({4}, DType::F32)), Catch::Contains("weight dtype"));
}

TEST_CASE("core.nn: layer_norm gradient checks") {
  Tensor x = rand64({3, 4}, 51), w = rand64({4}, 52, 0.5, 1.5), b = rand64({4}, 53);
  CHECK_GRAD([](const V& v) { return layer_norm(v[0], {4}, v[1], v[2]); }, {x, w, b});
  CHECK_GRAD([](const V& v) { return layer_norm(v[0], {4}); }, {x});
  CHECK_GRAD([](const V& v) { return layer_norm(transpose(v[0], 0, 1), {3}, v[1]); },
             {x, rand64({3}, 54)});
  Tensor x3 = rand64({2, 3, 4}, 55), w2 = rand64({3, 4}, 56), b2 = rand64({3, 4}, 57);
  CHECK_GRAD([](const V& v) { return layer_norm(v[0], {3, 4}, v[1], v[2], 1e-3); }, {x3, w2, b2});
  // Only the bias requires grad.
  Tensor wc = rand64({4}, 58, 0.5, 1.5, false);
  CHECK_GRAD([wc](const V& v) { return layer_norm(v[0], {4}, wc, v[1]); },
             {rand64({3, 4}, 59, -1, 1, false), b});
}

// ---- group / instance norm -------------------------------------------------------------------

TEST_CASE("core.nn: group_norm and instance_norm against their naive twin") {
  Generator gen(9);
  // 1-d spatial, groups 2 of 2 channels, with per-channel affine.
  Tensor x = normal({2, 4, 5}, 0, 2, gen, DType::F64);
  Tensor w = normal({4}, 1, 1, gen, DType::F64), b = normal({4}, 0, 1, gen, DType::F64);
  CHECK(max_diff(vec(group_norm(x, 2, w, b)),
                 naive_group_norm(vec(x), 2, 4, 5, 2, vec(w), vec(b), 1e-5)) < 1e-12);
  CHECK(max_diff(vec(group_norm(x, 1)), naive_group_norm(vec(x), 2, 4, 5, 1, {}, {}, 1e-5)) <
        1e-12);
  CHECK(max_diff(vec(instance_norm(x, w, b, 1e-3)),
                 naive_group_norm(vec(x), 2, 4, 5, 4, vec(w), vec(b), 1e-3)) < 1e-12);
  // No spatial axes for group_norm ([N, C]) and three for both.
  Tensor x2 = normal({3, 6}, 0, 1, gen, DType::F64);
  CHECK(max_diff(vec(group_norm(x2, 3)), naive_group_norm(vec(x2), 3, 6, 1, 3, {}, {}, 1e-5)) <
        1e-12);
  Tensor x5 = normal({2, 4, 3, 2, 4}, 0, 1, gen, DType::F32);
  CHECK(max_diff(vec(group_norm(x5, 2, w.to(DType::F32), b.to(DType::F32))),
                 naive_group_norm(vec(x5), 2, 4, 24, 2, vec(w.to(DType::F32)),
                                  vec(b.to(DType::F32)), 1e-5)) < 1e-5);
  CHECK(max_diff(vec(instance_norm(x5)), naive_group_norm(vec(x5), 2, 4, 24, 4, {}, {}, 1e-5)) <
        1e-5);
  // Hand case: one channel [1, 3] normalises to -+sqrt(1.5) around 0 (mean 2, variance 2/3).
  Tensor h = from_vector<double>({1, 2, 3}, {1, 1, 3});
  CHECK(vec(instance_norm(h, Tensor(), Tensor(), 0))[0] == Approx(-std::sqrt(1.5)));

  // Large enough for the parallel paths, forward and backward.
  Tensor xl = normal({4, 8, 40, 30}, 0, 1, gen, DType::F32);
  CHECK(max_diff(vec(group_norm(xl, 4)), naive_group_norm(vec(xl), 4, 8, 1200, 4, {}, {}, 1e-5)) <
        1e-5);

  CHECK_THROWS_WITH(group_norm(x, 3), Catch::Contains("[group_norm] groups: got 3 for 4 channels"));
  CHECK_THROWS_WITH(group_norm(x, 2, ones({2}, DType::F64)),
                    Catch::Contains("weight shape: got [2], expected [4]"));
  CHECK_THROWS_WITH(instance_norm(x2), Catch::Contains("expected more than 1 spatial element"));
  CHECK_THROWS_WITH(group_norm(ones({4}, DType::F64), 1), Catch::Contains("expected [N, C, *]"));
  CHECK_THROWS_WITH(group_norm(ones({1, 2}, DType::F64), 2),
                    Catch::Contains("more than 1 value per channel"));
}

TEST_CASE("core.nn: group_norm and instance_norm gradient checks") {
  Tensor x = rand64({2, 4, 3}, 61), w = rand64({4}, 62, 0.5, 1.5), b = rand64({4}, 63);
  CHECK_GRAD([](const V& v) { return group_norm(v[0], 2, v[1], v[2]); }, {x, w, b});
  CHECK_GRAD([](const V& v) { return group_norm(v[0], 1); }, {x});
  CHECK_GRAD([](const V& v) { return instance_norm(v[0], v[1], v[2]); }, {x, w, b});
  // [N, C, L] built from a transposed [N, L, C] tensor, 3 spatial axes, and [N, C].
  Tensor xt = rand64({2, 3, 4}, 64);
  CHECK_GRAD([](const V& v) { return group_norm(transpose(v[0], 1, 2), 2, v[1]); }, {xt, w});
  Tensor x5 = rand64({1, 4, 2, 3, 2}, 65);
  CHECK_GRAD([](const V& v) { return instance_norm(v[0], Tensor(), v[1]); }, {x5, b});
  CHECK_GRAD([](const V& v) { return group_norm(v[0], 2, v[1], v[2], 1e-2); }, {x5, w, b});
  CHECK_GRAD([](const V& v) { return group_norm(v[0], 2, v[1], v[2]); },
             {rand64({3, 4}, 66), w, b});
}

// ---- embedding -------------------------------------------------------------------------------

TEST_CASE("core.nn: embedding rows, repeats in the gradient, and range errors") {
  Tensor w = reshape(arange(12, DType::F64), {4, 3});
  Tensor idx = i64({3, 0, 3, 1}, {2, 2});
  Tensor e = embedding(w, idx);
  CHECK(e.shape() == Shape{2, 2, 3});
  CHECK(vec(e) == std::vector<double>{9, 10, 11, 0, 1, 2, 9, 10, 11, 3, 4, 5});
  CHECK(vec(embedding(w, from_vector<int32_t>({2}, {1}))) == std::vector<double>{6, 7, 8});
  CHECK(embedding(w, i64({1}, {})).shape() == Shape{3});

  Tensor wg = w.clone().requires_grad_();
  sum(embedding(wg, idx)).backward();
  CHECK(vec(wg.grad()) == std::vector<double>{1, 1, 1, 1, 1, 1, 0, 0, 0, 2, 2, 2});

  CHECK_THROWS_WITH(embedding(w, i64({0, 4}, {2})),
                    Catch::Contains("[embedding] index out of range: got 4 at position 1") &&
                        Catch::Contains("V = 4"));
  CHECK_THROWS_WITH(embedding(w, i64({-1}, {1})), Catch::Contains("got -1"));
  CHECK_THROWS_WITH(embedding(w, from_vector<double>({0}, {1})),
                    Catch::Contains("indices dtype: got f64"));
}

TEST_CASE("core.nn: embedding gradient checks") {
  Tensor idx = i64({2, 0, 2, 4, 2, 1}, {2, 3});
  CHECK_GRAD([idx](const V& v) { return embedding(v[0], idx); }, {rand64({5, 3}, 71)});
  CHECK_GRAD([idx](const V& v) { return embedding(transpose(v[0], 0, 1), idx); },
             {rand64({3, 5}, 72)});
  // Large table for the parallel scatter: the gradient is the count of each index times g.
  Tensor big = zeros({50, 1000}, DType::F32).requires_grad_();
  std::vector<int64_t> iv;
  for (int64_t k = 0; k < 200; ++k) iv.push_back((k * 7) % 50);
  embedding(big, i64(iv, {200})).backward(ones({200, 1000}, DType::F32));
  CHECK(big.grad().at({0, 999}) == 4);
  CHECK(sum(big.grad()).item() == 200000);
}

// ---- cross entropy ---------------------------------------------------------------------------

TEST_CASE("core.nn: cross_entropy with class targets by hand") {
  Tensor x = from_vector<double>({1, 2, 3, 1, 1, 1}, {2, 3});
  const double l0 = 0.40760596444438013, l1 = std::log(3.0);
  CHECK(cross_entropy(x, i64({2, 0}, {2})).item() == Approx(0.753109126556245).epsilon(1e-14));
  CHECK(cross_entropy(x, i64({2, 0}, {2}), Reduction::Sum).item() ==
        Approx(l0 + l1).epsilon(1e-14));
  Tensor none = cross_entropy(x, i64({2, 0}, {2}), Reduction::None);
  CHECK(none.shape() == Shape{2});
  CHECK(max_diff(vec(none), {l0, l1}) < 1e-15);
  // Ignored samples drop out of the sum and of the mean's count; all ignored gives NaN.
  CHECK(cross_entropy(x, i64({2, -100}, {2})).item() == Approx(l0).epsilon(1e-14));
  CHECK(cross_entropy(x, i64({7, 0}, {2}), Reduction::Mean, 7).item() == Approx(l1).epsilon(1e-14));
  CHECK(vec(cross_entropy(x, i64({-100, 0}, {2}), Reduction::None))[0] == 0);
  CHECK(std::isnan(cross_entropy(x, i64({-100, -100}, {2})).item()));
  // label_smoothing 0.1 on [1, 2, 3] -> 2: 0.9 * 0.4076 + 0.1 * mean(-log p) = 0.4076 + 0.1.
  Tensor x0 = from_vector<double>({1, 2, 3}, {1, 3});
  CHECK(cross_entropy(x0, i64({2}, {1}), Reduction::Mean, -100, 0.1).item() ==
        Approx(0.50760596444438013).epsilon(1e-14));
  // Unbatched [C] logits with a 0-d target.
  CHECK(cross_entropy(from_vector<double>({1, 2, 3}, {3}), i64({2}, {})).item() == Approx(l0));
  CHECK(cross_entropy(x.to(DType::F32), i64({2, 0}, {2})).dtype() == DType::F32);

  CHECK_THROWS_WITH(cross_entropy(x, i64({3, 0}, {2})),
                    Catch::Contains("[cross_entropy] target out of range: got 3 at sample 0"));
  CHECK_THROWS_WITH(cross_entropy(x, i64({0, 0, 0}, {3})),
                    Catch::Contains("class target shape: got [3], expected [2]"));
  CHECK_THROWS_WITH(cross_entropy(x, from_vector<int32_t>({0, 0}, {2})),
                    Catch::Contains("class target dtype: got i32"));
  CHECK_THROWS_WITH(cross_entropy(x, zeros({2, 2}, DType::F64)),
                    Catch::Contains("soft target shape"));
  CHECK_THROWS_WITH(cross_entropy(x, i64({0, 0}, {2}), Reduction::Mean, -100, 1.5),
                    Catch::Contains("label_smoothing: got 1.5"));
}

TEST_CASE("core.nn: cross_entropy with spatial axes and soft targets against the naive twin") {
  Generator gen(13);
  Shape s{3, 5, 4, 2};  // [N, C, d1, d2]
  Tensor x = normal(s, 0, 2, gen, DType::F64);
  std::vector<int64_t> t;
  for (int64_t i = 0; i < 24; ++i) t.push_back(i % 6 == 5 ? -100 : (i * 3) % 5);
  Tensor tt = i64(t, {3, 4, 2});
  std::vector<double> ref = naive_ce(vec(x), lay(s, 1), t, -100, 0);
  Tensor none = cross_entropy(x, tt, Reduction::None);
  CHECK(none.shape() == Shape{3, 4, 2});
  CHECK(max_diff(vec(none), ref) < 1e-13);
  double tot = 0;
  for (double v : ref) tot += v;
  CHECK(cross_entropy(x, tt).item() == Approx(tot / 20).epsilon(1e-13));  // 4 of 24 ignored
  std::vector<double> refs = naive_ce(vec(x), lay(s, 1), t, -100, 0.2);
  CHECK(max_diff(vec(cross_entropy(x, tt, Reduction::None, -100, 0.2)), refs) < 1e-13);

  // One-hot soft targets equal the class loss; mean divides by every sample.
  std::vector<double> oh(size_t(shape_numel(s)), 0.0);
  Lay l = lay(s, 1);
  std::vector<int64_t> tc;
  for (int64_t i = 0; i < 24; ++i) tc.push_back(i % 5);
  for (int64_t o = 0; o < 3; ++o)
    for (int64_t i = 0; i < 8; ++i) oh[l.at(o, tc[o * 8 + i], i)] = 1;
  Tensor soft = from_vector<double>(oh, s);
  std::vector<double> refc = naive_ce(vec(x), l, tc, -100, 0.3);
  CHECK(max_diff(vec(cross_entropy(x, soft, Reduction::None, -100, 0.3)), refc) < 1e-13);
  double totc = 0;
  for (double v : refc) totc += v;
  CHECK(cross_entropy(x, soft, Reduction::Mean, -100, 0.3).item() ==
        Approx(totc / 24).epsilon(1e-13));
  // A uniform soft target gives log C minus nothing extra when logits are equal.
  Tensor eq = zeros({2, 4}, DType::F64), uni = full({2, 4}, 0.25, DType::F64);
  CHECK(cross_entropy(eq, uni).item() == Approx(std::log(4.0)));

  // Large [N, C] f32: the parallel path against the twin.
  Tensor xb = normal({2000, 20}, 0, 3, gen, DType::F32);
  std::vector<int64_t> tb;
  for (int64_t i = 0; i < 2000; ++i) tb.push_back((i * 11) % 20);
  CHECK(max_diff(vec(cross_entropy(xb, i64(tb, {2000}), Reduction::None)),
                 naive_ce(vec(xb), lay({2000, 20}, 1), tb, -100, 0)) < 1e-5);
}

TEST_CASE("core.nn: cross_entropy gradient checks") {
  Tensor x = rand64({4, 5}, 81, -2, 2);
  Tensor t = i64({1, -100, 4, 0}, {4});
  CHECK_GRAD([t](const V& v) { return cross_entropy(v[0], t); }, {x});
  CHECK_GRAD([t](const V& v) { return cross_entropy(v[0], t, Reduction::Sum); }, {x});
  CHECK_GRAD([t](const V& v) { return cross_entropy(v[0], t, Reduction::None); }, {x});
  CHECK_GRAD([t](const V& v) { return cross_entropy(v[0], t, Reduction::Mean, -100, 0.25); }, {x});
  CHECK_GRAD([t](const V& v) { return cross_entropy(transpose(v[0], 0, 1), t); },
             {rand64({5, 4}, 82)});
  Tensor t3 = i64({0, 2, -100, 1, 2, 2}, {2, 3});
  CHECK_GRAD([t3](const V& v) { return cross_entropy(v[0], t3, Reduction::None, -100, 0.1); },
             {rand64({2, 3, 3}, 83, -2, 2)});
  CHECK_GRAD(
      [t3](const V& v) {
        return cross_entropy(permute(v[0], {0, 2, 1}), t3);
      },
      {rand64({2, 3, 3}, 84, -2, 2)});
  // Soft targets: differentiable in the logits and the target (which need not sum to one).
  Tensor p = rand64({2, 3, 4}, 85, 0.05, 1);
  CHECK_GRAD([](const V& v) { return cross_entropy(v[0], v[1]); },
             {rand64({2, 3, 4}, 86, -2, 2), p});
  CHECK_GRAD([](const V& v) { return cross_entropy(v[0], v[1], Reduction::None, -100, 0.2); },
             {rand64({3, 4}, 87, -2, 2), rand64({3, 4}, 88, 0, 1)});
  CHECK_GRAD([](const V& v) { return cross_entropy(v[0], softmax(v[1], 1), Reduction::Sum); },
             {rand64({3, 4}, 89, -2, 2), rand64({3, 4}, 90)});
}

// ---- binary cross entropy --------------------------------------------------------------------

TEST_CASE("core.nn: binary_cross_entropy values, clamping and the PyTorch gradient") {
  Tensor p = from_vector<double>({0.2, 0.9, 0, 1}, {4}), t = from_vector<double>({0, 1, 1, 0}, {4});
  std::vector<double> want = {-std::log(0.8), -std::log(0.9), 100, 100};
  CHECK(max_diff(vec(binary_cross_entropy(p, t, Reduction::None)), want) < 1e-14);
  CHECK(binary_cross_entropy(p, t).item() == Approx((want[0] + want[1] + 200) / 4));
  CHECK(binary_cross_entropy(p, t, Reduction::Sum).item() == Approx(want[0] + want[1] + 200));
  // Soft target: t = 0.3 at p = 0.6.
  CHECK(binary_cross_entropy(from_vector<double>({0.6}, {1}), from_vector<double>({0.3}, {1}))
            .item() == Approx(-(0.3 * std::log(0.6) + 0.7 * std::log(0.4))));
  // At p = 0 with t = 1 the gradient is PyTorch's (p - t) / max(p (1 - p), 1e-12).
  Tensor pg = from_vector<double>({0.0, 0.5}, {2}).requires_grad_();
  binary_cross_entropy(pg, from_vector<double>({1, 0}, {2}), Reduction::Sum).backward();
  CHECK(vec(pg.grad())[0] == Approx(-1e12));
  CHECK(vec(pg.grad())[1] == Approx(2.0));
  CHECK_THROWS_WITH(
      binary_cross_entropy(from_vector<double>({1.5}, {1}), from_vector<double>({1}, {1})),
      Catch::Contains("[binary_cross_entropy] input value out of [0, 1]: got 1.5"));
  CHECK_THROWS_WITH(binary_cross_entropy(p, zeros({2}, DType::F64)),
                    Catch::Contains("target shape"));
}

TEST_CASE("core.nn: binary_cross_entropy gradient checks") {
  Tensor p = rand64({3, 4}, 91, 0.05, 0.95), t = rand64({3, 4}, 92, 0, 1);
  for (Reduction r : {Reduction::Mean, Reduction::Sum, Reduction::None})
    CHECK_GRAD([r](const V& v) { return binary_cross_entropy(v[0], v[1], r); }, {p, t});
  CHECK_GRAD([](const V& v) { return binary_cross_entropy(sigmoid(transpose(v[0], 0, 1)), v[1]); },
             {rand64({4, 3}, 93, -3, 3), t});
}

// ---- charbonnier -----------------------------------------------------------------------------

TEST_CASE("core.nn: charbonnier values and gradients") {
  Tensor x = from_vector<double>({0, 3, -4}, {3});
  CHECK(vec(charbonnier(x))[0] == Approx(1e-3).epsilon(1e-12));  // the per-pixel floor
  CHECK(vec(charbonnier(x, 16)) == std::vector<double>{4, 5, std::sqrt(32.0)});
  Tensor d = from_vector<double>({3, 4, 0, 0}, {2, 2});
  Tensor cn = charbonnier_norm(d, 1, 0.0);
  CHECK(cn.shape() == Shape{2});
  CHECK(vec(cn) == std::vector<double>{5, 0});
  CHECK(charbonnier_norm(d, 0, 1e-6, true).shape() == Shape{1, 2});
  CHECK(vec(charbonnier_norm(d, 1))[1] == Approx(1e-3).epsilon(1e-12));
  // At d = 0 the gradient is 0, not the NaN of sqrt(sum(d^2)) + eps.
  Tensor z = zeros({1, 2}, DType::F64).requires_grad_();
  sum(charbonnier_norm(z, 1)).backward();
  CHECK(vec(z.grad()) == std::vector<double>{0, 0});

  CHECK_GRAD([](const V& v) { return charbonnier(v[0]); }, {rand64({3, 4}, 101)});
  CHECK_GRAD([](const V& v) { return charbonnier(transpose(v[0], 0, 1), 0.01); },
             {rand64({3, 4}, 102)});
  CHECK_GRAD([](const V& v) { return charbonnier_norm(v[0], -1); }, {rand64({3, 2}, 103)});
  CHECK_GRAD([](const V& v) { return charbonnier_norm(transpose(v[0], 0, 2), 1, 1e-3, true); },
             {rand64({2, 3, 4}, 104)});
}

// ---- fused vs composed, determinism ----------------------------------------------------------

TEST_CASE("core.nn: fused backwards match graphs of primitive ops on large f32 inputs") {
  Generator gen(21);
  auto grad_of = [](const Tensor& x0, const std::function<Tensor(const Tensor&)>& f,
                    const Tensor& cot) {
    Tensor x = x0.clone().requires_grad_();
    sum(mul(f(x), cot)).backward();
    return vec(x.grad());
  };
  Tensor x = normal({64, 40, 16}, 0, 2, gen, DType::F32);
  Tensor cot = normal({64, 40, 16}, 0, 1, gen, DType::F32);
  auto sm = [](const Tensor& v) { return softmax(v, 1); };
  auto sm_ref = [](const Tensor& v) { return exp(sub(v, logsumexp(v, 1, true))); };
  CHECK(max_diff(grad_of(x, sm, cot), grad_of(x, sm_ref, cot)) < 1e-5);
  auto lsm = [](const Tensor& v) { return log_softmax(v, -1); };
  auto lsm_ref = [](const Tensor& v) { return sub(v, logsumexp(v, -1, true)); };
  CHECK(max_diff(grad_of(x, lsm, cot), grad_of(x, lsm_ref, cot)) < 1e-5);
  Tensor w = normal({16}, 1, 0.5, gen, DType::F32);
  auto ln = [w](const Tensor& v) { return layer_norm(v, {16}, w); };
  auto ln_ref = [w](const Tensor& v) {
    Tensor c = sub(v, mean(v, {-1}, true));
    return mul(div(c, sqrt(add(var(v, {-1}, 0, true), 1e-5))), w);
  };
  CHECK(max_diff(grad_of(x, ln, cot), grad_of(x, ln_ref, cot)) < 1e-4);
  auto ch = [](const Tensor& v) { return charbonnier_norm(v, 2); };
  auto ch_ref = [](const Tensor& v) { return sqrt(add(sum(square(v), {2}), 1e-6)); };
  Tensor cot2 = normal({64, 40}, 0, 1, gen, DType::F32);
  CHECK(max_diff(grad_of(x, ch, cot2), grad_of(x, ch_ref, cot2)) < 1e-5);
}

TEST_CASE("core.nn: results do not depend on the thread count") {
  Generator gen(31);
  // Width 600 spans three column blocks, so the parameter-gradient sums run in parallel too.
  Tensor x = normal({128, 600}, 0, 1, gen, DType::F32);
  Tensor w = normal({600}, 1, 1, gen, DType::F32), b = normal({600}, 0, 1, gen, DType::F32);
  Tensor table = normal({300, 600}, 0, 1, gen, DType::F32);
  std::vector<int64_t> iv;
  for (int64_t k = 0; k < 512; ++k) iv.push_back((k * 37) % 300);
  Tensor idx = i64(iv, {512});
  std::vector<int64_t> tv;
  for (int64_t k = 0; k < 128; ++k) tv.push_back((k * 5) % 600);
  Tensor ce_t = i64(tv, {128});
  auto run = [&](int threads) {
    int keep = omp_get_max_threads();
    omp_set_num_threads(threads);
    Tensor xg = x.clone().requires_grad_(), wg = w.clone().requires_grad_(),
           bg = b.clone().requires_grad_(), tg = table.clone().requires_grad_();
    Tensor loss = add(sum(mul(layer_norm(xg, {600}, wg, bg), softmax(xg, 0))),
                      sum(square(embedding(tg, idx))));
    loss = add(loss, cross_entropy(xg, ce_t));
    loss.backward();
    omp_set_num_threads(keep);
    std::vector<double> all = vec(xg.grad());
    for (const Tensor& t : {wg.grad(), bg.grad(), tg.grad()}) {
      auto v = vec(t);
      all.insert(all.end(), v.begin(), v.end());
    }
    all.push_back(loss.item());
    return all;
  };
  std::vector<double> one = run(1), two = run(2);
  CHECK(one == two);
}
