#include "anim/anim_eval.h"

#include <cmath>

#include "core/error.h"
#include "core/ops/view.h"

namespace pup::anim {

namespace {

// Mean over the second axis of the Euclidean distance of rows, per frame: a, b [T, N, D] flat.
std::vector<double> mean_distance(const std::vector<double>& a, const std::vector<double>& b, int64_t T,
                                  int64_t N, int64_t D, const std::vector<double>* keep) {
  std::vector<double> out(size_t(T), 0.0);
  for (int64_t t = 0; t < T; ++t) {
    double s = 0, cnt = 0;
    for (int64_t i = 0; i < N; ++i) {
      if (keep && (*keep)[size_t(i)] <= 0) continue;
      double d2 = 0;
      for (int64_t k = 0; k < D; ++k) {
        double d = a[size_t((t * N + i) * D + k)] - b[size_t((t * N + i) * D + k)];
        d2 += d * d;
      }
      s += std::sqrt(d2);
      cnt += 1;
    }
    out[size_t(t)] = cnt > 0 ? s / cnt : 0.0;
  }
  return out;
}

double mean_from_1(const std::vector<double>& v) {
  if (v.size() < 2) return 0.0;
  double s = 0;
  for (size_t t = 1; t < v.size(); ++t) s += v[t];
  return s / double(v.size() - 1);
}

void check_shape(const Tensor& x, int64_t T, int64_t N, int64_t D, const char* what) {
  PUP_CHECK(x.defined() && x.dim() == 3 && x.size(0) == T && x.size(1) == N && x.size(2) == D,
            "anim.evaluate_animation", what, ": got ", x.defined() ? x.str() : "undefined", ", expected [", T,
            ", ", N, ", ", D, "]");
}

}  // namespace

AnimErrors evaluate_animation(const Tensor& pred_vertices, const Tensor& pred_joints, const AnimGroundTruth& gt,
                              const Camera& cam) {
  const char* where = "anim.evaluate_animation";
  PUP_CHECK(gt.vertices.defined() && gt.vertices.dim() == 3 && gt.joints.defined() && gt.joints.dim() == 3, where,
            "ground truth needs vertices [T, V, 3] and joints [T, J, 3]");
  const int64_t T = gt.vertices.size(0), V = gt.vertices.size(1), J = gt.joints.size(1);
  check_shape(gt.joints, T, J, 3, "ground-truth joints");
  check_shape(pred_vertices, T, V, 3, "predicted vertices");
  check_shape(pred_joints, T, J, 3, "predicted joints");
  std::vector<double> keep;
  if (gt.joint_visible.defined()) {
    PUP_CHECK(gt.joint_visible.numel() == J, where, "joint_visible: got ", gt.joint_visible.str(), ", expected [",
              J, "]");
    keep = gt.joint_visible.to_vector<double>();
  } else {
    keep.assign(size_t(J), 1.0);
  }
  Tensor gt2d = gt.joints_2d;
  if (!gt2d.defined()) gt2d = project_points(cam, gt.joints.to(DType::F64));
  check_shape(gt2d, T, J, 2, "ground-truth joints_2d");
  Tensor pred2d = project_points(cam, pred_joints.detach().to(DType::F64));

  AnimErrors e;
  e.frames = T;
  for (double k : keep) e.visible_joints += k > 0 ? 1 : 0;
  e.vertex = mean_distance(pred_vertices.to_vector<double>(), gt.vertices.to_vector<double>(), T, V, 3, nullptr);
  std::vector<double> pjv = pred_joints.to_vector<double>(), gjv = gt.joints.to_vector<double>();
  e.mpjpe = mean_distance(pjv, gjv, T, J, 3, nullptr);
  std::vector<double> p2 = pred2d.to_vector<double>(), g2 = gt2d.to_vector<double>();
  e.joint_2d = mean_distance(p2, g2, T, J, 2, nullptr);
  e.joint_2d_visible = mean_distance(p2, g2, T, J, 2, &keep);
  e.mean_vertex = mean_from_1(e.vertex);
  e.mean_mpjpe = mean_from_1(e.mpjpe);
  e.mean_joint_2d = mean_from_1(e.joint_2d);
  e.mean_joint_2d_visible = mean_from_1(e.joint_2d_visible);
  return e;
}

AnimErrors evaluate_rest_pose(const Tensor& rest_vertices, const Tensor& rest_joints, const AnimGroundTruth& gt,
                              const Camera& cam) {
  const char* where = "anim.evaluate_rest_pose";
  PUP_CHECK(gt.vertices.defined() && gt.vertices.dim() == 3 && gt.joints.defined() && gt.joints.dim() == 3, where,
            "ground truth needs vertices [T, V, 3] and joints [T, J, 3]");
  const int64_t T = gt.vertices.size(0);
  PUP_CHECK(rest_vertices.dim() == 2 && rest_joints.dim() == 2, where, "rest pose: got ", rest_vertices.str(), " and ",
            rest_joints.str(), ", expected [V, 3] and [J, 3]");
  Tensor v = expand(unsqueeze(rest_vertices.to(DType::F64), 0), {T, -1, -1}).contiguous();
  Tensor j = expand(unsqueeze(rest_joints.to(DType::F64), 0), {T, -1, -1}).contiguous();
  return evaluate_animation(v, j, gt, cam);
}

}  // namespace pup::anim
