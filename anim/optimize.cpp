#include "anim/optimize.h"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <limits>
#include <memory>
#include <tuple>

#include "anim/losses.h"
#include "anim/visibility.h"
#include "core/autograd.h"
#include "core/ops/elementwise.h"
#include "core/ops/index.h"
#include "core/ops/quat.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"
#include "core/optim.h"

namespace pup::anim {

int64_t VideoTargets::num_frames() const {
  if (mask.defined()) return mask.size(0);
  if (rgb.defined()) return rgb.size(0);
  return 0;
}

double loss_ratio(const LossRatios& r, const std::string& term) {
  if (term == "rgb") return 1.0;
  if (term == "mask") return r.mask;
  if (term == "depth") return r.depth;
  if (term == "flow") return r.flow;
  if (term == "proj_joint") return r.joint;
  if (term == "proj_vert") return r.vert;
  PUP_CHECK(false, "anim.loss_ratio", "term: got '", term, "', expected rgb, mask, depth, flow, proj_joint or proj_vert");
  return 0;
}

std::vector<std::pair<std::string, double>> calibrate_loss_weights(
    const std::vector<std::pair<std::string, double>>& values, const LossRatios& r, const std::string& reference) {
  double ref = -1;
  for (const auto& [k, v] : values)
    if (k == reference) ref = v;
  std::vector<std::pair<std::string, double>> w;
  for (const auto& [k, v] : values) {
    double wk = k == reference ? 1.0 : loss_ratio(r, k);
    if (k != reference && std::isfinite(ref) && ref > 1e-8 && std::isfinite(v) && v > 1e-8) wk = ref / v * loss_ratio(r, k);
    w.emplace_back(k, wk);
  }
  return w;
}

double schedule_lr(const OptimizeOptions& o, int64_t step) {
  const int64_t warm = std::min<int64_t>(o.warmup, o.iters);
  return optim::warmup_then_decay(step, warm, o.iters, o.min_lr, o.lr, o.min_lr);
}

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Process CPU seconds (all threads): on a shared machine the wall clock says little about where
// the work goes.
double cpu_now() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

std::string shape_or_undefined(const Tensor& t) { return t.defined() ? t.str() : std::string("undefined"); }

// Everything the iterations reuse, converted once.
struct Problem {
  int64_t T = 0, J = 0, V = 0, S = 0;
  Tensor rest, faces, colors, weights, bind_inv;
  Tensor rgb, mask, depth, flow;
  Tensor joint_tracks, joint_w, vert_tracks, vert_ids, vert_w;
  bool use_rgb = false, use_mask = false, use_depth = false, use_flow = false, use_joint = false, use_vert = false;
  std::string reference;
  double rest_prior = 0;
  DepthRange zr, mr;
  bool have_ranges = false;
  // Frame 0 is the fixed rest pose. Unless depth or flow need its images, only frames 1..T-1
  // are rendered and frame 0's constant share of each image term is added back, so the values
  // are those of the full video.
  bool skip_frame0 = false;
  Tensor mask_rest, rgb_rest;     // targets of frames 1..T-1
  double mask0 = 0, rgb0 = 0;     // frame 0's mask BCE and masked RGB loss
  double rgb_w_rest = 1, rgb_w0 = 0;  // shares of the mask area: frames 1..T-1, frame 0
  bool have_frame0 = false;
  std::shared_ptr<RenderWorkspace> workspace = make_render_workspace();
};

// Non-finite track positions are a tracker's way of saying "lost": weight 0, position 0.
std::pair<Tensor, Tensor> sanitize_tracks(const Tensor& tracks, Tensor w) {
  auto p = tracks.to_vector<float>();
  const int64_t T = tracks.size(0), N = tracks.size(1);
  std::vector<float> wv;
  if (w.dim() == 1) {
    auto w1 = w.to_vector<float>();
    wv.resize(size_t(T * N));
    for (int64_t t = 0; t < T; ++t)
      for (int64_t n = 0; n < N; ++n) wv[size_t(t * N + n)] = w1[size_t(n)];
  } else {
    wv = w.to_vector<float>();
  }
  for (int64_t i = 0; i < T * N; ++i) {
    if (!std::isfinite(wv[size_t(i)])) wv[size_t(i)] = 0;
    if (!std::isfinite(p[size_t(2 * i)]) || !std::isfinite(p[size_t(2 * i + 1)])) {
      p[size_t(2 * i)] = p[size_t(2 * i + 1)] = 0;
      wv[size_t(i)] = 0;
    }
  }
  return {from_vector<float>(p, {T, N, 2}), from_vector<float>(wv, {T, N})};
}

Problem prepare(const RiggedMesh& rig, const VideoTargets& vid, const OptimizeOptions& o) {
  const char* where = "anim.optimize_animation";
  Problem P;
  PUP_CHECK(rig.vertices.defined() && rig.vertices.dim() == 2 && rig.vertices.size(1) == 3, where,
            "vertices: got ", shape_or_undefined(rig.vertices), ", expected [V, 3]");
  PUP_CHECK(rig.faces.defined() && rig.faces.dim() == 2 && rig.faces.size(1) == 3, where, "faces: got ",
            shape_or_undefined(rig.faces), ", expected [F, 3]");
  P.V = rig.vertices.size(0);
  P.J = rig.kin.num_joints();
  PUP_CHECK(P.J > 0, where, "joints: got 0, expected at least one");
  PUP_CHECK(rig.weights.defined() && rig.weights.shape() == Shape({P.V, P.J}), where, "weights: got ",
            shape_or_undefined(rig.weights), ", expected ", shape_str({P.V, P.J}));
  P.T = vid.num_frames();
  PUP_CHECK(P.T >= 2, where, "frames: got ", P.T, ", expected >= 2 (frame 0 is the fixed rest pose)");
  PUP_CHECK(vid.camera.width == vid.camera.height, where, "camera: got ", vid.camera.width, "x", vid.camera.height,
            ", expected a square image");
  P.S = vid.camera.width;
  const int64_t T = P.T, S = P.S;
  P.rest = rig.vertices.detach().to(DType::F32).contiguous();
  P.faces = rig.faces.detach().to(DType::I64).contiguous();
  {
    auto fv = P.faces.to_vector<int64_t>();
    for (int64_t f : fv) PUP_CHECK(f >= 0 && f < P.V, where, "face index: got ", f, ", expected in [0, ", P.V, ")");
  }
  P.weights = rig.weights.detach().to(DType::F32).contiguous();
  P.bind_inv = bind_matrices_inv(rig.kin, DType::F32);
  P.colors = rig.colors.defined() ? rig.colors.detach().to(DType::F32).contiguous() : full({P.V, 3}, 0.8, DType::F32);
  PUP_CHECK(P.colors.shape() == Shape({P.V, 3}), where, "colors: got ", P.colors.str(), ", expected ",
            shape_str({P.V, 3}));

  PUP_CHECK(vid.mask.defined() && vid.mask.shape() == Shape({T, S, S}), where, "mask: got ",
            shape_or_undefined(vid.mask), ", expected ", shape_str({T, S, S}));
  P.mask = vid.mask.detach().to(DType::F32).contiguous();
  P.use_mask = o.use_mask;
  if (vid.rgb.defined()) {
    PUP_CHECK(vid.rgb.shape() == Shape({T, S, S, 3}), where, "rgb: got ", vid.rgb.str(), ", expected ",
              shape_str({T, S, S, 3}));
    P.use_rgb = o.use_rgb;
    P.rgb = vid.rgb.detach().to(DType::F32).contiguous();
  }
  if (vid.depth.defined()) {
    PUP_CHECK(vid.depth.shape() == Shape({T, S, S}), where, "depth: got ", vid.depth.str(), ", expected ",
              shape_str({T, S, S}));
    P.use_depth = o.use_depth;
    P.depth = vid.depth.detach().to(DType::F32).contiguous();
  }
  if (vid.flow.defined()) {
    PUP_CHECK(vid.flow.shape() == Shape({T - 1, S, S, 2}), where, "flow: got ", vid.flow.str(), ", expected ",
              shape_str({T - 1, S, S, 2}));
    P.use_flow = o.use_flow;
    P.flow = vid.flow.detach().to(DType::F32).contiguous();
  }
  Tensor rest_joints = from_vector<double>(rig.kin.rest_joints, {P.J, 3}, DType::F32);
  if (vid.joint_tracks.defined()) {
    PUP_CHECK(vid.joint_tracks.shape() == Shape({T, P.J, 2}), where, "joint_tracks: got ", vid.joint_tracks.str(),
              ", expected ", shape_str({T, P.J, 2}));
    Tensor vis = vid.joint_visible.defined() ? vid.joint_visible.detach().to(DType::F32)
                                             : joint_visibility(P.rest, P.faces, vid.camera, rest_joints);
    PUP_CHECK(vis.shape() == Shape{P.J}, where, "joint_visible: got ", vis.str(), ", expected ", shape_str({P.J}));
    Tensor w = vis;
    if (vid.track_valid.defined()) {
      PUP_CHECK(vid.track_valid.shape() == Shape({T, P.J}), where, "track_valid: got ", vid.track_valid.str(),
                ", expected ", shape_str({T, P.J}));
      w = mul(reshape(vis, {1, P.J}), vid.track_valid.detach().to(DType::F32));
    }
    std::tie(P.joint_tracks, P.joint_w) = sanitize_tracks(vid.joint_tracks.detach(), w);
    P.use_joint = true;
  }
  if (vid.vert_tracks.defined()) {
    PUP_CHECK(vid.vert_tracks.dim() == 3 && vid.vert_tracks.size(0) == T && vid.vert_tracks.size(2) == 2, where,
              "vert_tracks: got ", vid.vert_tracks.str(), ", expected [", T, ", N, 2]");
    const int64_t N = vid.vert_tracks.size(1);
    PUP_CHECK(vid.vert_track_ids.defined() && vid.vert_track_ids.shape() == Shape{N}, where, "vert_track_ids: got ",
              shape_or_undefined(vid.vert_track_ids), ", expected ", shape_str({N}));
    P.vert_ids = vid.vert_track_ids.detach().to(DType::I64).contiguous();
    for (int64_t i : P.vert_ids.to_vector<int64_t>())
      PUP_CHECK(i >= 0 && i < P.V, where, "vert_track_ids: got ", i, ", expected in [0, ", P.V, ")");
    Tensor vis = vid.vert_visible.defined() ? vid.vert_visible.detach().to(DType::F32)
                                            : vertex_visibility(P.rest, P.faces, vid.camera, P.vert_ids);
    PUP_CHECK(vis.shape() == Shape{N}, where, "vert_visible: got ", vis.str(), ", expected ", shape_str({N}));
    Tensor w = vis;
    if (vid.vert_track_valid.defined()) {
      PUP_CHECK(vid.vert_track_valid.shape() == Shape({T, N}), where, "vert_track_valid: got ",
                vid.vert_track_valid.str(), ", expected ", shape_str({T, N}));
      w = mul(reshape(vis, {1, N}), vid.vert_track_valid.detach().to(DType::F32));
    }
    std::tie(P.vert_tracks, P.vert_w) = sanitize_tracks(vid.vert_tracks.detach(), w);
    P.use_vert = N > 0;
  }
  // The reference calibrates against RGB. Without it (masks and tracks only) the mask takes that
  // role at weight 1, so the tracks still start at their ratio of a data term rather than of 0.
  PUP_CHECK(o.rest_prior >= 0, where, "rest_prior: got ", o.rest_prior, ", expected >= 0");
  P.rest_prior = o.rest_prior;
  P.skip_frame0 = !P.use_depth && !P.use_flow;
  if (P.skip_frame0) {
    P.mask_rest = slice(P.mask, 0, 1, T).contiguous();
    if (P.use_rgb) P.rgb_rest = slice(P.rgb, 0, 1, T).contiguous();
  }
  if (P.use_rgb) P.reference = "rgb";
  else if (P.use_mask) P.reference = "mask";
  else if (P.use_joint) P.reference = "proj_joint";
  else if (P.use_vert) P.reference = "proj_vert";
  return P;
}

struct Params {
  Tensor q, rq, rt;  // leaves [T-1, J, 4], [T-1, 4], [T-1, 3]
  std::vector<Tensor> list() const { return {q, rq, rt}; }
};

Params clone_params(const Params& p, bool grad) {
  Params c{p.q.detach().clone(), p.rq.detach().clone(), p.rt.detach().clone()};
  if (grad) {
    c.q.requires_grad_();
    c.rq.requires_grad_();
    c.rt.requires_grad_();
  }
  return c;
}

// In place, so the optimizer's tensors (which alias the leaves) see the restored values.
void restore(const Params& dst, const Params& src) {
  copy_into(dst.q, src.q);
  copy_into(dst.rq, src.rq);
  copy_into(dst.rt, src.rt);
}

struct Full {
  Tensor quats, root_quats, root_trans;  // all T frames, normalised
};

Full full_params(const Problem& P, const Params& p) {
  Full f;
  f.quats = concat({quat_identity({1, P.J}, DType::F32), quat_normalize(p.q, 1e-8)}, 0);
  f.root_quats = concat({quat_identity({1}, DType::F32), quat_normalize(p.rq, 1e-8)}, 0);
  f.root_trans = concat({zeros({1, 3}, DType::F32), p.rt}, 0);
  return f;
}

struct Timing {
  double pose = 0, render = 0, losses = 0, backward = 0, step = 0;
  double cpu[5] = {0, 0, 0, 0, 0};
};

// Wall and CPU time of one phase, added to `wall` and cpu[k] on destruction.
struct Phase {
  Timing& tm;
  double& wall;
  int k;
  Clock::time_point t0 = Clock::now();
  double c0 = cpu_now();
  Phase(Timing& t, double& w, int kk) : tm(t), wall(w), k(kk) {}
  ~Phase() {
    wall += seconds_since(t0);
    tm.cpu[k] += cpu_now() - c0;
  }
};

struct Eval {
  Tensor total;
  std::vector<std::pair<std::string, Tensor>> terms;  // unweighted data terms
  Tensor reg;                                           // weighted regulariser sum
  Tensor drift;                                         // unweighted depth drift (when on)
};

Eval evaluate(Problem& P, const RiggedMesh& rig, const VideoTargets& vid, const OptimizeOptions& o, const Params& p,
              Timing& tm) {
  Eval e;
  Full f;
  Tensor G, verts;
  {
    Phase ph(tm, tm.pose, 0);
    f = full_params(P, p);
    G = joint_transforms(rig.kin, f.quats, f.root_quats, f.root_trans);
    verts = linear_blend_skinning(G, P.bind_inv, P.weights, P.rest);
  }
  Render r;
  if (P.use_rgb || P.use_mask || P.use_depth || P.use_flow) {
    Phase ph(tm, tm.render, 1);
    RenderOptions ro;
    ro.raster = o.raster;
    ro.shading = o.shading;
    ro.rgb = P.use_rgb;
    ro.silhouette = P.use_mask;
    ro.depth = P.use_depth;
    ro.bary = P.use_flow;
    ro.pix_to_face = P.use_flow;
    const Tensor colors = P.use_rgb ? P.colors : Tensor();
    if (P.skip_frame0 && !P.have_frame0) {
      NoGrad ng;
      Render r0 = render(slice(verts, 0, 0, 1).detach(), P.faces, colors, vid.camera, ro);
      const Tensor m0 = slice(P.mask, 0, 0, 1);
      if (P.use_mask) P.mask0 = mask_bce(r0.silhouette, m0).item();
      if (P.use_rgb) {
        P.rgb0 = masked_rgb_loss(r0.rgb, slice(P.rgb, 0, 0, 1), m0).item();
        const double a0 = sum(m0).item(), all = sum(P.mask).item();
        P.rgb_w0 = all > 0 ? a0 / all : 0;
        P.rgb_w_rest = all > 0 ? (all - a0) / all : 1;
      }
      P.have_frame0 = true;
    }
    ro.workspace = P.workspace;
    r = render(P.skip_frame0 ? slice(verts, 0, 1, P.T) : verts, P.faces, colors, vid.camera, ro);
  }
  Phase ph(tm, tm.losses, 2);
  if (P.skip_frame0) {
    const double Td = double(P.T);
    if (P.use_rgb)
      e.terms.emplace_back("rgb", add(mul(masked_rgb_loss(r.rgb, P.rgb_rest, P.mask_rest), P.rgb_w_rest),
                                      P.rgb0 * P.rgb_w0));
    if (P.use_mask)
      e.terms.emplace_back("mask", add(mul(mask_bce(r.silhouette, P.mask_rest), (Td - 1) / Td), P.mask0 / Td));
  } else {
    if (P.use_rgb) e.terms.emplace_back("rgb", masked_rgb_loss(r.rgb, P.rgb, P.mask));
    if (P.use_mask) e.terms.emplace_back("mask", mask_bce(r.silhouette, P.mask));
  }
  if (P.use_depth) {
    // Frame 0 is the fixed rest pose, so its zbuf, and with it the normalisation, never changes.
    if (!P.have_ranges) {
      P.zr = depth_range(select(r.zbuf, 0, 0));
      P.mr = depth_range(select(P.depth, 0, 0));
      P.have_ranges = true;
    }
    e.terms.emplace_back("depth", depth_loss(r.zbuf, P.depth, P.mask, P.zr, P.mr));
  }
  if (P.use_flow)
    e.terms.emplace_back("flow", flow_loss(project_points(vid.camera, verts), P.faces, r.pix_to_face, r.bary, P.flow,
                                           P.mask));
  if (P.use_joint)
    e.terms.emplace_back("proj_joint",
                         reprojection_loss(project_points(vid.camera, joint_positions(G)), P.joint_tracks, P.joint_w));
  if (P.use_vert)
    e.terms.emplace_back("proj_vert", reprojection_loss(project_points(vid.camera, index_select(verts, 1, P.vert_ids)),
                                                        P.vert_tracks, P.vert_w));
  e.reg = regularizer_total(regularizers(rig.kin, f.quats, f.root_quats, f.root_trans), o.reg);
  // The root rotation turns about the origin, so the origin's image follows the root translation.
  if (o.depth_drift > 0) e.drift = view_depth_drift(vid.camera, unsqueeze(f.root_trans, 1));
  if (P.rest_prior > 0) {
    // |xyz|^2 of a unit quaternion is sin^2(theta / 2): smooth at the identity, unlike theta^2.
    Tensor lq = slice(slice(f.quats, 0, 1, P.T), -1, 0, 3), rq = slice(slice(f.root_quats, 0, 1, P.T), -1, 0, 3);
    Tensor prior = add(mean(sum(square(lq), {-1})), mean(sum(square(rq), {-1})));
    e.reg = add(e.reg, mul(prior, P.rest_prior));
  }
  return e;
}

struct Optim {
  std::unique_ptr<optim::AdamW> opt;
  std::unique_ptr<optim::LambdaLR> sched;
};

Optim make_optimizer(const Params& p, const OptimizeOptions& o) {
  Optim m;
  optim::AdamOptions ao = optim::adamw_defaults();
  ao.weight_decay = o.weight_decay;
  ao.lr = o.min_lr;
  // The reference's three groups share every hyper-parameter, so one update per tensor is the same.
  std::vector<optim::ParamGroup> groups;
  for (const Tensor& t : p.list()) groups.push_back(optim::ParamGroup{{t}});
  m.opt = std::make_unique<optim::AdamW>(std::move(groups), ao);
  const int64_t warm = std::min<int64_t>(o.warmup, o.iters);
  m.sched = std::make_unique<optim::LambdaLR>(
      *m.opt, optim::warmup_then_decay_lambda(o.min_lr, warm, o.iters, o.min_lr, o.lr, o.min_lr));
  return m;
}

}  // namespace

AnimationResult optimize_animation(const RiggedMesh& rig, const VideoTargets& video, const OptimizeOptions& opts) {
  const char* where = "anim.optimize_animation";
  PUP_CHECK(opts.iters >= 0, where, "iters: got ", opts.iters, ", expected >= 0");
  PUP_CHECK(opts.lr > 0 && opts.min_lr > 0, where, "lr: got ", opts.lr, " / ", opts.min_lr, ", expected > 0");
  PUP_CHECK(opts.depth_drift >= 0, where, "depth_drift: got ", opts.depth_drift, ", expected >= 0");
  PUP_CHECK(opts.lr_masks >= 0, where, "lr_masks: got ", opts.lr_masks, ", expected >= 0");
  Problem P = prepare(rig, video, opts);
  const int64_t T = P.T, J = P.J;
  // The schedule's peak: lr_masks when there is no RGB term.
  OptimizeOptions sched = opts;
  sched.progress = nullptr;
  if (!P.use_rgb && opts.lr_masks > 0) sched.lr = opts.lr_masks;
  AnimationResult res;
  Timing tm;

  Params p{quat_identity({T - 1, J}, DType::F32), quat_identity({T - 1}, DType::F32), zeros({T - 1, 3}, DType::F32)};
  p.q.requires_grad_();
  p.rq.requires_grad_();
  p.rt.requires_grad_();
  Params best = clone_params(p, false);
  double best_loss = std::numeric_limits<double>::infinity();
  int patience = 0;
  Optim m = make_optimizer(p, sched);
  std::vector<std::pair<std::string, double>> weights;
  double drift_weight = 0;
  const auto start = Clock::now();

  auto reset = [&] {
    restore(p, best);
    m = make_optimizer(p, sched);
    patience = 0;
    ++res.resets;
  };

  for (int it = 0; it < opts.iters; ++it) {
    Eval e = evaluate(P, rig, video, opts, p, tm);
    if (it == 0) {
      for (const auto& [k, v] : e.terms) res.initial_terms.emplace_back(k, v.item());
      weights = calibrate_loss_weights(res.initial_terms, opts.ratios, P.reference);
      res.calibration = weights;
      // The drift term is 0 at the rest pose, so it cannot be calibrated from its own value: it
      // is scaled by the reference term instead, like a ratio.
      double ref0 = 0;
      for (const auto& [k, v] : res.initial_terms)
        if (k == P.reference) ref0 = v;
      drift_weight = opts.depth_drift * (std::isfinite(ref0) && ref0 > 1e-8 ? ref0 : 1.0);
      if (opts.depth_drift > 0) res.calibration.emplace_back("depth_drift", drift_weight);
    }
    auto ph_total = std::make_unique<Phase>(tm, tm.losses, 2);
    Tensor total = e.reg;
    std::vector<std::pair<std::string, double>> shown;
    for (size_t k = 0; k < e.terms.size(); ++k) {
      Tensor wt = mul(e.terms[k].second, weights[k].second);
      shown.emplace_back(e.terms[k].first, wt.item());
      total = add(total, wt);
    }
    if (e.drift.defined()) {
      Tensor wd = mul(e.drift, drift_weight);
      shown.emplace_back("depth_drift", wd.item());
      total = add(total, wd);
    }
    shown.emplace_back("reg", e.reg.item());
    double L = total.item();
    ph_total.reset();
    if (std::find(opts.inject_nan_at.begin(), opts.inject_nan_at.end(), it) != opts.inject_nan_at.end())
      L = std::numeric_limits<double>::quiet_NaN();
    res.loss_history.push_back(L);
    res.lr_history.push_back(m.opt->param_groups()[0].lr);
    res.iters_run = it + 1;

    if (!std::isfinite(L)) {
      // Never step on garbage: back to the best parameters with a fresh optimizer.
      ++res.nan_resets;
      reset();
    } else {
      if (L < best_loss) {
        best_loss = L;
        best = clone_params(p, false);
        res.best_iter = it;
        patience = 0;
      } else {
        ++patience;
      }
      if (L > opts.reset_factor * best_loss || patience > opts.patience) {
        reset();
      } else {
        {
          Phase ph(tm, tm.backward, 3);
          total.backward();
        }
        Phase ph(tm, tm.step, 4);
        const double gn = optim::clip_grad_norm(p.list(), opts.clip_norm);
        if (!std::isfinite(gn)) {
          ++res.nan_resets;
          m.opt->zero_grad();
          reset();
        } else {
          m.opt->step();
          m.sched->step();
          m.opt->zero_grad();
        }
      }
    }
    if (opts.progress) {
      OptimizeProgress pr;
      pr.iter = it + 1;
      pr.iters = opts.iters;
      pr.loss = L;
      pr.best = best_loss;
      pr.terms = std::move(shown);
      pr.resets = res.resets;
      pr.elapsed_s = seconds_since(start);
      pr.eta_s = pr.elapsed_s / double(it + 1) * double(opts.iters - it - 1);
      if (!opts.progress(pr)) {
        res.cancelled = true;
        break;
      }
    }
  }

  res.best_loss = best_loss;
  {
    NoGrad ng;
    Full f = full_params(P, best);
    res.local_quats = f.quats.contiguous();
    res.root_quats = f.root_quats.contiguous();
    res.root_trans = f.root_trans.contiguous();
  }
  res.timing = {{"pose", tm.pose},         {"render", tm.render},         {"losses", tm.losses},
                {"backward", tm.backward}, {"step", tm.step},             {"cpu.pose", tm.cpu[0]},
                {"cpu.render", tm.cpu[1]}, {"cpu.losses", tm.cpu[2]},     {"cpu.backward", tm.cpu[3]},
                {"cpu.step", tm.cpu[4]}};
  return res;
}

std::pair<Tensor, Tensor> pose_result(const RiggedMesh& rig, const AnimationResult& r) {
  NoGrad ng;
  const DType dt = DType::F32;
  Tensor G = joint_transforms(rig.kin, r.local_quats.to(dt), r.root_quats.to(dt), r.root_trans.to(dt));
  Tensor verts = linear_blend_skinning(G, bind_matrices_inv(rig.kin, dt), rig.weights.detach().to(dt),
                                       rig.vertices.detach().to(dt));
  return {verts, joint_positions(G)};
}

}  // namespace pup::anim
