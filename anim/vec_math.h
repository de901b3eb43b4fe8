#pragma once
// Small fixed-size algebra in double shared by the fused animation kernels: 3-vectors,
// quaternions (x, y, z, w) and row-major 3x3 matrices, each with the adjoint its kernel needs.
#include <algorithm>
#include <cmath>

namespace pup::anim::vm {

inline double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline double dot4(const double* a, const double* b) { return dot3(a, b) + a[3] * b[3]; }
inline void cross(const double* a, const double* b, double* o) {
  double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
  o[0] = x;
  o[1] = y;
  o[2] = z;
}

// Hamilton product a b (b applied first).
inline void qmul(const double* a, const double* b, double* o) {
  double c[3];
  cross(a, b, c);
  double r[4] = {a[3] * b[0] + b[3] * a[0] + c[0], a[3] * b[1] + b[3] * a[1] + c[1],
                 a[3] * b[2] + b[3] * a[2] + c[2], a[3] * b[3] - dot3(a, b)};
  for (int i = 0; i < 4; ++i) o[i] = r[i];
}
inline void qconj(const double* a, double* o) {
  o[0] = -a[0];
  o[1] = -a[1];
  o[2] = -a[2];
  o[3] = a[3];
}
// Adjoints of o = a b given go: ga += go conj(b), gb += conj(a) go (the product is bilinear).
inline void qmul_backward(const double* a, const double* b, const double* go, double* ga, double* gb) {
  double cb[4], ca[4], t[4];
  qconj(b, cb);
  qconj(a, ca);
  if (ga) {
    qmul(go, cb, t);
    for (int i = 0; i < 4; ++i) ga[i] += t[i];
  }
  if (gb) {
    qmul(ca, go, t);
    for (int i = 0; i < 4; ++i) gb[i] += t[i];
  }
}

// The reference rotation formula v + 2w (u x v) + 2 u x (u x v), exact for unit q only.
inline void qrot(const double* q, const double* v, double* o) {
  double t[3], ut[3];
  cross(q, v, t);
  cross(q, t, ut);
  for (int i = 0; i < 3; ++i) o[i] = v[i] + 2 * q[3] * t[i] + 2 * ut[i];
}
// gq += d(g . qrot(q, v))/dq; gv (optional) += d/dv.
inline void qrot_backward(const double* q, const double* v, const double* g, double* gq, double* gv) {
  double w = q[3], t[3], vg[3];
  cross(q, v, t);
  cross(v, g, vg);
  double uv = dot3(q, v), ug = dot3(q, g), vdg = dot3(v, g);
  for (int i = 0; i < 3; ++i) gq[i] += 2 * w * vg[i] + 2 * (g[i] * uv + v[i] * ug - 2 * q[i] * vdg);
  gq[3] += 2 * dot3(t, g);
  if (gv) {
    double gu[3], guu[3];
    cross(g, q, gu);
    cross(gu, q, guu);
    for (int i = 0; i < 3; ++i) gv[i] += g[i] + 2 * w * gu[i] + 2 * guu[i];
  }
}

// Rotation matrix (row-major, column vectors) of q / max(|q|, eps), the reference
// quat_to_rotation_matrix.
inline void qmatrix(const double* q, double* R, double eps = 1e-8) {
  double len = std::max(std::sqrt(dot4(q, q)), eps);
  double x = q[0] / len, y = q[1] / len, z = q[2] / len, w = q[3] / len;
  R[0] = 1 - 2 * (y * y + z * z);
  R[1] = 2 * (x * y - z * w);
  R[2] = 2 * (x * z + y * w);
  R[3] = 2 * (x * y + z * w);
  R[4] = 1 - 2 * (x * x + z * z);
  R[5] = 2 * (y * z - x * w);
  R[6] = 2 * (x * z - y * w);
  R[7] = 2 * (y * z + x * w);
  R[8] = 1 - 2 * (x * x + y * y);
}
// gq += d(sum G . qmatrix(q))/dq, through the normalisation (gradient g/eps where it clamps).
inline void qmatrix_backward(const double* q, const double* G, double* gq, double eps = 1e-8) {
  double raw = std::sqrt(dot4(q, q)), len = std::max(raw, eps);
  double x = q[0] / len, y = q[1] / len, z = q[2] / len, w = q[3] / len;
  double gn[4];
  gn[0] = 2 * (y * (G[1] + G[3]) + z * (G[2] + G[6]) + w * (G[7] - G[5])) - 4 * x * (G[4] + G[8]);
  gn[1] = 2 * (x * (G[1] + G[3]) + z * (G[5] + G[7]) + w * (G[2] - G[6])) - 4 * y * (G[0] + G[8]);
  gn[2] = 2 * (x * (G[2] + G[6]) + y * (G[5] + G[7]) + w * (G[3] - G[1])) - 4 * z * (G[0] + G[4]);
  gn[3] = 2 * (z * (G[3] - G[1]) + y * (G[2] - G[6]) + x * (G[7] - G[5]));
  if (raw <= eps) {
    for (int i = 0; i < 4; ++i) gq[i] += gn[i] / eps;
    return;
  }
  double n[4] = {x, y, z, w};
  double ng = dot4(n, gn);
  for (int i = 0; i < 4; ++i) gq[i] += (gn[i] - n[i] * ng) / raw;
}

// Row-major 3x3 helpers.
inline void mat3_mul(const double* A, const double* B, double* C) {
  double r[9];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r[i * 3 + j] = A[i * 3] * B[j] + A[i * 3 + 1] * B[3 + j] + A[i * 3 + 2] * B[6 + j];
  for (int i = 0; i < 9; ++i) C[i] = r[i];
}
inline void mat3_vec(const double* A, const double* v, double* o) {
  double r[3] = {dot3(A, v), dot3(A + 3, v), dot3(A + 6, v)};
  o[0] = r[0];
  o[1] = r[1];
  o[2] = r[2];
}
inline void mat3_tvec(const double* A, const double* v, double* o) {  // A^T v
  double r[3];
  for (int j = 0; j < 3; ++j) r[j] = A[j] * v[0] + A[3 + j] * v[1] + A[6 + j] * v[2];
  o[0] = r[0];
  o[1] = r[1];
  o[2] = r[2];
}

}  // namespace pup::anim::vm
