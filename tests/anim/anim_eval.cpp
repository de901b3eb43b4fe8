// Animation errors against ground truth: hand-computed distances, the frame-0 exclusion, the
// visible-joint subset, and the rest-pose baseline.
#include <catch2/catch.hpp>

#include <cmath>

#include "anim/anim_eval.h"
#include "anim/camera.h"
#include "anim/kinematics.h"
#include "anim/optimize.h"
#include "core/ops/view.h"
#include "core/pup.h"
#include "fixtures.h"
#include "io/clip_case.h"

using namespace pup;

namespace {

anim::AnimGroundTruth small_gt() {
  anim::AnimGroundTruth gt;
  // T = 3 frames, V = 2 vertices, J = 2 joints; the truth moves along +X by 0.1 per frame.
  std::vector<float> v, j;
  for (int t = 0; t < 3; ++t) {
    for (float x : {0.0f, 0.2f}) v.insert(v.end(), {x + 0.1f * float(t), 0.0f, 0.0f});
    for (float y : {0.0f, 0.3f}) j.insert(j.end(), {0.1f * float(t), y, 0.0f});
  }
  gt.vertices = from_vector<float>(v, {3, 2, 3});
  gt.joints = from_vector<float>(j, {3, 2, 3});
  return gt;
}

}  // namespace

TEST_CASE("anim.eval: distances by hand, frame 0 left out of the means") {
  anim::AnimGroundTruth gt = small_gt();
  anim::Camera cam = anim::named_view("front", 512);
  // The prediction: the truth, plus (0.3, 0.4, 0) on every vertex at frame 1 and a 3D error of
  // 0.5 along +X on joint 1 at frame 2; frame 0 gets a huge error that must not count.
  std::vector<float> v = gt.vertices.to_vector<float>(), j = gt.joints.to_vector<float>();
  for (int i = 0; i < 2; ++i) {
    v[size_t((1 * 2 + i) * 3 + 0)] += 0.3f;
    v[size_t((1 * 2 + i) * 3 + 1)] += 0.4f;
    v[size_t((0 * 2 + i) * 3 + 2)] += 10.0f;
  }
  j[size_t((2 * 2 + 1) * 3 + 0)] += 0.5f;
  anim::AnimErrors e = anim::evaluate_animation(from_vector<float>(v, {3, 2, 3}), from_vector<float>(j, {3, 2, 3}),
                                                gt, cam);
  REQUIRE(e.vertex.size() == 3);
  CHECK(e.vertex[0] == Approx(10.0).epsilon(1e-6));
  CHECK(e.vertex[1] == Approx(0.5).epsilon(1e-6));
  CHECK(e.vertex[2] == Approx(0.0).margin(1e-7));
  CHECK(e.mean_vertex == Approx(0.25).epsilon(1e-6));
  CHECK(e.mpjpe[2] == Approx(0.25).epsilon(1e-6));  // one of two joints off by 0.5
  CHECK(e.mean_mpjpe == Approx(0.125).epsilon(1e-6));
  // 2D: front view at distance 2 with f = 2.7778, S = 512: dx = 0.5 at depth 2 (joint 1 is at z 0)
  // moves u by 256 * f * 0.5 / 2 = 177.8 px (the README's (0.3, 0, 0) -> 362.7 scaled).
  const double f = 1.0 / std::tan(anim::kReferenceFovRad / 2);
  CHECK(e.joint_2d[2] == Approx(256 * f * 0.5 / 2 / 2).epsilon(1e-4));
  CHECK(e.mean_joint_2d == Approx(256 * f * 0.5 / 2 / 4).epsilon(1e-4));
  // Only joint 0 visible: its 2D error is zero everywhere.
  gt.joint_visible = from_vector<float>({1, 0}, {2});
  e = anim::evaluate_animation(from_vector<float>(v, {3, 2, 3}), from_vector<float>(j, {3, 2, 3}), gt, cam);
  CHECK(e.visible_joints == 1);
  CHECK(e.mean_joint_2d_visible == Approx(0.0).margin(1e-6));
  CHECK(e.mean_joint_2d > 10);
}

TEST_CASE("anim.eval: the README's projection example and given joints_2d") {
  anim::AnimGroundTruth gt = small_gt();
  anim::Camera cam = anim::named_view("front", 512);
  // joints_2d given: the prediction's projection is compared against it, not the 3D projection.
  Tensor p = anim::project_points(cam, from_vector<double>({0.3, 0, 0}, {1, 3}, DType::F64));
  CHECK(p.at({0, 0}) == Approx(362.7).margin(0.05));
  CHECK(p.at({0, 1}) == Approx(256.0).margin(1e-6));
  std::vector<float> j2 = anim::project_points(cam, gt.joints).to_vector<float>();
  for (size_t i = 0; i < j2.size(); i += 2) j2[i] += 3.0f;  // 3 px to the right everywhere
  gt.joints_2d = from_vector<float>(j2, {3, 2, 2});
  anim::AnimErrors e = anim::evaluate_animation(gt.vertices, gt.joints, gt, cam);
  CHECK(e.mean_vertex == 0.0);
  CHECK(e.mean_joint_2d == Approx(3.0).epsilon(1e-5));
}

TEST_CASE("anim.eval: rest-pose baseline and shape errors") {
  anim::AnimGroundTruth gt = small_gt();
  anim::Camera cam = anim::named_view("front", 512);
  Tensor rv = from_vector<float>({0, 0, 0, 0.2f, 0, 0}, {2, 3});
  Tensor rj = from_vector<float>({0, 0, 0, 0, 0.3f, 0}, {2, 3});
  anim::AnimErrors b = anim::evaluate_rest_pose(rv, rj, gt, cam);
  CHECK(b.vertex[0] == Approx(0.0).margin(1e-7));
  CHECK(b.vertex[1] == Approx(0.1).epsilon(1e-5));
  CHECK(b.vertex[2] == Approx(0.2).epsilon(1e-5));
  CHECK(b.mean_vertex == Approx(0.15).epsilon(1e-5));
  CHECK(b.mean_mpjpe == Approx(0.15).epsilon(1e-5));
  CHECK_THROWS_WITH(anim::evaluate_animation(zeros({3, 5, 3}), gt.joints, gt, cam),
                    Catch::Contains("predicted vertices"));
}


TEST_CASE("anim.eval: the ground-truth rotations on a clip case's rig reach its rot-only floor") {
  REQUIRE_SHARED_OR_SKIP("clips/Whale_swim_right/gt.json");
  io::ClipCase c = io::read_clip_case(test::shared_dir() + "/clips/Whale_swim_right");
  const int64_t T = c.num_frames, J = c.num_joints;
  anim::RiggedMesh rm;
  rm.vertices = select(c.vertices, 0, 0).contiguous();
  rm.faces = c.faces;
  rm.weights = io::clip_case_dense_weights(c);
  rm.kin = anim::make_kinematics(c.parents, select(c.joint_positions, 0, 0).contiguous());
  // The README's parameterisation: local_quats_delta with the root's world motion as root_trans.
  anim::AnimationResult r;
  r.local_quats = c.local_quats_delta;
  r.root_quats = zeros({T, 4});
  std::vector<float> rq(size_t(T * 4), 0.0f), rt(size_t(T * 3));
  std::vector<float> jp = c.joint_positions.to_vector<float>();
  for (int64_t t = 0; t < T; ++t) {
    rq[size_t(t * 4 + 3)] = 1;
    for (int k = 0; k < 3; ++k)
      rt[size_t(t * 3 + k)] = jp[size_t((t * J + c.root_joint) * 3 + k)] - jp[size_t(c.root_joint * 3 + k)];
  }
  r.root_quats = from_vector<float>(rq, {T, 4});
  r.root_trans = from_vector<float>(rt, {T, 3});
  auto [pv, pj] = anim::pose_result(rm, r);
  anim::AnimGroundTruth gt;
  gt.vertices = c.vertices;
  gt.joints = c.joint_positions;
  gt.joints_2d = c.joints_2d;
  anim::Camera cam = anim::make_camera(c.camera);
  anim::AnimErrors e = anim::evaluate_animation(pv, pj, gt, cam);
  anim::AnimErrors b = anim::evaluate_rest_pose(rm.vertices, select(c.joint_positions, 0, 0), gt, cam);
  CHECK(e.mean_vertex < 1e-4);
  CHECK(e.mean_mpjpe < 1e-4);
  CHECK(e.mean_joint_2d < 0.05);
  CHECK(b.mean_vertex > 0.005);  // the clip does move
  CHECK(b.mean_joint_2d > 1.0);
}
