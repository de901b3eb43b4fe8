// The animation optimiser end to end on a synthetic rig (a two-bone tube bent by a known motion,
// its masks and tracks rendered by our own renderer), plus the calibration and lr schedule against
// animation_small, NaN recovery, cancellation and determinism.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#ifdef _OPENMP
#include <omp.h>
#endif

#include "anim/losses.h"
#include "anim/optimize.h"
#include "anim/visibility.h"
#include "anim_test_util.h"
#include "core/pup.h"

using namespace pup;
using namespace pup::anim;

namespace {

struct Synthetic {
  RiggedMesh rig;
  VideoTargets video;
  Tensor gt_verts;  // [T, V, 3]
};

// A tube along x from -0.5 to 0.5 (radius 0.09), joints at -0.5 (root), 0 and 0.5; the left half
// follows the root, the right half the middle joint, blended over |x| < 0.12.
RiggedMesh tube_rig() {
  const int rings = 17, around = 12;
  std::vector<float> v;
  std::vector<float> w;
  for (int r = 0; r < rings; ++r) {
    const double x = -0.5 + double(r) / (rings - 1);
    const double b = std::clamp((x + 0.12) / 0.24, 0.0, 1.0);
    for (int a = 0; a < around; ++a) {
      const double th = 2 * M_PI * a / around;
      v.insert(v.end(), {float(x), float(0.09 * std::cos(th)), float(0.09 * std::sin(th))});
      w.insert(w.end(), {float(1 - b), float(b), 0.f});
    }
  }
  std::vector<int64_t> f;
  for (int r = 0; r + 1 < rings; ++r)
    for (int a = 0; a < around; ++a) {
      const int64_t i0 = r * around + a, i1 = r * around + (a + 1) % around, j0 = i0 + around, j1 = i1 + around;
      f.insert(f.end(), {i0, j0, i1, i1, j0, j1});
    }
  RiggedMesh m;
  const int64_t V = int64_t(v.size() / 3);
  m.vertices = from_vector<float>(v, {V, 3});
  m.faces = from_vector<int64_t>(f, {int64_t(f.size() / 3), 3});
  m.weights = from_vector<float>(w, {V, 3});
  m.kin = make_kinematics({-1, 0, 1}, from_vector<float>({-0.5f, 0, 0, 0, 0, 0, 0.5f, 0, 0}, {3, 3}));
  return m;
}

// Rotation about z by `a` radians, (x, y, z, w).
std::array<float, 4> zrot(double a) { return {0, 0, float(std::sin(a / 2)), float(std::cos(a / 2))}; }

Synthetic synthetic(int64_t T, int64_t S) {
  Synthetic s;
  s.rig = tube_rig();
  std::vector<float> q, rq, rt;
  for (int64_t t = 0; t < T; ++t) {
    const double u = double(t) / double(T - 1);
    for (auto a : {zrot(0.15 * u), zrot(0.45 * u), zrot(0)}) q.insert(q.end(), a.begin(), a.end());
    rq.insert(rq.end(), {0, 0, 0, 1});
    rt.insert(rt.end(), {0, float(0.05 * u), 0});
  }
  Tensor lq = from_vector<float>(q, {T, 3, 4}), rqt = from_vector<float>(rq, {T, 4}),
         rtt = from_vector<float>(rt, {T, 3});
  Tensor G = joint_transforms(s.rig.kin, lq, rqt, rtt);
  s.gt_verts = linear_blend_skinning(G, bind_matrices_inv(s.rig.kin), s.rig.weights, s.rig.vertices);
  Camera cam = named_view("front", S);
  RenderOptions ro;
  ro.rgb = false;
  Render r = render(s.gt_verts, s.rig.faces, Tensor(), cam, ro);
  s.video.camera = cam;
  s.video.mask = gt(r.silhouette, 0.5).to(DType::F32);
  s.video.joint_tracks = project_points(cam, joint_positions(G));
  // Every third vertex is tracked; visibility from frame-0 ray casting inside the optimiser.
  std::vector<int64_t> ids;
  for (int64_t i = 0; i < s.rig.vertices.size(0); i += 3) ids.push_back(i);
  s.video.vert_track_ids = from_vector<int64_t>(ids, {int64_t(ids.size())});
  s.video.vert_tracks = project_points(cam, index_select(s.gt_verts, 1, s.video.vert_track_ids));
  return s;
}

double mean_vertex_error(const Tensor& a, const Tensor& b) {
  return mean(sqrt(sum(square(sub(a, b)), {-1}))).item();
}

OptimizeOptions fast_options(int iters) {
  OptimizeOptions o;
  o.iters = iters;
  // The reference's 2e-3 moves a quaternion by ~2e-3 per step; a short test run needs more.
  o.lr = 1e-2;
  return o;
}

}  // namespace

TEST_CASE("anim.optimize: calibration weights of animation_small") {
  // The fixture's iteration-0 values (config.json calibration) and its weights after calibration.
  std::vector<std::pair<std::string, double>> values{{"rgb", 0.05000000074505806}, {"flow", 3.200000047683716},
                                                     {"proj_joint", 120.0},         {"proj_vert", 80.0},
                                                     {"depth", 0.019999999552965164}, {"mask", 9.999999717180685e-10}};
  auto w = calibrate_loss_weights(values, LossRatios{}, "rgb");
  const std::vector<double> expect{1.0, 0.0125, 0.0006250000093132258, 0.0018750000279396774, 2.0000000745058077, 1.0};
  REQUIRE(w.size() == expect.size());
  for (size_t i = 0; i < w.size(); ++i) {
    INFO(w[i].first);
    CHECK(w[i].first == values[i].first);
    CHECK(w[i].second == Approx(expect[i]).epsilon(1e-6));
  }
  // Without RGB the mask is the reference.
  auto wm = calibrate_loss_weights({{"mask", 2.0}, {"proj_joint", 40.0}}, LossRatios{}, "mask");
  CHECK(wm[0].second == 1.0);
  CHECK(wm[1].second == Approx(2.0 / 40.0 * 1.5));
  CHECK_THROWS(loss_ratio(LossRatios{}, "nope"));
}

TEST_CASE("anim.optimize: lr schedule of animation_small") {
  REQUIRE_SHARED_OR_SKIP("fixtures/animation_small");
  auto e = test::load_fixture("animation_small", "expected.safetensors");
  auto ref = e.at("lr_schedule").to_vector<double>();
  OptimizeOptions o;  // the reference CLI: lr 2e-3, min_lr 1e-5, warm-up 20, iter 200
  REQUIRE(ref.size() == 201);
  for (int64_t k = 0; k <= 200; ++k) {
    INFO("step " << k);
    CHECK(schedule_lr(o, k) == Approx(ref[size_t(k)]).epsilon(1e-6));
  }
  // A run uses it step by step (no reset happens in the first iterations of this easy problem).
  Synthetic s = synthetic(3, 32);
  OptimizeOptions r;
  r.iters = 12;
  AnimationResult res = optimize_animation(s.rig, s.video, r);
  REQUIRE(res.resets == 0);
  REQUIRE(res.lr_history.size() == 12);
  // Without an RGB term the schedule peaks at lr_masks instead of lr.
  OptimizeOptions peak = r;
  peak.lr = r.lr_masks;
  REQUIRE(peak.lr != r.lr);
  for (size_t k = 0; k < 12; ++k) CHECK(res.lr_history[k] == Approx(schedule_lr(peak, int64_t(k))).epsilon(1e-6));
}

TEST_CASE("anim.optimize: recovers a known motion from masks and tracks") {
  const int64_t T = 6;
  Synthetic s = synthetic(T, 80);
  OptimizeOptions o = fast_options(100);
  AnimationResult r = optimize_animation(s.rig, s.video, o);
  REQUIRE(r.local_quats.shape() == Shape({T, 3, 4}));
  REQUIRE(r.root_quats.shape() == Shape({T, 4}));
  REQUIRE(r.root_trans.shape() == Shape({T, 3}));
  // Frame 0 stays the rest pose; quaternions come back normalised.
  CHECK(test::max_abs_diff(select(r.local_quats, 0, 0), quat_identity({3})) == 0);
  CHECK(test::max_abs_diff(norm(r.local_quats, 2, {-1}), ones({T, 3})) < 1e-5);
  auto [verts, joints] = pose_result(s.rig, r);
  const double rest_err = mean_vertex_error(expand(unsqueeze(s.rig.vertices, 0), {T, -1, -1}), s.gt_verts);
  const double err = mean_vertex_error(verts, s.gt_verts);
  WARN("rest-pose vertex error " << rest_err << ", optimised " << err << ", best loss " << r.best_loss << " at "
                                 << r.best_iter << ", resets " << r.resets);
  for (auto& [k, v] : r.calibration) WARN("weight " << k << " = " << v);
  for (auto& [k, v] : r.timing) WARN("time " << k << " " << v << " s");
  // Mask (the reference without RGB), joints, vertices, then the depth-drift prior.
  REQUIRE(r.calibration.size() == 4);
  CHECK(r.calibration[0].first == "mask");
  CHECK(r.calibration[0].second == 1.0);
  CHECK(r.calibration[3].first == "depth_drift");
  CHECK(r.calibration[3].second == Approx(o.depth_drift * r.initial_terms[0].second));
  // Measured: 0.00095 against a rest-pose error of 0.092 (1 %); the bound leaves a 10x margin.
  CHECK(err < 0.1 * rest_err);
  CHECK(r.best_loss < r.loss_history[0] * 0.2);
  CHECK(r.nan_resets == 0);
}

TEST_CASE("anim.optimize: depth and flow targets join the calibration") {
  const int64_t T = 4, S = 48;
  Synthetic s = synthetic(T, S);
  // Ground-truth zbuf as a mono net would give it (inverse depth), and the rendered mesh's own
  // flow: the barycentric mix of the projected vertex motion over the face seen in frame t.
  RenderOptions ro;
  ro.rgb = false;
  ro.depth = true;
  ro.bary = true;
  Render r = render(s.gt_verts, s.rig.faces, Tensor(), s.video.camera, ro);
  Tensor z = r.zbuf;
  s.video.depth = where(gt(z, 0.0), rdiv(1.0, where(gt(z, 0.0), z, ones_like(z))), full(z.shape(), -1.0));
  Tensor uv = project_points(s.video.camera, s.gt_verts);
  auto p2f = r.pix_to_face.to_vector<int64_t>();
  auto bary = r.bary.to_vector<float>();
  auto fv = s.rig.faces.to_vector<int64_t>();
  const int64_t V = s.gt_verts.size(1);
  auto uvv = uv.to_vector<float>();
  std::vector<float> flow(size_t((T - 1) * S * S * 2), 0.f);
  for (int64_t t = 0; t + 1 < T; ++t)
    for (int64_t p = 0; p < S * S; ++p) {
      const int64_t i = t * S * S + p, f = p2f[size_t(i)];
      if (f < 0) continue;
      for (int64_t k = 0; k < 3; ++k) {
        const int64_t v = fv[size_t(3 * f + k)];
        for (int64_t c = 0; c < 2; ++c)
          flow[size_t(2 * i + c)] += bary[size_t(3 * i + k)] *
                                     (uvv[size_t(((t + 1) * V + v) * 2 + c)] - uvv[size_t((t * V + v) * 2 + c)]);
      }
    }
  s.video.flow = from_vector<float>(flow, {T - 1, S, S, 2});
  AnimationResult res = optimize_animation(s.rig, s.video, fast_options(40));
  std::vector<std::string> names;
  for (auto& [k, v] : res.calibration) names.push_back(k);
  CHECK(names == std::vector<std::string>{"mask", "depth", "flow", "proj_joint", "proj_vert", "depth_drift"});
  for (auto& [k, v] : res.initial_terms) {
    INFO(k << " = " << v);
    CHECK(std::isfinite(v));
    CHECK(v > 1e-8);
  }
  // Each calibrated term starts at its ratio of the mask term.
  const double mask0 = res.initial_terms[0].second;
  CHECK(res.calibration[1].second * res.initial_terms[1].second == Approx(0.8 * mask0));
  CHECK(res.calibration[2].second * res.initial_terms[2].second == Approx(0.8 * mask0));
  auto [verts, joints] = pose_result(s.rig, res);
  const double rest_err = mean_vertex_error(expand(unsqueeze(s.rig.vertices, 0), {T, -1, -1}), s.gt_verts);
  CHECK(mean_vertex_error(verts, s.gt_verts) < 0.5 * rest_err);
  CHECK(res.nan_resets == 0);
}

TEST_CASE("anim.optimize: NaN losses reset to the best parameters") {
  Synthetic s = synthetic(4, 32);
  OptimizeOptions o = fast_options(30);
  o.inject_nan_at = {10, 11};
  AnimationResult r = optimize_animation(s.rig, s.video, o);
  CHECK(r.nan_resets == 2);
  CHECK(std::isnan(r.loss_history[10]));
  CHECK(std::isfinite(r.best_loss));
  CHECK(r.best_loss < r.loss_history[0]);
  for (float x : r.local_quats.to_vector<float>()) REQUIRE(std::isfinite(x));
  for (float x : r.root_trans.to_vector<float>()) REQUIRE(std::isfinite(x));

  // A NaN in the RGB target poisons every iteration: nothing is ever stepped, the rest pose comes back.
  Tensor rgb = ones({4, 32, 32, 3});
  rgb.data<float>()[(2 * 32 * 32 + 16 * 32 + 16) * 3] = std::nanf("");
  s.video.rgb = rgb;
  s.video.mask = ones({4, 32, 32});
  OptimizeOptions o2 = fast_options(5);
  AnimationResult r2 = optimize_animation(s.rig, s.video, o2);
  CHECK(r2.nan_resets == 5);
  CHECK(test::max_abs_diff(r2.local_quats, quat_identity({4, 3})) == 0);
  CHECK(test::max_abs_diff(r2.root_trans, zeros({4, 3})) == 0);

  // Lost tracks (NaN positions) only drop out of the reprojection terms.
  Synthetic s3 = synthetic(4, 32);
  s3.video.joint_tracks = s3.video.joint_tracks.clone();
  s3.video.joint_tracks.data<float>()[2 * 3 * 2 + 1] = std::nanf("");
  AnimationResult r3 = optimize_animation(s3.rig, s3.video, fast_options(5));
  CHECK(r3.nan_resets == 0);
}

TEST_CASE("anim.optimize: cancellation, determinism and input checks") {
  Synthetic s = synthetic(4, 40);
  OptimizeOptions o = fast_options(20);
  int calls = 0;
  double last_eta = -1;
  o.progress = [&](const OptimizeProgress& p) {
    ++calls;
    last_eta = p.eta_s;
    CHECK(p.iter == calls);
    CHECK(p.iters == 20);
    CHECK(!p.terms.empty());
    return p.iter < 7;
  };
  AnimationResult c = optimize_animation(s.rig, s.video, o);
  CHECK(c.cancelled);
  CHECK(c.iters_run == 7);
  CHECK(calls == 7);
  CHECK(last_eta >= 0);
  for (float x : c.local_quats.to_vector<float>()) REQUIRE(std::isfinite(x));

  OptimizeOptions d = fast_options(15);
  AnimationResult a = optimize_animation(s.rig, s.video, d), b = optimize_animation(s.rig, s.video, d);
  auto same = [](const Tensor& x, const Tensor& y) {
    return x.numel() == y.numel() && std::memcmp(x.contiguous().raw_data(), y.contiguous().raw_data(),
                                                 size_t(x.numel()) * dtype_size(x.dtype())) == 0;
  };
  CHECK(same(a.local_quats, b.local_quats));
  CHECK(same(a.root_quats, b.root_quats));
  CHECK(same(a.root_trans, b.root_trans));
  CHECK(a.loss_history == b.loss_history);
  CHECK(!(a.loss_history[14] == a.loss_history[0]));
#ifdef _OPENMP
  // The same bits on one thread, at a size where the renderer and the losses go parallel.
  {
    Synthetic big = synthetic(4, 96);
    OptimizeOptions o6 = fast_options(6);
    AnimationResult many = optimize_animation(big.rig, big.video, o6);
    const int threads = omp_get_max_threads();
    omp_set_num_threads(1);
    AnimationResult one = optimize_animation(big.rig, big.video, o6);
    omp_set_num_threads(threads);
    CHECK(same(many.local_quats, one.local_quats));
    CHECK(same(many.root_trans, one.root_trans));
    CHECK(many.loss_history == one.loss_history);
  }
#endif

  // The optional rest-pose prior holds rotations back.
  OptimizeOptions pr = fast_options(15);
  pr.rest_prior = 1000;
  AnimationResult held = optimize_animation(s.rig, s.video, pr);
  auto rotation = [](const AnimationResult& x) { return sum(square(slice(x.local_quats, -1, 0, 3))).item(); };
  CHECK(rotation(held) < 0.5 * rotation(a));
  pr.rest_prior = -1;
  CHECK_THROWS(optimize_animation(s.rig, s.video, pr));

  VideoTargets bad = s.video;
  bad.mask = ones({4, 20, 20});
  CHECK_THROWS(optimize_animation(s.rig, bad, d));
  bad = s.video;
  bad.joint_tracks = zeros({4, 2, 2});
  CHECK_THROWS(optimize_animation(s.rig, bad, d));
  bad = s.video;
  bad.vert_track_ids = full({bad.vert_tracks.size(1)}, 1e6, DType::I64);
  CHECK_THROWS(optimize_animation(s.rig, bad, d));
}

TEST_CASE("anim.optimize: frame 0 is rendered once, the terms keep their full-video values") {
  // Only frames 1..T-1 are rendered per iteration; frame 0's share is added back as a constant.
  const int64_t T = 4, S = 40;
  Synthetic s = synthetic(T, S);
  const int64_t Vn = s.rig.vertices.size(0);
  std::vector<float> col;
  for (int64_t i = 0; i < Vn; ++i) col.insert(col.end(), {0.2f + 0.6f * float(i % 5) / 4, 0.5f, 0.9f - 0.05f * float(i % 7)});
  s.rig.colors = from_vector<float>(col, {Vn, 3});
  RenderOptions ro;
  s.video.rgb = render(s.gt_verts, s.rig.faces, s.rig.colors, s.video.camera, ro).rgb.detach();
  OptimizeOptions o = fast_options(2);
  o.depth_drift = 0;
  AnimationResult r = optimize_animation(s.rig, s.video, o);
  Render rest = render(expand(unsqueeze(s.rig.vertices, 0), {T, -1, -1}).contiguous(), s.rig.faces, s.rig.colors,
                       s.video.camera, ro);
  REQUIRE(r.initial_terms.size() == 4);
  CHECK(r.initial_terms[0].first == "rgb");
  CHECK(r.initial_terms[0].second == Approx(masked_rgb_loss(rest.rgb, s.video.rgb, s.video.mask).item()).epsilon(1e-5));
  CHECK(r.initial_terms[1].first == "mask");
  CHECK(r.initial_terms[1].second == Approx(mask_bce(rest.silhouette, s.video.mask).item()).epsilon(1e-5));
  CHECK(r.initial_terms[1].second > 0.01);
}

TEST_CASE("anim.optimize: the depth-drift term holds the root's distance to the camera") {
  // Masks only: the truth moves in the image plane, nothing pins its depth but the scale of the
  // silhouette. With the term on, the fitted root translation drifts less along the view axis.
  const int64_t T = 5;
  Synthetic s = synthetic(T, 64);
  s.video.joint_tracks = Tensor();
  s.video.vert_tracks = Tensor();
  s.video.vert_track_ids = Tensor();
  auto drift_of = [&](double w) {
    OptimizeOptions o = fast_options(40);
    o.depth_drift = w;
    AnimationResult r = optimize_animation(s.rig, s.video, o);
    return std::make_pair(r, view_depth_drift(s.video.camera, unsqueeze(r.root_trans, 1)).item());
  };
  auto [off, d_off] = drift_of(0);
  auto [on, d_on] = drift_of(1000);
  WARN("depth drift off " << d_off << ", on " << d_on);
  // Calibrated against the mask term's iteration-0 value, like the ratios.
  REQUIRE(on.calibration.size() == 2);
  CHECK(on.calibration[1].first == "depth_drift");
  CHECK(on.calibration[1].second == Approx(1000 * on.initial_terms[0].second));
  CHECK(off.calibration.size() == 1);
  CHECK(d_on < 0.5 * d_off);
}
