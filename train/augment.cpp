#include "train/augment.h"

#include <algorithm>
#include <cmath>

#include "rig/animation.h"

namespace pup::train {

namespace {

constexpr double kPi = 3.14159265358979323846;

double draw(Generator& g) { return g.uniform01(g.advance(1)); }

using M3 = std::array<double, 9>;  // row-major

M3 axis_angle(const rig::Vec3d& axis, double a) {
  const double c = std::cos(a), s = std::sin(a), t = 1 - c;
  const double x = axis[0], y = axis[1], z = axis[2];
  return {t * x * x + c,     t * x * y - s * z, t * x * z + s * y,
          t * x * y + s * z, t * y * y + c,     t * y * z - s * x,
          t * x * z - s * y, t * y * z + s * x, t * z * z + c};
}

rig::Vec3d mul(const M3& m, const rig::Vec3d& v) {
  return {m[0] * v[0] + m[1] * v[1] + m[2] * v[2], m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
          m[6] * v[0] + m[7] * v[1] + m[8] * v[2]};
}

rig::Vec3d unit_sphere(Generator& g) {
  const double z = 2 * draw(g) - 1, phi = 2 * kPi * draw(g), r = std::sqrt(std::max(0.0, 1 - z * z));
  return {r * std::cos(phi), r * std::sin(phi), z};
}

rig::Quat quat_of(const rig::Vec3d& axis, double a) {
  const double s = std::sin(a / 2);
  return {float(axis[0] * s), float(axis[1] * s), float(axis[2] * s), float(std::cos(a / 2))};
}

// LBS with the blended matrix sum_j w_j S_j applied to p (and its linear part to n).
// p and n are taken by value: callers transform in place (po aliases p).
void blend(const std::vector<rig::Mat4>& S, const float* w, int64_t J, const rig::Vec3d p, const rig::Vec3d n,
           rig::Vec3d* po, rig::Vec3d* no) {
  std::array<double, 16> m{};
  double tw = 0;
  for (int64_t j = 0; j < J; ++j) {
    if (w[j] == 0) continue;
    tw += w[j];
    for (int k = 0; k < 16; ++k) m[size_t(k)] += double(w[j]) * S[size_t(j)][size_t(k)];
  }
  if (tw == 0) {
    *po = p;
    *no = n;
    return;
  }
  // Column-major: element (r, c) at [c * 4 + r].
  for (int r = 0; r < 3; ++r) {
    (*po)[size_t(r)] = m[size_t(r)] * p[0] + m[size_t(4 + r)] * p[1] + m[size_t(8 + r)] * p[2] + m[size_t(12 + r)];
    (*no)[size_t(r)] = m[size_t(r)] * n[0] + m[size_t(4 + r)] * n[1] + m[size_t(8 + r)] * n[2];
  }
  double l = std::sqrt((*no)[0] * (*no)[0] + (*no)[1] * (*no)[1] + (*no)[2] * (*no)[2]);
  if (l > 0)
    for (double& x : *no) x /= l;
}

std::vector<rig::Vec3d> rows3(const Tensor& t) {
  std::vector<float> v = t.to_vector<float>();
  std::vector<rig::Vec3d> r(v.size() / 3);
  for (size_t i = 0; i < r.size(); ++i) r[i] = {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
  return r;
}

}  // namespace

AugmentOptions augment_options_from(const FlatConfig& c, const AugmentOptions& b) {
  AugmentOptions o;
  o.pose_prob = config_double(c, "pose_prob", b.pose_prob);
  o.joint_prob = config_double(c, "joint_prob", b.joint_prob);
  o.max_angle_deg = config_double(c, "max_angle_deg", b.max_angle_deg);
  o.rotate_deg = config_double(c, "rotate_deg", b.rotate_deg);
  o.scale_min = config_double(c, "scale_min", b.scale_min);
  o.scale_max = config_double(c, "scale_max", b.scale_max);
  o.shift = config_double(c, "shift", b.shift);
  return o;
}

AugmentOptions no_augmentation() {
  AugmentOptions o;
  o.pose_prob = 0;
  return o;
}

uint64_t sample_seed(uint64_t seed, int64_t step, int64_t micro, int64_t slot) {
  uint64_t h = seed * 0x9E3779B97F4A7C15ull;
  for (uint64_t v : {uint64_t(step), uint64_t(micro), uint64_t(slot)}) {
    h ^= v + 0x9E3779B97F4A7C15ull + (h << 6) + (h >> 2);
    h *= 0xBF58476D1CE4E5B9ull;
  }
  return h;
}

AugmentedSample augment(const PreparedSample& s, const AugmentOptions& o, Generator& gen) {
  AugmentedSample r;
  r.points = rows3(s.points);
  r.normals = rows3(s.normals);
  r.vertices = rows3(s.vertices);
  r.joints = rows3(s.joints);
  const int64_t J = s.num_joints();

  // Draws happen in a fixed order whatever is enabled, so toggling one option does not reshuffle
  // the others.
  const bool pose = draw(gen) < o.pose_prob;
  std::vector<rig::Quat> rot(size_t(J), rig::Quat{0, 0, 0, 1});
  bool any = false;
  for (int64_t j = 0; j < J; ++j) {
    const bool turn = draw(gen) < o.joint_prob;
    const rig::Vec3d axis = unit_sphere(gen);
    const double a = (2 * draw(gen) - 1) * o.max_angle_deg * kPi / 180;
    if (pose && turn) {
      rot[size_t(j)] = quat_of(axis, a);
      any = true;
    }
  }
  const double yaw = (2 * draw(gen) - 1) * o.rotate_deg * kPi / 180;
  const double scale = o.scale_min + (o.scale_max - o.scale_min) * draw(gen);
  rig::Vec3d shift;
  for (double& x : shift) x = (2 * draw(gen) - 1) * o.shift;

  if (any) {
    rig::Skeleton sk = s.skeleton();
    rig::AnimationClip c = rig::rest_clip(sk, {0.f}, "augment");
    for (int64_t j = 0; j < J; ++j) c.rotation(0, int32_t(j)) = rot[size_t(j)];
    std::vector<rig::Mat4> S = rig::skinning_matrices(sk, c, 0);
    std::vector<rig::Mat4> W = rig::joint_world_transforms(sk, c, 0);
    const float* pw = s.point_weights.data<float>();
    const int64_t K = int64_t(r.points.size());
#pragma omp parallel for schedule(static) if (K > 4096)
    for (int64_t i = 0; i < K; ++i)
      blend(S, pw + i * J, J, r.points[size_t(i)], r.normals[size_t(i)], &r.points[size_t(i)], &r.normals[size_t(i)]);
    const float* vw = s.vertex_weights.data<float>();
    for (size_t v = 0; v < r.vertices.size(); ++v) {
      rig::Vec3d dummy{0, 0, 1};
      blend(S, vw + int64_t(v) * J, J, r.vertices[v], dummy, &r.vertices[v], &dummy);
    }
    for (int64_t j = 0; j < J; ++j)
      r.joints[size_t(j)] = {W[size_t(j)][12], W[size_t(j)][13], W[size_t(j)][14]};
    r.posed = true;
  }

  if (yaw != 0 || scale != 1 || shift[0] != 0 || shift[1] != 0 || shift[2] != 0) {
    rig::Vec3d lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
    for (const rig::Vec3d& p : r.vertices)
      for (int k = 0; k < 3; ++k) {
        lo[size_t(k)] = std::min(lo[size_t(k)], p[size_t(k)]);
        hi[size_t(k)] = std::max(hi[size_t(k)], p[size_t(k)]);
      }
    const double extent = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-12});
    const M3 R = axis_angle({0, 1, 0}, yaw);
    auto tf = [&](rig::Vec3d& p) {
      rig::Vec3d q = mul(R, p);
      for (int k = 0; k < 3; ++k) p[size_t(k)] = q[size_t(k)] * scale + shift[size_t(k)] * extent;
    };
    for (auto& p : r.points) tf(p);
    for (auto& p : r.vertices) tf(p);
    for (auto& p : r.joints) tf(p);
    for (auto& n : r.normals) n = mul(R, n);
  }
  return r;
}

}  // namespace pup::train
