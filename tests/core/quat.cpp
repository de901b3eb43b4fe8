#include <catch2/catch.hpp>

#include <array>
#include <cmath>

#include "core/ops/quat.h"
#include "core/pup.h"
#include "fixtures.h"
#include "gradcheck.h"
#include "io/safetensors.h"
#include "test_util.h"

using namespace pup;
using pup::test::max_abs_diff;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {


// Largest distance between corresponding rotations, blind to the q / -q double cover of each row.
double quat_dist(const Tensor& a, const Tensor& b) {
  REQUIRE(a.shape() == b.shape());
  auto x = a.to_vector<double>(), y = b.to_vector<double>();
  double worst = 0;
  for (size_t r = 0; r < x.size(); r += 4) {
    double same = 0, flip = 0;
    for (size_t i = r; i < r + 4; ++i) {
      same = std::max(same, std::abs(x[i] - y[i]));
      flip = std::max(flip, std::abs(x[i] + y[i]));
    }
    worst = std::max(worst, std::min(same, flip));
  }
  return worst;
}

Tensor q64(std::vector<double> xyzw) {
  size_t n = xyzw.size() / 4;
  return from_vector<double>(xyzw, {int64_t(n), 4});
}

// Unit quaternion of a rotation by `angle` about a (normalised) axis.
Tensor axis_angle(double ax, double ay, double az, double angle) {
  double n = std::sqrt(ax * ax + ay * ay + az * az), s = std::sin(angle / 2) / n;
  return q64({ax * s, ay * s, az * s, std::cos(angle / 2)});
}

Tensor random_unit(int64_t n, uint64_t seed) {
  NoGrad ng;
  return quat_normalize(rand64({n, 4}, seed, -1, 1, false));
}

}  // namespace

TEST_CASE("core.quat: layout converters and the Hamilton product") {
  Tensor wxyz = from_vector<double>({0.5, 1, 2, 3}, {1, 4});
  CHECK(quat_from_wxyz(wxyz).to_vector<double>() == std::vector<double>{1, 2, 3, 0.5});
  CHECK(quat_to_wxyz(quat_from_wxyz(wxyz)).to_vector<double>() == wxyz.to_vector<double>());
  CHECK(quat_identity({2}, DType::F64).to_vector<double>() == std::vector<double>{0, 0, 0, 1, 0, 0, 0, 1});

  Tensor i = q64({1, 0, 0, 0}), j = q64({0, 1, 0, 0}), k = q64({0, 0, 1, 0});
  CHECK(quat_mul(i, j).to_vector<double>() == k.to_vector<double>());
  CHECK(quat_mul(j, i).to_vector<double>() == neg(k).to_vector<double>());
  CHECK(quat_mul(j, k).to_vector<double>() == i.to_vector<double>());
  CHECK(quat_mul(i, i).to_vector<double>() == std::vector<double>{0, 0, 0, -1});
  // General product against the expanded formula (w1w2 - v1.v2, w1 v2 + w2 v1 + v1 x v2).
  Tensor a = q64({1, 2, 3, 4}), b = q64({-2, 0.5, 1, 3});
  CHECK(quat_mul(a, b).to_vector<double>() == std::vector<double>{
                                                   4 * -2 + 3 * 1 + (2 * 1 - 3 * 0.5),
                                                   4 * 0.5 + 3 * 2 + (3 * -2 - 1 * 1),
                                                   4 * 1 + 3 * 3 + (1 * 0.5 - 2 * -2),
                                                   4 * 3 - (1 * -2 + 2 * 0.5 + 3 * 1)});
  CHECK(quat_conjugate(a).to_vector<double>() == std::vector<double>{-1, -2, -3, 4});
  CHECK(max_abs_diff(quat_mul(a, quat_inverse(a)), q64({0, 0, 0, 1})) < 1e-15);
  // Leading axes broadcast: [2,1,4] x [3,4] -> [2,3,4], each entry the single product.
  Tensor left = from_vector<double>({1, 2, 3, 4, -2, 0.5, 1, 3}, {2, 1, 4});
  Tensor right = from_vector<double>({1, 0, 0, 0, 0, 1, 0, 0, -2, 0.5, 1, 3}, {3, 4});
  Tensor many = quat_mul(left, right);
  REQUIRE(many.shape() == Shape{2, 3, 4});
  CHECK(max_abs_diff(select(select(many, 0, 0), 0, 2), reshape(quat_mul(a, b), {4})) == 0);
  CHECK(max_abs_diff(select(select(many, 0, 1), 0, 1), reshape(quat_mul(b, j), {4})) == 0);
}

TEST_CASE("core.quat: rotations, matrices and their round trips") {
  // 90 degrees about z takes x to y.
  Tensor qz = axis_angle(0, 0, 1, M_PI / 2);
  Tensor ex = from_vector<double>({1, 0, 0}, {1, 3});
  CHECK(max_abs_diff(quat_rotate(qz, ex), from_vector<double>({0, 1, 0}, {1, 3})) < 1e-15);
  CHECK(max_abs_diff(quat_to_matrix(qz), from_vector<double>({0, -1, 0, 1, 0, 0, 0, 0, 1}, {1, 3, 3})) < 1e-15);
  // to_matrix normalises; a zero quaternion gives the identity.
  CHECK(max_abs_diff(quat_to_matrix(mul(qz, 3.0)), quat_to_matrix(qz)) < 1e-15);
  CHECK(max_abs_diff(quat_to_matrix(q64({0, 0, 0, 0})), reshape(from_vector<double>({1, 0, 0, 0, 1, 0, 0, 0, 1}, {3, 3}), {1, 3, 3})) == 0);

  Tensor q = random_unit(64, 3);
  Tensor v = rand64({64, 3}, 4, -2, 2, false);
  Tensor R = quat_to_matrix(q);
  CHECK(max_abs_diff(squeeze(matmul(R, unsqueeze(v, -1)), -1), quat_rotate(q, v)) < 1e-14);
  CHECK(max_abs_diff(quat_rotate(quat_inverse(q), quat_rotate(q, v)), v) < 1e-14);
  // Composition: rotating by a b is rotating by b, then by a.
  Tensor p = random_unit(64, 5);
  CHECK(max_abs_diff(quat_rotate(quat_mul(p, q), v), quat_rotate(p, quat_rotate(q, v))) < 1e-14);

  // from_matrix recovers q up to sign, including near 180 degrees about each axis, where only
  // the diagonal branches are accurate.
  CHECK(quat_dist(quat_from_matrix(R), q) < 1e-14);
  std::vector<double> hard;
  for (auto axis : std::vector<std::array<double, 3>>{{1, 0.01, 0.02}, {0.02, 1, -0.01}, {0.01, -0.03, 1}, {1, 1, 1}})
    for (double angle : {M_PI, M_PI - 1e-7, 0.0, 1e-8}) {
      auto qa = axis_angle(axis[0], axis[1], axis[2], angle).to_vector<double>();
      hard.insert(hard.end(), qa.begin(), qa.end());
    }
  Tensor qh = from_vector<double>(hard, {int64_t(hard.size() / 4), 4});
  Tensor back = quat_from_matrix(quat_to_matrix(qh));
  for (int64_t r = 0; r < qh.size(0); ++r) {
    INFO("row " << r);
    CHECK(quat_dist(select(back, 0, r), select(qh, 0, r)) < 1e-12);
    CHECK(select(back, 0, r).at({3}) >= 0);
  }

  // log / exp: half-angle vectors, exp(log q) = q for w >= 0, and log is blind to the sign of q.
  Tensor lq = quat_log(qz);
  CHECK(max_abs_diff(lq, from_vector<double>({0, 0, M_PI / 4}, {1, 3})) < 1e-15);
  CHECK(max_abs_diff(quat_log(neg(q)), quat_log(q)) < 1e-15);
  CHECK(max_abs_diff(quat_log(mul(q, 2.5)), quat_log(q)) < 1e-14);
  CHECK(quat_dist(quat_exp(quat_log(q)), q) < 1e-14);
  Tensor small = from_vector<double>({1e-9, -2e-9, 3e-9, 1}, {1, 4});
  CHECK(max_abs_diff(quat_log(small), from_vector<double>({1e-9, -2e-9, 3e-9}, {1, 3})) < 1e-20);
  CHECK(max_abs_diff(quat_exp(from_vector<double>({0, 0, 0}, {1, 3})), q64({0, 0, 0, 1})) == 0);

  // Angle and slerp.
  Tensor id = quat_identity({1}, DType::F64);
  CHECK(quat_angle(id, qz).item() == Approx(M_PI / 2).epsilon(1e-12));
  CHECK(quat_angle(qz, neg(qz)).item() == Approx(2 * std::acos(1 - 1e-6)));  // clamped, not 0
  CHECK(max_abs_diff(quat_slerp(id, qz, 0.5), axis_angle(0, 0, 1, M_PI / 4)) < 1e-15);
  CHECK(max_abs_diff(quat_slerp(id, neg(qz), 0.25), axis_angle(0, 0, 1, M_PI / 8)) < 1e-15);
  CHECK(max_abs_diff(quat_slerp(q, p, 0.0), q) < 1e-14);
  Tensor near = quat_normalize(add(q, 1e-5));
  Tensor mid = quat_slerp(q, near, 0.3);
  CHECK(max_abs_diff(norm(mid, 2, {-1}), ones({64}, DType::F64)) < 1e-14);
  CHECK(quat_dist(mid, quat_normalize(add(q, 0.3e-5))) < 1e-9);
  // Per-row t broadcasts over the leading axes.
  Tensor ts = from_vector<double>({0.0, 1.0}, {2});
  Tensor two = quat_slerp(id, expand(qz, {2, 4}), ts);
  CHECK(max_abs_diff(select(two, 0, 0), reshape(id, {4})) < 1e-15);
  CHECK(max_abs_diff(select(two, 0, 1), reshape(qz, {4})) < 1e-15);
}

TEST_CASE("core.quat: reference values of the animation fixture") {
  REQUIRE_SHARED_OR_SKIP("fixtures/animation_small");
  auto f = io::read_safetensors(test::shared_dir() + "/fixtures/animation_small/expected.safetensors");
  auto T = [&](const char* n) { return f.tensors.at(n); };
  const double tol = 2e-6;  // f32 data
  Tensor in = quat_from_wxyz(T("qtest_in"));
  CHECK(max_abs_diff(quat_log(in), T("qtest_log")) < tol);
  CHECK(max_abs_diff(quat_to_wxyz(quat_normalize(in)), T("qtest_normalize")) < tol);
  CHECK(max_abs_diff(quat_to_wxyz(quat_inverse(in)), T("qtest_inverse")) < tol);
  CHECK(max_abs_diff(quat_to_matrix(in), T("qtest_rotmat")) < tol);
  Tensor a = quat_from_wxyz(T("qtest_a")), b = quat_from_wxyz(T("qtest_b"));
  CHECK(max_abs_diff(quat_to_wxyz(quat_mul(a, b)), T("qtest_mul")) < 4 * tol);
  CHECK(max_abs_diff(quat_rotate(quat_normalize(a), T("qtest_v")), T("qtest_rotate")) < 4 * tol);
  CHECK(max_abs_diff(quat_angle(quat_normalize(a), quat_normalize(b)), T("qtest_geodesic")) < 4 * tol);
  // The smoothness terms' building blocks over the normalised joint quaternions [T, J, 4].
  Tensor q = quat_from_wxyz(T("quats_normed"));
  Tensor prev = slice(q, 0, 0, -1), next = slice(q, 0, 1, q.size(0));
  CHECK(max_abs_diff(quat_angle(next, prev), T("geodesic_theta")) < 1e-5);
  CHECK(max_abs_diff(quat_log(quat_mul(quat_inverse(prev), next)), T("omega")) < 1e-5);
}

TEST_CASE("core.quat: gradient checks of every op") {
  SECTION("converters, product, conjugate, inverse, normalize (broadcast and strided)") {
    Tensor a = rand64({4, 3}, 71), b = rand64({2, 3, 4}, 72), c = rand64({3, 4}, 73);
    auto tr = [](const Tensor& x) { return transpose(x, 0, 1); };  // [4,3] -> strided [3,4]
    CHECK_GRAD([&](const V& x) { return quat_from_wxyz(tr(x[0])); }, {a});
    CHECK_GRAD([&](const V& x) { return quat_to_wxyz(tr(x[0])); }, {a});
    CHECK_GRAD([&](const V& x) { return quat_mul(x[1], tr(x[0])); }, {a, b});
    CHECK_GRAD([&](const V& x) { return quat_mul(tr(x[0]), x[1]); }, {a, c});
    CHECK_GRAD([&](const V& x) { return quat_conjugate(tr(x[0])); }, {a});
    CHECK_GRAD([&](const V& x) { return quat_inverse(x[0]); }, {b});
    CHECK_GRAD([&](const V& x) { return quat_normalize(tr(x[0])); }, {a});
  }
  SECTION("rotate and matrices") {
    Tensor q = rand64({3, 4}, 74), v = rand64({2, 3, 3}, 75);
    CHECK_GRAD([&](const V& x) { return quat_rotate(x[0], x[1]); }, {q, v});
    CHECK_GRAD([&](const V& x) { return quat_rotate(quat_normalize(x[0]), transpose(x[1], 1, 2)); },
               {rand64({2, 4}, 81), rand64({3, 3, 2}, 76)});
    CHECK_GRAD([&](const V& x) { return quat_to_matrix(x[0]); }, {q});
    // One matrix well inside each branch of from_matrix (trace, m00, m11, m22 largest), then
    // perturbed so it is not exactly orthogonal.
    std::vector<double> ms;
    for (auto axis : std::vector<std::array<double, 3>>{{0.3, -0.2, 0.5}, {1, 0.2, -0.1}, {0.1, 1, 0.3}, {-0.2, 0.1, 1}}) {
      double angle = axis[0] == 0.3 ? 1.0 : 2.8;
      auto m = quat_to_matrix(axis_angle(axis[0], axis[1], axis[2], angle)).to_vector<double>();
      ms.insert(ms.end(), m.begin(), m.end());
    }
    Tensor M = from_vector<double>(ms, {4, 3, 3});
    {
      NoGrad ng;
      M = add(M, mul(rand64({4, 3, 3}, 77, -1, 1, false), 0.02)).detach();
    }
    M.requires_grad_();
    CHECK_GRAD([&](const V& x) { return quat_from_matrix(x[0]); }, {M});
  }
  SECTION("log, exp, angle, slerp") {
    // w of both signs, away from 0, plus rows in the small-angle series (tiny vector parts).
    Tensor q = from_vector<double>({0.3, -0.2, 0.5, 0.7, 0.4, 0.6, -0.1, -0.5, 1e-4, -2e-4, 5e-5, 0.9,
                                    -3e-4, 1e-4, 2e-4, -1.2, 0.9, 0.1, 0.2, 0.05},
                                   {5, 4});
    q.requires_grad_();
    CHECK_GRAD([&](const V& x) { return quat_log(x[0]); }, {q});
    Tensor r = from_vector<double>({0.3, -0.5, 0.2, 1.0, 0.4, -0.3, 2e-5, -1e-5, 3e-5, 0, 0.9, 0.1}, {4, 3});
    r.requires_grad_();
    CHECK_GRAD([&](const V& x) { return quat_exp(x[0]); }, {r});
    Tensor a = rand64({5, 4}, 78), b = rand64({5, 4}, 79), t = rand64({5}, 80, 0.1, 0.9);
    CHECK_GRAD([&](const V& x) { return quat_angle(quat_normalize(x[0]), quat_normalize(x[1])); }, {a, b});
    CHECK_GRAD([&](const V& x) { return quat_slerp(quat_normalize(x[0]), quat_normalize(x[1]), x[2]); },
               {a, b, t});
  }
}

TEST_CASE("core.quat: errors name the op and the shape") {
  auto msg = [](auto f) {
    try {
      f();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK_THAT(msg([] { quat_mul(zeros({2, 4}), zeros({2, 3})); }),
             Catch::Contains("[quat_mul] operand 1 shape: got [2, 3], expected [..., 4]"));
  CHECK_THAT(msg([] { quat_rotate(zeros({2, 4}), zeros({3, 3})); }), Catch::Contains("[quat_rotate]"));
  CHECK_THAT(msg([] { quat_from_matrix(zeros({2, 4, 4})); }),
             Catch::Contains("expected [..., 3, 3]"));
  CHECK_THAT(msg([] { quat_log(zeros({4}, DType::I64)); }), Catch::Contains("dtype: got i64"));
  CHECK_THAT(msg([] { quat_mul(zeros({4}), zeros({4}, DType::F64)); }), Catch::Contains("dtype mismatch"));
}
