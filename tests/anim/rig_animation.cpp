// rig/animation.h: the clip convention (local TRS over an axis-aligned rest pose), FK, LBS and the
// small transform helpers the readers and writers rely on.
#include <catch2/catch.hpp>

#include <cmath>

#include "core/error.h"
#include "rig/animation.h"

using namespace pup::rig;

namespace {

Skeleton chain() {
  Skeleton s;
  s.names = {"root", "mid", "tip"};
  s.joints = {{0, 0, 0}, {0, 1, 0}, {0, 2, 0}};
  s.parents = {-1, 0, 1};
  return s;
}

void check_vec(const Vec3& a, const Vec3& b, float tol = 1e-6f) {
  for (int k = 0; k < 3; ++k) CHECK(a[size_t(k)] == Approx(b[size_t(k)]).margin(tol));
}

const float kH = float(std::sqrt(0.5));

}  // namespace

TEST_CASE("anim.clip: compose, decompose and invert transforms") {
  Quat q = quat_normalize({0.1f, -0.7f, 0.3f, 0.6f});
  Mat4 m = compose_trs({1, 2, 3}, q, {2, 0.5f, 3});
  Vec3 t, s;
  Quat r;
  decompose_trs(m, &t, &r, &s);
  check_vec(t, {1, 2, 3});
  check_vec(s, {2, 0.5f, 3}, 1e-5f);
  double d = 0;
  for (int k = 0; k < 4; ++k) d += double(r[size_t(k)]) * q[size_t(k)];
  CHECK(std::fabs(d) == Approx(1).margin(1e-6));
  Mat4 id = mat4_mul(m, mat4_inverse(m));
  for (int i = 0; i < 16; ++i) CHECK(id[size_t(i)] == Approx(i % 5 == 0 ? 1 : 0).margin(1e-5));
  // 90 degrees about z takes x to y.
  check_vec(transform_direction(compose_trs({0, 0, 0}, {0, 0, kH, kH}, {1, 1, 1}), {1, 0, 0}), {0, 1, 0});
  CHECK_THROWS_WITH(mat4_inverse(compose_trs({0, 0, 0}, {0, 0, 0, 1}, {1, 0, 1})), Catch::Contains("singular"));
}

TEST_CASE("anim.clip: slerp takes the short way and hits the midpoint") {
  Quat a{0, 0, 0, 1}, b{0, 0, kH, kH};  // 0 and 90 degrees about z
  Quat m = quat_slerp(a, b, 0.5f);
  CHECK(m[2] == Approx(std::sin(M_PI / 8)));
  CHECK(m[3] == Approx(std::cos(M_PI / 8)));
  Quat nb{-b[0], -b[1], -b[2], -b[3]};  // the same rotation with the other sign
  Quat m2 = quat_slerp(a, nb, 0.5f);
  CHECK(std::fabs(m2[2]) == Approx(std::sin(M_PI / 8)));
  CHECK(std::fabs(m2[3]) == Approx(std::cos(M_PI / 8)));
  Quat ab = quat_mul(b, b);  // 180 degrees about z
  CHECK(std::fabs(ab[2]) == Approx(1));
}

TEST_CASE("anim.clip: FK and LBS of a chain bent at the middle joint") {
  Skeleton s = chain();
  AnimationClip c = rest_clip(s, {0, 1}, "bend");
  REQUIRE_NOTHROW(validate(c, s, "test"));
  check_vec(c.translation(0, 2), {0, 1, 0});  // rest local translation = joint - parent
  c.rotation(1, 1) = {0, 0, kH, kH};          // mid turns 90 degrees about z
  c.translation(1, 0) = {5, 0, 0};            // root motion
  auto w = joint_world_transforms(s, c, 1);
  check_vec({w[2][12], w[2][13], w[2][14]}, {5 - 1, 1, 0});  // tip swings to the -x side
  check_vec(root_offset(c, s, 1), {5, 0, 0});
  SkinWeights sw;
  sw.num_vertices = 2;
  sw.num_joints = 3;
  sw.w = {0, 0, 1, 0, 0.5f, 0.5f};
  std::vector<Vec3> rest = {{0, 3, 0}, {0, 2, 0}};
  auto posed = skin_vertices(rest, sw, skinning_matrices(s, c, 1));
  check_vec(posed[0], {5 - 2, 1, 0});  // 2 above the mid joint -> 2 to its -x side
  check_vec(posed[1], {5 - 1, 1, 0});  // on the tip: both joints carry it to the same place
  // Frame 0 is the rest pose: LBS leaves the mesh alone.
  auto still = skin_vertices(rest, sw, skinning_matrices(s, c, 0));
  check_vec(still[0], rest[0]);
}

TEST_CASE("anim.clip: validate names what is wrong") {
  Skeleton s = chain();
  AnimationClip c = rest_clip(s, {0, 0.5f, 0.25f}, "x");
  CHECK_THROWS_WITH(validate(c, s, "here"), Catch::Contains("[here] clip 'x' time 2: got 0.25"));
  c = rest_clip(s, {0, 1}, "x");
  c.rotation(1, 2) = {0, 0, 0, 2};
  CHECK_THROWS_WITH(validate(c, s, "here"), Catch::Contains("rotation 5 length: got 2"));
  c = rest_clip(s, {0, 1}, "x");
  c.interpolation = "CUBICSPLINE";
  CHECK_THROWS_WITH(validate(c, s, "here"), Catch::Contains("expected LINEAR or STEP"));
  c = rest_clip(s, {0, 1}, "x");
  c.scales.pop_back();
  CHECK_THROWS_WITH(validate(c, s, "here"), Catch::Contains("sizes"));
}
