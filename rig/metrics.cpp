#include "rig/metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "core/error.h"
#include "core/rng.h"
#include "rig/animation.h"
#include "rig/skeleton_merge.h"

namespace pup::rig {

namespace {

double dist(const Vec3d& a, const Vec3d& b) {
  double s = 0;
  for (int c = 0; c < 3; ++c) {
    double d = a[size_t(c)] - b[size_t(c)];
    s += d * d;
  }
  return std::sqrt(s);
}

std::vector<Vec3d> to_d(const std::vector<Vec3>& p) {
  std::vector<Vec3d> out(p.size());
  for (size_t i = 0; i < p.size(); ++i) out[i] = {double(p[i][0]), double(p[i][1]), double(p[i][2])};
  return out;
}

void check_same_shape(const SkinWeights& a, const SkinWeights& b, const char* where) {
  PUP_CHECK(a.num_vertices == b.num_vertices && a.num_joints == b.num_joints, where, "pred is ",
            a.num_vertices, "x", a.num_joints, ", gt is ", b.num_vertices, "x", b.num_joints,
            ", expected the same shape");
  PUP_CHECK(a.w.size() == size_t(a.num_vertices * a.num_joints) && b.w.size() == a.w.size(), where,
            "weights buffer: got ", a.w.size(), " and ", b.w.size(), " values, expected ",
            a.num_vertices * a.num_joints);
}

}  // namespace

// ---------------------------------------------------------------- skeleton

std::vector<Vec3d> sample_bones(const std::vector<Vec3d>& joints, const std::vector<Bone>& bones, double step) {
  std::vector<Vec3d> out;
  for (const Bone& b : bones) {
    PUP_CHECK(b[0] >= 0 && size_t(b[0]) < joints.size() && b[1] >= 0 && size_t(b[1]) < joints.size(),
              "sample_bones", "bone (", b[0], ", ", b[1], "): got joint index out of range, expected < ",
              joints.size());
    const Vec3d& p = joints[size_t(b[0])];
    const Vec3d& c = joints[size_t(b[1])];
    Vec3d ray{c[0] - p[0], c[1] - p[1], c[2] - p[2]};
    // np.round rounds half to even, which nearbyint does in the default rounding mode.
    const int64_t n = int64_t(std::nearbyint(dist(p, c) / step));
    // The reference divides by n + 1e-30 so that n = 0 gives the single point p.
    const double denom = double(n) + 1e-30;
    Vec3d unit{ray[0] / denom, ray[1] / denom, ray[2] / denom};
    for (int64_t i = 0; i <= n; ++i)
      out.push_back({p[0] + unit[0] * double(i), p[1] + unit[1] * double(i), p[2] + unit[2] * double(i)});
  }
  return out;
}

double oneway_chamfer(const std::vector<Vec3d>& from, const std::vector<Vec3d>& to) {
  if (from.empty() || to.empty()) return std::numeric_limits<double>::quiet_NaN();  // numpy's mean of nothing
  double total = 0;
  for (const Vec3d& a : from) {
    double best = std::numeric_limits<double>::infinity();
    for (const Vec3d& b : to) best = std::min(best, dist(a, b));
    total += best;
  }
  return total / double(from.size());
}

double chamfer_distance(const std::vector<Vec3d>& a, const std::vector<Vec3d>& b) {
  return (oneway_chamfer(a, b) + oneway_chamfer(b, a)) / 2;
}

SkeletonMetrics skeleton_metrics_raw(const std::vector<Vec3d>& pred_joints, const std::vector<Bone>& pred_bones,
                                     const std::vector<Vec3d>& gt_joints, const std::vector<Bone>& gt_bones) {
  SkeletonMetrics m;
  std::vector<Vec3d> ps = sample_bones(pred_joints, pred_bones), gs = sample_bones(gt_joints, gt_bones);
  m.cd_j2j = chamfer_distance(pred_joints, gt_joints);
  m.cd_j2b = (oneway_chamfer(pred_joints, gs) + oneway_chamfer(gt_joints, ps)) / 2;
  m.cd_b2b = chamfer_distance(ps, gs);
  m.valid = !pred_bones.empty() && !gt_bones.empty() && std::isfinite(m.cd_j2j) && std::isfinite(m.cd_j2b) &&
            std::isfinite(m.cd_b2b);
  return m;
}

SkeletonEval evaluate_skeleton(const JointGraph& pred, const JointGraph& gt, double tolerance) {
  SkeletonEval e;
  JointGraph p = pred;
  p.root = -1;
  e.pred = merge_duplicate_joints_and_fix_bones(p, tolerance);
  e.gt = merge_duplicate_joints_and_fix_bones(gt, tolerance);
  if (e.pred.bones.empty() || e.gt.bones.empty()) return e;
  e.metrics = skeleton_metrics_raw(to_d(e.pred.joints), e.pred.bones, to_d(e.gt.joints), e.gt.bones);
  return e;
}

JointGraph joint_graph(const Skeleton& s) { return joint_graph(s, std::vector<char>(size_t(s.num_joints()), 1)); }

JointGraph joint_graph(const Skeleton& s, const std::vector<char>& keep) {
  const int32_t n = s.num_joints();
  PUP_CHECK(keep.size() == size_t(n), "joint_graph", "keep mask: got ", keep.size(), " entries, expected ", n);
  std::vector<int32_t> new_index(size_t(n), -1);
  JointGraph g;
  for (int32_t j = 0; j < n; ++j)
    if (keep[size_t(j)]) {
      new_index[size_t(j)] = int32_t(g.joints.size());
      g.joints.push_back(s.joints[size_t(j)]);
    }
  for (int32_t j = 0; j < n; ++j) {
    if (!keep[size_t(j)]) continue;
    int32_t a = s.parents[size_t(j)];
    while (a >= 0 && !keep[size_t(a)]) a = s.parents[size_t(a)];
    if (a >= 0)
      g.bones.push_back({new_index[size_t(a)], new_index[size_t(j)]});
    else if (g.root < 0)
      g.root = new_index[size_t(j)];
  }
  return g;
}

Affine joint_metric_frame(const std::vector<Vec3>& mesh_positions) { return unit_cube(to_d(mesh_positions), 0.5); }

JointGraph map_joint_graph(const JointGraph& g, const Affine& frame, bool clip) {
  JointGraph r = g;
  for (Vec3& p : r.joints) {
    Vec3d q = frame.apply({double(p[0]), double(p[1]), double(p[2])});
    for (int c = 0; c < 3; ++c) {
      double x = clip ? std::clamp(q[size_t(c)], -0.5, 0.5) : q[size_t(c)];
      p[size_t(c)] = float(x);
    }
  }
  return r;
}

// ---------------------------------------------------------------- skinning

SkinMetrics skin_metrics_reference(const SkinWeights& pred, const SkinWeights& gt, float filter_thre,
                                   SkinWeights* filtered) {
  check_same_shape(pred, gt, "skin_metrics_reference");
  const int32_t J = pred.num_joints;
  SkinWeights f;
  f.num_joints = J;
  int64_t both = 0, npred = 0, ngt = 0;
  double l1 = 0;
  std::vector<float> row(static_cast<size_t>(J));
  for (int64_t v = 0; v < pred.num_vertices; ++v) {
    // numpy casts the Python float literals to the float32 array's type.
    float mx = -std::numeric_limits<float>::infinity();
    for (int32_t j = 0; j < J; ++j) {
      float x = pred.at(v, j);
      row[size_t(j)] = x < 1e-3f ? 0.0f : x;
      mx = std::max(mx, row[size_t(j)]);
    }
    const float thr = mx * filter_thre;
    float s = 0;
    for (int32_t j = 0; j < J; ++j) {
      if (row[size_t(j)] < thr) row[size_t(j)] = 0.0f;
      s += row[size_t(j)];
    }
    const float denom = s + 1e-10f;
    for (int32_t j = 0; j < J; ++j) row[size_t(j)] = row[size_t(j)] / denom;
    double gsum = 0;
    for (int32_t j = 0; j < J; ++j) gsum += gt.at(v, j);
    if (!(std::abs(gsum - 1) < 1e-2)) continue;
    for (int32_t j = 0; j < J; ++j) {
      const float p = row[size_t(j)], g = gt.at(v, j);
      npred += p > 0;
      ngt += g > 0;
      both += (p > 0 && g > 0);
      l1 += std::abs(double(p) - double(g));
    }
    f.w.insert(f.w.end(), row.begin(), row.end());
    ++f.num_vertices;
  }
  SkinMetrics m;
  m.rows = f.num_vertices;
  m.precision = double(both) / (double(npred) + 1e-10);
  m.recall = double(both) / (double(ngt) + 1e-10);
  m.l1 = m.rows > 0 ? l1 / double(m.rows) : std::numeric_limits<double>::quiet_NaN();
  if (filtered) *filtered = std::move(f);
  return m;
}

SkinMetrics skin_metrics(const SkinWeights& pred_all, const SkinWeights& gt_all, const std::vector<char>& joints,
                         double threshold) {
  check_same_shape(pred_all, gt_all, "skin_metrics");
  SkinWeights pred = joints.empty() ? pred_all : select_joints(pred_all, joints);
  SkinWeights gt = joints.empty() ? gt_all : select_joints(gt_all, joints);
  const int32_t J = pred.num_joints;
  int64_t both = 0, npred = 0, ngt = 0, rows = 0;
  double l1 = 0;
  for (int64_t v = 0; v < pred.num_vertices; ++v) {
    double ps = 0, gs = 0;
    for (int32_t j = 0; j < J; ++j) {
      ps += pred.at(v, j);
      gs += gt.at(v, j);
    }
    if (!(gs > 0)) continue;
    ++rows;
    for (int32_t j = 0; j < J; ++j) {
      const double p = ps > 0 ? pred.at(v, j) / ps : 0.0, g = gt.at(v, j) / gs;
      const bool pp = p > threshold, gp = g > threshold;
      npred += pp;
      ngt += gp;
      both += pp && gp;
      l1 += std::abs(p - g);
    }
  }
  SkinMetrics m;
  m.rows = rows;
  m.precision = npred > 0 ? double(both) / double(npred) : 0.0;
  m.recall = ngt > 0 ? double(both) / double(ngt) : 0.0;
  m.l1 = rows > 0 ? l1 / double(rows) : 0.0;
  return m;
}

SkinWeights select_joints(const SkinWeights& w, const std::vector<char>& keep) {
  PUP_CHECK(keep.size() == size_t(w.num_joints), "select_joints", "mask: got ", keep.size(),
            " entries, expected ", w.num_joints);
  SkinWeights r;
  r.num_vertices = w.num_vertices;
  for (char k : keep) r.num_joints += k ? 1 : 0;
  r.w.reserve(size_t(r.num_vertices * r.num_joints));
  for (int64_t v = 0; v < w.num_vertices; ++v)
    for (int32_t j = 0; j < w.num_joints; ++j)
      if (keep[size_t(j)]) r.w.push_back(w.at(v, j));
  return r;
}

std::vector<char> joints_with_weight(const SkinWeights& w) {
  std::vector<char> k(size_t(w.num_joints), 0);
  for (int64_t v = 0; v < w.num_vertices; ++v)
    for (int32_t j = 0; j < w.num_joints; ++j)
      if (w.at(v, j) > 0) k[size_t(j)] = 1;
  return k;
}

double top1_agreement(const SkinWeights& pred, const SkinWeights& gt) {
  check_same_shape(pred, gt, "top1_agreement");
  int64_t hit = 0, rows = 0;
  for (int64_t v = 0; v < pred.num_vertices; ++v) {
    float gmax = 0, pmax = 0;
    for (int32_t j = 0; j < gt.num_joints; ++j) {
      gmax = std::max(gmax, gt.at(v, j));
      pmax = std::max(pmax, pred.at(v, j));
    }
    if (!(gmax > 0)) continue;
    ++rows;
    if (!(pmax > 0)) continue;
    int32_t pbest = 0;
    while (pred.at(v, pbest) != pmax) ++pbest;
    hit += gt.at(v, pbest) == gmax;
  }
  return rows > 0 ? double(hit) / double(rows) : 0.0;
}

// ---------------------------------------------------------------- deformation

double deformation_error(const std::vector<Vec3>& rest, const Skeleton& s, const SkinWeights& gt,
                         const SkinWeights& pred, const std::vector<char>& deform_in, const DeformationOptions& o) {
  const char* where = "deformation_error";
  check_same_shape(pred, gt, where);
  PUP_CHECK(gt.num_vertices == int64_t(rest.size()) && gt.num_joints == s.num_joints(), where, "weights ",
            gt.num_vertices, "x", gt.num_joints, " for ", rest.size(), " vertices and ", s.num_joints(),
            " joints");
  PUP_CHECK(o.poses > 0, where, "poses: got ", o.poses, ", expected > 0");
  std::vector<char> deform = deform_in.empty() ? joints_with_weight(gt) : deform_in;
  PUP_CHECK(deform.size() == size_t(s.num_joints()), where, "deform mask: got ", deform.size(),
            " entries, expected ", s.num_joints());
  std::vector<char> weighted(rest.size(), 0);
  int64_t n_weighted = 0;
  for (size_t v = 0; v < rest.size(); ++v) {
    for (int32_t j = 0; j < gt.num_joints && !weighted[v]; ++j) weighted[v] = gt.at(int64_t(v), j) > 0;
    n_weighted += weighted[v];
  }
  if (n_weighted == 0) return 0.0;
  Bounds b = bounds(rest);
  double diag = 0;
  for (int c = 0; c < 3; ++c) diag += double(b.max[size_t(c)] - b.min[size_t(c)]) * (b.max[size_t(c)] - b.min[size_t(c)]);
  diag = std::sqrt(diag);
  PUP_CHECK(diag > 0, where, "the rest mesh has a zero bounding box");

  Generator gen(o.seed);
  auto u01 = [&] { return gen.uniform01(gen.advance(1)); };
  const double max_angle = o.max_angle_deg * std::numbers::pi / 180.0;
  AnimationClip clip = rest_clip(s, std::vector<float>(size_t(o.poses), 0.0f), "random_poses");
  for (int32_t t = 0; t < o.poses; ++t) {
    clip.times[size_t(t)] = float(t);
    for (int32_t j = 0; j < s.num_joints(); ++j) {
      // Draw all four numbers for every joint so a pose does not depend on the deform mask's
      // effect on the stream.
      const double pick = u01(), uz = u01(), uphi = u01(), ua = u01();
      if (!deform[size_t(j)] || pick >= o.probability) continue;
      const double z = 2 * uz - 1, r = std::sqrt(std::max(0.0, 1 - z * z)), phi = 2 * std::numbers::pi * uphi;
      const double half = 0.5 * ua * max_angle, sh = std::sin(half);
      clip.rotation(t, j) = Quat{float(r * std::cos(phi) * sh), float(r * std::sin(phi) * sh), float(z * sh),
                                 float(std::cos(half))};
    }
  }
  double total = 0;
  for (int32_t t = 0; t < o.poses; ++t) {
    std::vector<Mat4> m = skinning_matrices(s, clip, t);
    std::vector<Vec3> a = skin_vertices(rest, gt, m), p = skin_vertices(rest, pred, m);
    double sum = 0;
    for (size_t v = 0; v < rest.size(); ++v) {
      if (!weighted[v]) continue;
      double d = 0;
      for (int c = 0; c < 3; ++c) d += double(a[v][size_t(c)] - p[v][size_t(c)]) * (a[v][size_t(c)] - p[v][size_t(c)]);
      sum += std::sqrt(d);
    }
    total += sum / double(n_weighted);
  }
  return total / double(o.poses) / diag;
}

}  // namespace pup::rig
