#include "anim/result_clip.h"

#include <algorithm>
#include <cmath>

#include "anim/vec_math.h"
#include "core/error.h"

namespace pup::anim {

namespace {

std::vector<int32_t> resolve_order(const Kinematics& kin, const std::vector<int32_t>& order, const char* where) {
  const int32_t J = kin.num_joints();
  if (order.empty()) {
    std::vector<int32_t> id(static_cast<size_t>(J));
    for (int32_t j = 0; j < J; ++j) id[size_t(j)] = j;
    return id;
  }
  PUP_CHECK(int64_t(order.size()) == J, where, "joint order size: got ", order.size(), ", expected ", J);
  std::vector<char> seen(static_cast<size_t>(J), 0);
  for (int32_t o : order) {
    PUP_CHECK(o >= 0 && o < J && !seen[size_t(o)], where, "joint order is not a permutation: got ", o);
    seen[size_t(o)] = 1;
  }
  return order;
}

void normalize4(double* q) {
  double n = std::sqrt(vm::dot4(q, q));
  if (n < 1e-12) {
    q[0] = q[1] = q[2] = 0;
    q[3] = 1;
    return;
  }
  for (int i = 0; i < 4; ++i) q[i] /= n;
}

std::vector<double> frames_of(const Tensor& t, int64_t T, int64_t width, const char* what, const char* where) {
  if (!t.defined()) {
    std::vector<double> v(size_t(T * width), 0.0);
    if (width == 4)
      for (int64_t i = 0; i < T; ++i) v[size_t(i * 4 + 3)] = 1;
    return v;
  }
  PUP_CHECK(t.numel() == T * width, where, what, " size: got ", t.str(), ", expected ", T, " x ", width);
  return t.to_vector<double>();
}

}  // namespace

Normalization bbox_normalization(const std::vector<rig::Vec3>& points) {
  Normalization n;
  if (points.empty()) return n;
  rig::Bounds b = rig::bounds(points);
  double ext = 0;
  for (int i = 0; i < 3; ++i) {
    n.center[size_t(i)] = (double(b.min[size_t(i)]) + double(b.max[size_t(i)])) / 2;
    ext = std::max(ext, double(b.max[size_t(i)]) - double(b.min[size_t(i)]));
  }
  n.scale = ext > 0 ? 1.0 / ext : 1.0;
  return n;
}

rig::AnimationClip result_to_clip(const AnimationResult& result, const Kinematics& kin, const Normalization& n,
                                  double fps, const std::vector<int32_t>& order_in, const std::string& name) {
  const char* where = "anim.result_to_clip";
  PUP_CHECK(result.local_quats.defined() && result.local_quats.dim() == 3, where,
            "local_quats: got ", result.local_quats.defined() ? result.local_quats.str() : "undefined",
            ", expected [T, J, 4]");
  const int64_t T = result.local_quats.size(0);
  const int32_t J = kin.num_joints();
  PUP_CHECK(result.local_quats.size(1) == J && result.local_quats.size(2) == 4, where,
            "local_quats: got ", result.local_quats.str(), ", expected [T, ", J, ", 4]");
  PUP_CHECK(fps > 0, where, "fps: got ", fps, ", expected > 0");
  PUP_CHECK(n.scale > 0, where, "normalisation scale: got ", n.scale, ", expected > 0");
  std::vector<int32_t> order = resolve_order(kin, order_in, where);
  std::vector<double> lq = result.local_quats.to_vector<double>();
  std::vector<double> rq = frames_of(result.root_quats, T, 4, "root_quats", where);
  std::vector<double> rt = frames_of(result.root_trans, T, 3, "root_trans", where);

  rig::AnimationClip c;
  c.name = name;
  c.num_joints = J;
  c.times.resize(size_t(T));
  for (int64_t t = 0; t < T; ++t) c.times[size_t(t)] = float(double(t) / fps);
  c.rotations.resize(size_t(T * J));
  c.translations.resize(size_t(T * J));
  c.scales.assign(size_t(T * J), rig::Vec3{1, 1, 1});
  const double inv = 1.0 / n.scale;
  for (int64_t t = 0; t < T; ++t) {
    for (int32_t i = 0; i < J; ++i) {
      const int32_t j = order[size_t(i)];
      double q[4];
      for (int k = 0; k < 4; ++k) q[k] = lq[size_t((t * J + j) * 4 + k)];
      normalize4(q);
      double tr[3];
      if (j == kin.root) {
        double r[4];
        for (int k = 0; k < 4; ++k) r[k] = rq[size_t(t * 4 + k)];
        normalize4(r);
        double rot[3];
        vm::qrot(r, kin.rest_joints.data() + 3 * j, rot);
        double g[4];
        vm::qmul(r, q, g);
        normalize4(g);
        for (int k = 0; k < 4; ++k) q[k] = g[k];
        for (int k = 0; k < 3; ++k) tr[k] = (rot[k] + rt[size_t(t * 3 + k)]) * inv + n.center[size_t(k)];
      } else {
        for (int k = 0; k < 3; ++k) tr[k] = kin.rest_offsets[size_t(3 * j + k)] * inv;
      }
      // One hemisphere over time keeps glTF's slerp between samples on the short arc.
      if (t > 0) {
        const rig::Quat& prev = c.rotation(int32_t(t - 1), i);
        double d = q[0] * prev[0] + q[1] * prev[1] + q[2] * prev[2] + q[3] * prev[3];
        if (d < 0)
          for (int k = 0; k < 4; ++k) q[k] = -q[k];
      }
      c.rotation(int32_t(t), i) = {float(q[0]), float(q[1]), float(q[2]), float(q[3])};
      c.translation(int32_t(t), i) = {float(tr[0]), float(tr[1]), float(tr[2])};
    }
  }
  return c;
}

rig::Skeleton kinematics_skeleton(const Kinematics& kin, const Normalization& n, const std::vector<int32_t>& order_in,
                                  const std::vector<std::string>& names) {
  const char* where = "anim.kinematics_skeleton";
  const int32_t J = kin.num_joints();
  std::vector<int32_t> order = resolve_order(kin, order_in, where);
  PUP_CHECK(names.empty() || int64_t(names.size()) == J, where, "names: got ", names.size(), ", expected ", J);
  std::vector<int32_t> new_of(static_cast<size_t>(J));
  for (int32_t i = 0; i < J; ++i) new_of[size_t(order[size_t(i)])] = i;
  rig::Skeleton s;
  s.names.resize(size_t(J));
  s.joints.resize(size_t(J));
  s.parents.resize(size_t(J));
  for (int32_t i = 0; i < J; ++i) {
    const int32_t j = order[size_t(i)];
    s.names[size_t(i)] = names.empty() ? "joint_" + std::to_string(j) : names[size_t(j)];
    for (int k = 0; k < 3; ++k)
      s.joints[size_t(i)][size_t(k)] = float(kin.rest_joints[size_t(3 * j + k)] / n.scale + n.center[size_t(k)]);
    const int32_t p = kin.parents[size_t(j)];
    s.parents[size_t(i)] = p < 0 ? -1 : new_of[size_t(p)];
  }
  return s;
}

AnimationResult clip_to_result(const rig::AnimationClip& c, const Kinematics& kin, const Normalization& n,
                               const std::vector<int32_t>& order_in) {
  const char* where = "anim.clip_to_result";
  const int32_t J = kin.num_joints();
  PUP_CHECK(c.num_joints == J, where, "clip joints: got ", c.num_joints, ", expected ", J);
  std::vector<int32_t> order = resolve_order(kin, order_in, where);
  const int64_t T = c.num_frames();
  PUP_CHECK(T > 0, where, "the clip has no frames");
  std::vector<double> lq(size_t(T * J * 4)), rq(size_t(T * 4), 0.0), rt(size_t(T * 3));
  double max_dev = 0;
  for (int64_t t = 0; t < T; ++t) {
    rq[size_t(t * 4 + 3)] = 1;
    for (int32_t i = 0; i < J; ++i) {
      const int32_t j = order[size_t(i)];
      const rig::Quat& q = c.rotation(int32_t(t), i);
      const rig::Vec3& tr = c.translation(int32_t(t), i);
      for (int k = 0; k < 4; ++k) lq[size_t((t * J + j) * 4 + k)] = q[size_t(k)];
      if (j == kin.root) {
        for (int k = 0; k < 3; ++k)
          rt[size_t(t * 3 + k)] =
              (double(tr[size_t(k)]) - n.center[size_t(k)]) * n.scale - kin.rest_joints[size_t(3 * j + k)];
      } else {
        for (int k = 0; k < 3; ++k)
          max_dev = std::max(max_dev, std::abs(double(tr[size_t(k)]) * n.scale - kin.rest_offsets[size_t(3 * j + k)]));
      }
    }
  }
  PUP_CHECK(max_dev < 1e-4, where, "a non-root joint moves off its rest offset: got ", max_dev,
            " (normalised units), expected rotations only below the root");
  AnimationResult r;
  r.local_quats = from_vector<double>(lq, {T, J, 4}, DType::F32);
  r.root_quats = from_vector<double>(rq, {T, 4}, DType::F32);
  r.root_trans = from_vector<double>(rt, {T, 3}, DType::F32);
  return r;
}

}  // namespace pup::anim
