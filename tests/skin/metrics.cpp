// Skeleton and skinning metrics against the reference evaluation code's numbers
// (fixtures/metrics), plus hand-computed cases and the deformation error's properties.
#include <catch2/catch.hpp>

#include <cmath>
#include <string>

#include "fixtures.h"
#include "io/safetensors.h"
#include "rig/metrics.h"
#include "rig/skeleton_merge.h"

using namespace pup;
using rig::Bone;
using rig::Vec3d;

namespace {

const char* kFixture = "fixtures/metrics";

io::SafetensorsFile load(const std::string& file) {
  return io::read_safetensors(test::shared_dir() + "/" + kFixture + "/" + file);
}

const Tensor& get(const io::SafetensorsFile& f, const std::string& name) {
  auto it = f.tensors.find(name);
  INFO("tensor " << name);
  REQUIRE(it != f.tensors.end());
  return it->second;
}

std::vector<rig::Vec3> points(const Tensor& t) {
  auto v = t.to_vector<double>();
  std::vector<rig::Vec3> p(size_t(t.size(0)));
  for (size_t i = 0; i < p.size(); ++i) p[i] = {float(v[3 * i]), float(v[3 * i + 1]), float(v[3 * i + 2])};
  return p;
}

std::vector<Bone> bones(const Tensor& t) {
  auto v = t.to_vector<int64_t>();
  std::vector<Bone> b(v.size() / 2);
  for (size_t i = 0; i < b.size(); ++i) b[i] = {int32_t(v[2 * i]), int32_t(v[2 * i + 1])};
  return b;
}

std::vector<Vec3d> to_d(const std::vector<rig::Vec3>& p) {
  std::vector<Vec3d> r;
  for (const auto& x : p) r.push_back({x[0], x[1], x[2]});
  return r;
}

rig::SkinWeights weights(const Tensor& t) {
  rig::SkinWeights w;
  w.num_vertices = t.size(0);
  w.num_joints = int32_t(t.size(1));
  w.w = t.to_vector<float>();
  return w;
}

double max_diff(const std::vector<Vec3d>& a, const std::vector<double>& flat) {
  REQUIRE(a.size() * 3 == flat.size());
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i)
    for (size_t c = 0; c < 3; ++c) m = std::max(m, std::abs(a[i][c] - flat[3 * i + c]));
  return m;
}

void check_graph(const rig::JointGraph& g, const io::SafetensorsFile& exp, const std::string& prefix, bool root) {
  INFO(prefix);
  CHECK(max_diff(to_d(g.joints), get(exp, prefix + "_joints_merged").to_vector<double>()) <= 1e-6);
  CHECK(g.bones == bones(get(exp, prefix + "_bones_merged")));
  if (root) CHECK(g.root == int32_t(get(exp, prefix + "_root_merged").item()));
}

}  // namespace

TEST_CASE("skeleton.metrics: merged skeletons, bone samples and CD-J2J/J2B/B2B match the reference") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  auto in = load("inputs.safetensors"), exp = load("expected.safetensors");
  for (int k = 0; k < 3; ++k) {
    const std::string p = "pair" + std::to_string(k);
    INFO(p);
    rig::JointGraph pred{points(get(in, p + "_pred_joints")), bones(get(in, p + "_pred_bones")), -1};
    rig::JointGraph gt{points(get(in, p + "_gt_joints")), bones(get(in, p + "_gt_bones")),
                       int32_t(get(in, p + "_gt_root").item())};

    rig::SkeletonMetrics raw = rig::skeleton_metrics_raw(to_d(pred.joints), pred.bones, to_d(gt.joints), gt.bones);
    CHECK(std::abs(raw.cd_j2j - get(exp, p + "_raw_cd_j2j").item()) <= 1e-6);
    CHECK(std::abs(raw.cd_j2b - get(exp, p + "_raw_cd_j2b").item()) <= 1e-6);
    CHECK(std::abs(raw.cd_b2b - get(exp, p + "_raw_cd_b2b").item()) <= 1e-6);

    rig::SkeletonEval e = rig::evaluate_skeleton(pred, gt);
    check_graph(e.pred, exp, p + "_pred", false);
    check_graph(e.gt, exp, p + "_gt", true);
    CHECK(max_diff(rig::sample_bones(to_d(e.pred.joints), e.pred.bones),
                   get(exp, p + "_pred_bone_samples").to_vector<double>()) <= 1e-6);
    CHECK(max_diff(rig::sample_bones(to_d(e.gt.joints), e.gt.bones),
                   get(exp, p + "_gt_bone_samples").to_vector<double>()) <= 1e-6);
    REQUIRE(e.metrics.valid);
    CHECK(std::abs(e.metrics.cd_j2j - get(exp, p + "_cd_j2j").item()) <= 1e-6);
    CHECK(std::abs(e.metrics.cd_j2b - get(exp, p + "_cd_j2b").item()) <= 1e-6);
    CHECK(std::abs(e.metrics.cd_b2b - get(exp, p + "_cd_b2b").item()) <= 1e-6);
  }
}

TEST_CASE("skin.metrics: evaluate() precision, recall, L1 and filtered weights match the reference") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  auto in = load("inputs.safetensors"), exp = load("expected.safetensors");
  const std::pair<const char*, float> modes[] = {{"xl", 0.15f}, {"modelres", 0.35f}};
  for (const auto& [mode, thr] : modes) {
    auto per = get(exp, std::string("skin_") + mode + "_precision_recall_l1").to_vector<double>();
    auto mean = get(exp, std::string("skin_") + mode + "_mean").to_vector<double>();
    double sum[3] = {0, 0, 0};
    for (int k = 0; k < 2; ++k) {
      const std::string s = "skin_sample" + std::to_string(k);
      INFO(mode << " " << s);
      auto mask_i = get(in, s + "_valid_mask").to_vector<int64_t>();
      std::vector<char> mask(mask_i.begin(), mask_i.end());
      rig::SkinWeights pred = rig::select_joints(weights(get(in, s + "_pred_70")), mask);
      rig::SkinWeights gt = rig::select_joints(weights(get(in, s + "_gt_70")), mask);
      rig::SkinWeights filtered;
      rig::SkinMetrics m = rig::skin_metrics_reference(pred, gt, thr, &filtered);
      CHECK(std::abs(m.precision - per[size_t(3 * k)]) <= 1e-6);
      CHECK(std::abs(m.recall - per[size_t(3 * k + 1)]) <= 1e-6);
      CHECK(std::abs(m.l1 - per[size_t(3 * k + 2)]) <= 1e-6);
      const Tensor& want = get(exp, std::string("skin_") + mode + "_sample" + std::to_string(k) + "_pred_filtered");
      REQUIRE(filtered.num_vertices == want.size(0));
      REQUIRE(filtered.num_joints == want.size(1));
      auto wv = want.to_vector<float>();
      double d = 0;
      for (size_t i = 0; i < wv.size(); ++i) d = std::max(d, double(std::abs(filtered.w[i] - wv[i])));
      CHECK(d <= 1e-6);
      sum[0] += m.precision;
      sum[1] += m.recall;
      sum[2] += m.l1;
    }
    for (int c = 0; c < 3; ++c) CHECK(std::abs(sum[c] / 2 - mean[size_t(c)]) <= 1e-6);
  }
}

TEST_CASE("skeleton.metrics: bone sampling rounds half to even and Chamfer distances by hand") {
  // |c - p| = 0.0125 -> 2.5 steps -> n = 2 (np.round), points at 0, 0.00625, 0.0125.
  std::vector<Vec3d> j{{0, 0, 0}, {0.0125, 0, 0}, {0.0125, 0.0175, 0}};
  auto s = rig::sample_bones(j, {{0, 1}});
  REQUIRE(s.size() == 3);
  CHECK(s[1][0] == Approx(0.00625).margin(1e-15));
  // 0.0175 / 0.005 = 3.5 -> n = 4.
  CHECK(rig::sample_bones(j, {{1, 2}}).size() == 5);
  // A zero-length bone gives its parent point once.
  CHECK(rig::sample_bones({{1, 2, 3}, {1, 2, 3}}, {{0, 1}}).size() == 1);

  std::vector<Vec3d> a{{0, 0, 0}, {1, 0, 0}}, b{{0, 1, 0}};
  // a -> b: (1 + sqrt 2) / 2; b -> a: 1.
  CHECK(rig::oneway_chamfer(a, b) == Approx((1 + std::sqrt(2.0)) / 2));
  CHECK(rig::chamfer_distance(a, b) == Approx(((1 + std::sqrt(2.0)) / 2 + 1) / 2));
  CHECK(std::isnan(rig::oneway_chamfer(a, {})));

  // Identical skeletons score 0; shifting one by 0.1 gives 0.1 on every metric.
  std::vector<Vec3d> q{{0, 0, 0}, {0, 0.3, 0}, {0.2, 0.3, 0}}, r = q;
  for (auto& x : r) x[2] += 0.1;
  std::vector<Bone> bb{{0, 1}, {1, 2}};
  auto m0 = rig::skeleton_metrics_raw(q, bb, q, bb);
  CHECK(m0.valid);
  CHECK(m0.cd_j2j == 0);
  CHECK(m0.cd_b2b == 0);
  auto m1 = rig::skeleton_metrics_raw(q, bb, r, bb);
  CHECK(m1.cd_j2j == Approx(0.1));
  CHECK(m1.cd_j2b == Approx(0.1));
  CHECK(m1.cd_b2b == Approx(0.1));
  CHECK_FALSE(rig::skeleton_metrics_raw(q, {}, r, bb).valid);
}

TEST_CASE("skeleton.metrics: merge keeps the root's group, drops self-loops and bridges components") {
  // Joints 1 and 2 coincide; the root 2 represents the group; joint 4 is far away and unconnected.
  rig::JointGraph g;
  g.joints = {{0, 0, 0}, {0, 1, 0}, {0, 1.001f, 0}, {1, 1, 0}, {5, 5, 5}, {5, 6, 5}};
  g.bones = {{0, 1}, {1, 2}, {2, 3}, {0, 2}, {4, 5}};
  g.root = 2;
  rig::JointGraph m = rig::merge_duplicate_joints_and_fix_bones(g);
  // Joint 1 is gone (merged into 2): 0,2,3,4,5 -> 0..4; bones (0,2)->(0,1) once, (2,3)->(1,2).
  REQUIRE(m.joints.size() == 5);
  CHECK(m.root == 1);
  REQUIRE(m.bones.size() == 4);
  CHECK(m.bones[0] == Bone{0, 1});
  CHECK(m.bones[1] == Bone{1, 2});
  CHECK(m.bones[2] == Bone{3, 4});
  // The far component is bridged from its closest joint pair: (1,1,0) [2] and (5,5,5) [3].
  CHECK(m.bones[3] == Bone{2, 3});
  // The tolerance is a strict float64 bound: 0.0024 merges, 0.0026 does not.
  rig::JointGraph t{{{0, 0, 0}, {0.0024f, 0, 0}, {0.5f, 0, 0}}, {{0, 1}, {1, 2}}, -1};
  CHECK(rig::merge_duplicate_joints_and_fix_bones(t).joints.size() == 2);
  t.joints[1] = {0.0026f, 0, 0};
  CHECK(rig::merge_duplicate_joints_and_fix_bones(t).joints.size() == 3);
  // 0.00252 apart at x = 0.4: float16 rounding (the decoder's merge) would bring them to 0.00244
  // and merge them; the evaluation's float64 distance keeps both.
  rig::JointGraph h{{{0.4001f, 0, 0}, {0.40262f, 0, 0}, {0.6f, 0, 0}}, {{0, 1}, {1, 2}}, -1};
  CHECK(rig::merge_duplicate_joints_and_fix_bones(h).joints.size() == 3);
}

TEST_CASE("skeleton.metrics: joint graph of a skeleton with helper joints masked out") {
  rig::Skeleton s;
  s.names = {"root", "helper", "a", "b", "c"};
  s.joints = {{0, 0, 0}, {0, 1, 0}, {0, 2, 0}, {0, 3, 0}, {1, 0, 0}};
  s.parents = {-1, 0, 1, 2, 0};
  auto full = rig::joint_graph(s);
  CHECK(full.root == 0);
  CHECK(full.bones.size() == 4);
  // Drop the helper: a hangs from root directly.
  auto g = rig::joint_graph(s, {1, 0, 1, 1, 1});
  REQUIRE(g.joints.size() == 4);
  CHECK(g.root == 0);
  REQUIRE(g.bones.size() == 3);
  CHECK(g.bones[0] == Bone{0, 1});
  CHECK(g.bones[1] == Bone{1, 2});
  CHECK(g.bones[2] == Bone{0, 3});
  // The metric frame puts the longest side at 1 around the bbox centre, GT clipped.
  rig::Affine f = rig::joint_metric_frame({{0, 0, 0}, {4, 2, 0}});
  auto mapped = rig::map_joint_graph(g, f, true);
  CHECK(mapped.joints[2][0] == Approx(-0.5));   // (0 - 2) / 4
  CHECK(mapped.joints[2][1] == Approx(0.5));    // (3 - 1) / 4 = 0.5 exactly
  CHECK(mapped.joints[3][0] == Approx(-0.25));  // (1 - 2) / 4
}

TEST_CASE("skin.metrics: paper precision, recall and L1 by hand") {
  rig::SkinWeights gt, pred;
  gt.num_vertices = pred.num_vertices = 3;
  gt.num_joints = pred.num_joints = 3;
  gt.w = {1, 0, 0, /**/ 0.5f, 0.5f, 0, /**/ 0, 0, 0};
  // Row 0 exact; row 1 puts 0.5 on joint 2 instead of 1 (scaled by 2: renormalised); row 2 has no
  // GT weight and is ignored whatever its prediction.
  pred.w = {2, 0, 0, /**/ 1, 0, 1, /**/ 0, 1, 0};
  rig::SkinMetrics m = rig::skin_metrics(pred, gt);
  CHECK(m.rows == 2);
  // pred entries > 1e-4: (0,0), (1,0), (1,2); GT: (0,0), (1,0), (1,1); common 2.
  CHECK(m.precision == Approx(2.0 / 3));
  CHECK(m.recall == Approx(2.0 / 3));
  CHECK(m.l1 == Approx((0 + 1.0) / 2));
  // Restricting to joints 0 and 1 drops the wrong entry: row 1 becomes (1, 0) vs (0.5, 0.5).
  rig::SkinMetrics r = rig::skin_metrics(pred, gt, {1, 1, 0});
  CHECK(r.precision == Approx(1.0));
  CHECK(r.recall == Approx(2.0 / 3));
  CHECK(r.l1 == Approx(0.5));
  // An unweighted prediction row is a miss: recall drops, precision unaffected.
  pred.w[0] = 0;
  rig::SkinMetrics z = rig::skin_metrics(pred, gt);
  CHECK(z.recall == Approx(1.0 / 3));
  CHECK(z.l1 == Approx((1 + 1.0) / 2));
  CHECK(rig::joints_with_weight(gt) == std::vector<char>{1, 1, 0});
}

TEST_CASE("skin.metrics: deformation error is 0 for equal weights, grows with the difference, is seeded") {
  // A bar along y with joints at 0, 1, 2; GT splits it in two halves.
  rig::Skeleton s;
  s.names = {"j0", "j1", "j2"};
  s.joints = {{0, 0, 0}, {0, 1, 0}, {0, 2, 0}};
  s.parents = {-1, 0, 1};
  std::vector<rig::Vec3> rest;
  for (int i = 0; i <= 20; ++i) rest.push_back({0.1f, 0.1f * float(i), 0});
  rig::SkinWeights gt, near, far;
  for (auto* w : {&gt, &near, &far}) {
    w->num_vertices = int64_t(rest.size());
    w->num_joints = 3;
    w->w.assign(rest.size() * 3, 0);
  }
  for (size_t v = 0; v < rest.size(); ++v) {
    gt.at(int64_t(v), v < 10 ? 0 : 1) = 1;
    near.at(int64_t(v), 0) = v < 10 ? 0.9f : 0.1f;
    near.at(int64_t(v), 1) = v < 10 ? 0.1f : 0.9f;
    far.at(int64_t(v), v < 10 ? 1 : 0) = 1;
  }
  CHECK(rig::deformation_error(rest, s, gt, gt) == 0);
  double e_near = rig::deformation_error(rest, s, gt, near), e_far = rig::deformation_error(rest, s, gt, far);
  CHECK(e_near > 0);
  CHECK(e_far > 2 * e_near);
  CHECK(rig::deformation_error(rest, s, gt, near) == e_near);
  rig::DeformationOptions o;
  o.seed = 7;
  CHECK(rig::deformation_error(rest, s, gt, near, {}, o) != e_near);
  // Bounded: the error of swapped halves cannot exceed the bar's length / diagonal (< 1).
  CHECK(e_far < 1.0);
}
