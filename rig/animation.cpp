#include "rig/animation.h"

#include <cmath>

#include "core/error.h"

namespace pup::rig {

namespace {

using M = std::array<double, 16>;

M to_d(const Mat4& m) {
  M r;
  for (int i = 0; i < 16; ++i) r[size_t(i)] = m[size_t(i)];
  return r;
}
Mat4 to_f(const M& m) {
  Mat4 r;
  for (int i = 0; i < 16; ++i) r[size_t(i)] = float(m[size_t(i)]);
  return r;
}
M mul_d(const M& a, const M& b) {
  M r{};
  for (int c = 0; c < 4; ++c)
    for (int k = 0; k < 4; ++k) {
      double bk = b[size_t(c * 4 + k)];
      if (bk == 0) continue;
      for (int rr = 0; rr < 4; ++rr) r[size_t(c * 4 + rr)] += a[size_t(k * 4 + rr)] * bk;
    }
  return r;
}

Vec3 rest_local(const Skeleton& s, int32_t j) {
  const Vec3& p = s.joints[size_t(j)];
  int32_t par = s.parents[size_t(j)];
  if (par < 0) return p;
  const Vec3& q = s.joints[size_t(par)];
  return {p[0] - q[0], p[1] - q[1], p[2] - q[2]};
}

}  // namespace

Mat4 mat4_identity() { return {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}; }

Mat4 mat4_mul(const Mat4& a, const Mat4& b) { return to_f(mul_d(to_d(a), to_d(b))); }

Mat4 mat4_translation(const Vec3& t) {
  Mat4 m = mat4_identity();
  m[12] = t[0];
  m[13] = t[1];
  m[14] = t[2];
  return m;
}

Mat4 mat4_inverse(const Mat4& mf) {
  // Gauss-Jordan with partial pivoting on the row-major copy; 4x4 is too small to care about speed.
  double a[4][8];
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) {
      a[r][c] = mf[size_t(c * 4 + r)];
      a[r][c + 4] = r == c ? 1.0 : 0.0;
    }
  double scale = 0;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) scale = std::max(scale, std::fabs(a[r][c]));
  PUP_CHECK(scale > 0 && std::isfinite(scale), "mat4_inverse", "matrix is zero or not finite");
  for (int c = 0; c < 4; ++c) {
    int piv = c;
    for (int r = c + 1; r < 4; ++r)
      if (std::fabs(a[r][c]) > std::fabs(a[piv][c])) piv = r;
    PUP_CHECK(std::fabs(a[piv][c]) > 1e-12 * scale, "mat4_inverse", "matrix is singular");
    if (piv != c)
      for (int k = 0; k < 8; ++k) std::swap(a[c][k], a[piv][k]);
    double d = a[c][c];
    for (int k = 0; k < 8; ++k) a[c][k] /= d;
    for (int r = 0; r < 4; ++r) {
      if (r == c || a[r][c] == 0) continue;
      double f = a[r][c];
      for (int k = 0; k < 8; ++k) a[r][k] -= f * a[c][k];
    }
  }
  Mat4 out;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out[size_t(c * 4 + r)] = float(a[r][c + 4]);
  return out;
}

Mat4 compose_trs(const Vec3& t, const Quat& q0, const Vec3& s) {
  Quat q = quat_normalize(q0);
  double x = q[0], y = q[1], z = q[2], w = q[3];
  double r[9] = {1 - 2 * (y * y + z * z), 2 * (x * y + z * w),     2 * (x * z - y * w),
                 2 * (x * y - z * w),     1 - 2 * (x * x + z * z), 2 * (y * z + x * w),
                 2 * (x * z + y * w),     2 * (y * z - x * w),     1 - 2 * (x * x + y * y)};
  // r holds the rotation's columns; scaling multiplies column c by s[c].
  Mat4 m{};
  for (int c = 0; c < 3; ++c)
    for (int rr = 0; rr < 3; ++rr) m[size_t(c * 4 + rr)] = float(r[c * 3 + rr] * s[size_t(c)]);
  m[12] = t[0];
  m[13] = t[1];
  m[14] = t[2];
  m[15] = 1;
  return m;
}

Quat quat_from_matrix(const Mat4& m) {
  // Shepperd's method: pick the largest of w, x, y, z to divide by, for stability.
  double m00 = m[0], m11 = m[5], m22 = m[10];
  double m01 = m[4], m02 = m[8], m10 = m[1], m12 = m[9], m20 = m[2], m21 = m[6];
  double tr = m00 + m11 + m22;
  double x, y, z, w;
  if (tr > 0) {
    double s = std::sqrt(tr + 1.0) * 2;
    w = 0.25 * s;
    x = (m21 - m12) / s;
    y = (m02 - m20) / s;
    z = (m10 - m01) / s;
  } else if (m00 > m11 && m00 > m22) {
    double s = std::sqrt(1.0 + m00 - m11 - m22) * 2;
    w = (m21 - m12) / s;
    x = 0.25 * s;
    y = (m01 + m10) / s;
    z = (m02 + m20) / s;
  } else if (m11 > m22) {
    double s = std::sqrt(1.0 + m11 - m00 - m22) * 2;
    w = (m02 - m20) / s;
    x = (m01 + m10) / s;
    y = 0.25 * s;
    z = (m12 + m21) / s;
  } else {
    double s = std::sqrt(1.0 + m22 - m00 - m11) * 2;
    w = (m10 - m01) / s;
    x = (m02 + m20) / s;
    y = (m12 + m21) / s;
    z = 0.25 * s;
  }
  // One sign convention (w >= 0) so equal rotations compare equal.
  if (w < 0) x = -x, y = -y, z = -z, w = -w;
  return quat_normalize({float(x), float(y), float(z), float(w)});
}

void decompose_trs(const Mat4& m, Vec3* t, Quat* r, Vec3* s) {
  *t = {m[12], m[13], m[14]};
  double col[3][3];
  double sc[3];
  for (int c = 0; c < 3; ++c) {
    double n = 0;
    for (int rr = 0; rr < 3; ++rr) {
      col[c][rr] = m[size_t(c * 4 + rr)];
      n += col[c][rr] * col[c][rr];
    }
    sc[c] = std::sqrt(n);
  }
  double det = col[0][0] * (col[1][1] * col[2][2] - col[2][1] * col[1][2]) -
               col[1][0] * (col[0][1] * col[2][2] - col[2][1] * col[0][2]) +
               col[2][0] * (col[0][1] * col[1][2] - col[1][1] * col[0][2]);
  if (det < 0) sc[0] = -sc[0];
  Mat4 rot = mat4_identity();
  for (int c = 0; c < 3; ++c)
    for (int rr = 0; rr < 3; ++rr)
      rot[size_t(c * 4 + rr)] = sc[c] != 0 ? float(col[c][rr] / sc[c]) : (c == rr ? 1.0f : 0.0f);
  *r = quat_from_matrix(rot);
  *s = {float(sc[0]), float(sc[1]), float(sc[2])};
}

Vec3 transform_point(const Mat4& m, const Vec3& p) {
  Vec3 r;
  for (int i = 0; i < 3; ++i)
    r[size_t(i)] = float(double(m[size_t(i)]) * p[0] + double(m[size_t(4 + i)]) * p[1] +
                         double(m[size_t(8 + i)]) * p[2] + double(m[size_t(12 + i)]));
  return r;
}

Vec3 transform_direction(const Mat4& m, const Vec3& d) {
  Vec3 r;
  for (int i = 0; i < 3; ++i)
    r[size_t(i)] = float(double(m[size_t(i)]) * d[0] + double(m[size_t(4 + i)]) * d[1] +
                         double(m[size_t(8 + i)]) * d[2]);
  return r;
}

Quat quat_normalize(const Quat& q) {
  double n = std::sqrt(double(q[0]) * q[0] + double(q[1]) * q[1] + double(q[2]) * q[2] +
                       double(q[3]) * q[3]);
  if (!(n > 0)) return {0, 0, 0, 1};
  return {float(q[0] / n), float(q[1] / n), float(q[2] / n), float(q[3] / n)};
}

Quat quat_mul(const Quat& a, const Quat& b) {
  double ax = a[0], ay = a[1], az = a[2], aw = a[3], bx = b[0], by = b[1], bz = b[2], bw = b[3];
  return {float(aw * bx + ax * bw + ay * bz - az * by), float(aw * by - ax * bz + ay * bw + az * bx),
          float(aw * bz + ax * by - ay * bx + az * bw), float(aw * bw - ax * bx - ay * by - az * bz)};
}

Quat quat_slerp(const Quat& a, const Quat& b0, float u) {
  double d = double(a[0]) * b0[0] + double(a[1]) * b0[1] + double(a[2]) * b0[2] + double(a[3]) * b0[3];
  double sign = d < 0 ? -1.0 : 1.0;
  d = std::fabs(d);
  double wa, wb;
  if (d > 0.9995) {  // nearly parallel: the sine below would lose all precision
    wa = 1 - u;
    wb = u;
  } else {
    double th = std::acos(std::min(d, 1.0));
    double st = std::sin(th);
    wa = std::sin((1 - u) * th) / st;
    wb = std::sin(u * th) / st;
  }
  wb *= sign;
  return quat_normalize({float(wa * a[0] + wb * b0[0]), float(wa * a[1] + wb * b0[1]),
                         float(wa * a[2] + wb * b0[2]), float(wa * a[3] + wb * b0[3])});
}

AnimationClip rest_clip(const Skeleton& s, const std::vector<float>& times, const std::string& name) {
  AnimationClip c;
  c.name = name;
  c.num_joints = s.num_joints();
  c.times = times;
  size_t n = times.size() * size_t(s.num_joints());
  c.rotations.assign(n, Quat{0, 0, 0, 1});
  c.scales.assign(n, Vec3{1, 1, 1});
  c.translations.resize(n);
  for (int32_t t = 0; t < c.num_frames(); ++t)
    for (int32_t j = 0; j < s.num_joints(); ++j) c.translation(t, j) = rest_local(s, j);
  return c;
}

Vec3 root_offset(const AnimationClip& c, const Skeleton& s, int32_t t) {
  int32_t r = s.root();
  const Vec3& p = c.translation(t, r);
  const Vec3& q = s.joints[size_t(r)];
  return {p[0] - q[0], p[1] - q[1], p[2] - q[2]};
}

Quat root_rotation(const AnimationClip& c, const Skeleton& s, int32_t t) { return c.rotation(t, s.root()); }

void validate(const AnimationClip& c, const Skeleton& s, const std::string& where) {
  PUP_CHECK(c.num_joints == s.num_joints(), where, "clip '", c.name, "' joint count: got ",
            c.num_joints, ", expected ", s.num_joints());
  size_t n = c.times.size() * size_t(c.num_joints);
  PUP_CHECK(!c.times.empty(), where, "clip '", c.name, "' has no frames");
  PUP_CHECK(c.rotations.size() == n && c.translations.size() == n && c.scales.size() == n, where,
            "clip '", c.name, "' sizes: got ", c.rotations.size(), " rotations, ", c.translations.size(),
            " translations, ", c.scales.size(), " scales, expected ", n, " each");
  PUP_CHECK(c.interpolation == "LINEAR" || c.interpolation == "STEP", where, "clip '", c.name,
            "' interpolation: got '", c.interpolation, "', expected LINEAR or STEP");
  for (size_t t = 0; t < c.times.size(); ++t) {
    PUP_CHECK(std::isfinite(c.times[t]) && c.times[t] >= 0, where, "clip '", c.name, "' time ", t,
              ": got ", c.times[t], ", expected a finite value >= 0");
    PUP_CHECK(t == 0 || c.times[t] > c.times[t - 1], where, "clip '", c.name, "' time ", t, ": got ",
              c.times[t], ", expected more than the previous ", c.times[t - 1]);
  }
  for (size_t i = 0; i < n; ++i) {
    double q2 = 0;
    for (int k = 0; k < 4; ++k) {
      PUP_CHECK(std::isfinite(c.rotations[i][size_t(k)]), where, "clip '", c.name, "' rotation ", i,
                " is not finite");
      q2 += double(c.rotations[i][size_t(k)]) * c.rotations[i][size_t(k)];
    }
    PUP_CHECK(std::fabs(std::sqrt(q2) - 1) < 1e-3, where, "clip '", c.name, "' rotation ", i,
              " length: got ", std::sqrt(q2), ", expected 1");
    for (int k = 0; k < 3; ++k)
      PUP_CHECK(std::isfinite(c.translations[i][size_t(k)]) && std::isfinite(c.scales[i][size_t(k)]),
                where, "clip '", c.name, "' translation or scale ", i, " is not finite");
  }
}

std::vector<Mat4> joint_world_transforms(const Skeleton& s, const AnimationClip& c, int32_t t) {
  PUP_CHECK(c.num_joints == s.num_joints() && t >= 0 && t < c.num_frames(), "joint_world_transforms",
            "frame ", t, " of a clip with ", c.num_frames(), " frames and ", c.num_joints,
            " joints, skeleton has ", s.num_joints());
  std::vector<M> w(size_t(s.num_joints()));
  std::vector<Mat4> out(w.size());
  for (int32_t j = 0; j < s.num_joints(); ++j) {
    M local = to_d(compose_trs(c.translation(t, j), c.rotation(t, j), c.scale(t, j)));
    int32_t p = s.parents[size_t(j)];
    w[size_t(j)] = p < 0 ? local : mul_d(w[size_t(p)], local);
    out[size_t(j)] = to_f(w[size_t(j)]);
  }
  return out;
}

std::vector<Mat4> skinning_matrices(const Skeleton& s, const AnimationClip& c, int32_t t) {
  std::vector<Mat4> w = joint_world_transforms(s, c, t);
  for (int32_t j = 0; j < s.num_joints(); ++j) {
    const Vec3& p = s.joints[size_t(j)];
    Mat4& m = w[size_t(j)];
    // m * translate(-p): only the translation column changes.
    for (int r = 0; r < 3; ++r)
      m[size_t(12 + r)] -= m[size_t(r)] * p[0] + m[size_t(4 + r)] * p[1] + m[size_t(8 + r)] * p[2];
  }
  return w;
}

std::vector<Vec3> skin_vertices(const std::vector<Vec3>& rest, const SkinWeights& w,
                                const std::vector<Mat4>& skinning) {
  PUP_CHECK(w.num_vertices == int64_t(rest.size()) && size_t(w.num_joints) == skinning.size(),
            "skin_vertices", "sizes: got ", rest.size(), " vertices, weights ", w.num_vertices, "x",
            w.num_joints, ", ", skinning.size(), " matrices");
  std::vector<Vec3> out(rest.size());
  for (size_t v = 0; v < rest.size(); ++v) {
    double acc[3] = {0, 0, 0}, total = 0;
    for (int32_t j = 0; j < w.num_joints; ++j) {
      float wj = w.at(int64_t(v), j);
      if (wj == 0) continue;
      Vec3 p = transform_point(skinning[size_t(j)], rest[v]);
      for (int k = 0; k < 3; ++k) acc[k] += double(wj) * p[size_t(k)];
      total += wj;
    }
    if (total == 0)
      out[v] = rest[v];
    else
      out[v] = {float(acc[0] / total), float(acc[1] / total), float(acc[2] / total)};
  }
  return out;
}

}  // namespace pup::rig
