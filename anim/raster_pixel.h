#pragma once
// The per-pixel mathematics of the renderer, shared by the tiled renderer, its slow reference
// twin and the backward pass: PyTorch3D's tests and formulas for one (pixel, face) pair, and the
// SoftPhong shading of one covered pixel, each with its closed-form adjoint. All in double.
#include <algorithm>
#include <cmath>

#include "anim/vec_math.h"

namespace pup::anim::px {

constexpr double kEps = 1e-8;  // PyTorch3D's kEpsilon

// A face in NDC: x, y of its vertices and their view-space depth z.
struct Face {
  double x[3], y[3], z[3];
  double area;   // signed, edge(v0, v1, v2): the culling and zero-area tests
  double denom;  // edge(v2, v0, v1) + eps: what the barycentrics divide by
  double xmin, xmax, ymin, ymax, zmin;
};

inline double edge(double px, double py, double ax, double ay, double bx, double by) {
  return (px - ax) * (by - ay) - (py - ay) * (bx - ax);
}

inline Face make_face(const double* v0, const double* v1, const double* v2) {
  Face f;
  const double* v[3] = {v0, v1, v2};
  for (int k = 0; k < 3; ++k) {
    f.x[k] = v[k][0];
    f.y[k] = v[k][1];
    f.z[k] = v[k][2];
  }
  f.area = edge(f.x[0], f.y[0], f.x[1], f.y[1], f.x[2], f.y[2]);
  f.denom = edge(f.x[2], f.y[2], f.x[0], f.y[0], f.x[1], f.y[1]) + kEps;
  f.xmin = std::min({f.x[0], f.x[1], f.x[2]});
  f.xmax = std::max({f.x[0], f.x[1], f.x[2]});
  f.ymin = std::min({f.y[0], f.y[1], f.y[2]});
  f.ymax = std::max({f.y[0], f.y[1], f.y[2]});
  f.zmin = std::min({f.z[0], f.z[1], f.z[2]});
  return f;
}

struct Options {
  double blur = 0;       // squared NDC distance
  double blur_sqrt = 0;  // the bounding-box margin
  bool perspective = true, clip = false, cull = false;
  double z_clip = 0;     // faces with a vertex nearer than this are dropped
};

// Whether a face takes part at all (independent of the pixel).
inline bool face_usable(const Face& f, const Options& o) {
  if (o.cull && f.area < 0) return false;
  if (f.area <= kEps && f.area >= -kEps) return false;
  if (f.zmin < kEps || f.zmin < o.z_clip) return false;
  return true;
}

struct Hit {
  double b0[3] = {};  // screen-space barycentrics
  double b[3] = {};   // perspective-corrected
  double c[3] = {};   // clipped (the output)
  double pz = 0;      // interpolated view depth
  double dist = 0;    // squared distance to the nearest edge
  double sdist = 0;   // negative inside
  int nearest = 0;    // 0: edge v0v1, 1: v0v2, 2: v1v2
  bool inside = false;
};

inline double point_segment_dist2(double px, double py, double ax, double ay, double bx, double by) {
  const double ex = bx - ax, ey = by - ay, l2 = ex * ex + ey * ey;
  if (l2 <= kEps) return (px - bx) * (px - bx) + (py - by) * (py - by);
  const double t = std::clamp((ex * (px - ax) + ey * (py - ay)) / l2, 0.0, 1.0);
  const double dx = px - (ax + t * ex), dy = py - (ay + t * ey);
  return dx * dx + dy * dy;
}

// PyTorch3D's per-(pixel, face) tests after face_usable: inside the (blurred) bounding box, in
// front of the camera, inside the face or within the blur radius. Fills h when it passes. With
// full = false (the z-test) the edge distance is skipped where it cannot change the decision, so
// dist, sdist and nearest are then only valid for pixels outside the face.
inline bool eval(double px, double py, const Face& f, const Options& o, Hit& h, bool full = true) {
  if (px > f.xmax + o.blur_sqrt || px < f.xmin - o.blur_sqrt || py > f.ymax + o.blur_sqrt ||
      py < f.ymin - o.blur_sqrt)
    return false;
  const double e0 = edge(px, py, f.x[1], f.y[1], f.x[2], f.y[2]);
  const double e1 = edge(px, py, f.x[2], f.y[2], f.x[0], f.y[0]);
  const double e2 = edge(px, py, f.x[0], f.y[0], f.x[1], f.y[1]);
  // Without blur only inside pixels count, and a barycentric is positive exactly when its edge
  // function has the sign of the area (the perspective weights are positive): reject before
  // dividing. The decision is the same as the full computation's.
  if (o.blur <= 0 && (f.denom > 0 ? (e0 <= 0 || e1 <= 0 || e2 <= 0) : (e0 >= 0 || e1 >= 0 || e2 >= 0)))
    return false;
  h.b0[0] = e0 / f.denom;
  h.b0[1] = e1 / f.denom;
  h.b0[2] = e2 / f.denom;
  if (o.perspective) {
    const double t0 = h.b0[0] * f.z[1] * f.z[2], t1 = h.b0[1] * f.z[0] * f.z[2], t2 = h.b0[2] * f.z[0] * f.z[1];
    const double d = std::max(t0 + t1 + t2, kEps);
    h.b[0] = t0 / d, h.b[1] = t1 / d, h.b[2] = t2 / d;
  } else {
    for (int k = 0; k < 3; ++k) h.b[k] = h.b0[k];
  }
  if (o.clip) {
    double w[3], s = 0;
    for (int k = 0; k < 3; ++k) s += (w[k] = std::max(h.b[k], 0.0));
    s = std::max(s, 1e-5);
    for (int k = 0; k < 3; ++k) h.c[k] = w[k] / s;
  } else {
    for (int k = 0; k < 3; ++k) h.c[k] = h.b[k];
  }
  h.pz = h.c[0] * f.z[0] + h.c[1] * f.z[1] + h.c[2] * f.z[2];
  if (h.pz < 0) return false;
  h.inside = h.b[0] > 0 && h.b[1] > 0 && h.b[2] > 0;
  if (!full) {
    if (h.inside) return true;
    if (o.blur <= 0) return false;  // outside, and no blur radius to be within
  }
  const double e01 = point_segment_dist2(px, py, f.x[0], f.y[0], f.x[1], f.y[1]);
  const double e02 = point_segment_dist2(px, py, f.x[0], f.y[0], f.x[2], f.y[2]);
  const double e12 = point_segment_dist2(px, py, f.x[1], f.y[1], f.x[2], f.y[2]);
  h.dist = std::min(std::min(e01, e02), e12);
  h.nearest = (e01 <= e02 && e01 <= e12) ? 0 : (e02 <= e01 && e02 <= e12) ? 1 : 2;
  h.sdist = h.inside ? -h.dist : h.dist;
  return h.inside || h.dist < o.blur;
}

// Adjoint of (pz, c, sdist) of a hit: adds to gv[k] = (d/dx_k, d/dy_k, d/dz_k) of vertex k.
inline void eval_backward(double px, double py, const Face& f, const Options& o, const Hit& h,
                          double g_pz, const double* g_c_in, double g_sdist, double gv[3][3]) {
  const double* x = f.x;
  const double* y = f.y;
  double gc[3];
  for (int k = 0; k < 3; ++k) {
    gc[k] = (g_c_in ? g_c_in[k] : 0.0) + g_pz * f.z[k];
    gv[k][2] += g_pz * h.c[k];
  }
  // Through the barycentrics (skipped when only the distance carries a gradient).
  if (gc[0] != 0 || gc[1] != 0 || gc[2] != 0) {
    double gb[3];
    if (o.clip) {
      double w[3], s = 0;
      for (int k = 0; k < 3; ++k) s += (w[k] = std::max(h.b[k], 0.0));
      const bool sum_clamped = s < 1e-5;
      s = std::max(s, 1e-5);
      double wg = 0;  // sum_k gc_k w_k
      for (int k = 0; k < 3; ++k) wg += gc[k] * w[k];
      for (int k = 0; k < 3; ++k) {
        double d = gc[k] / s - (sum_clamped ? 0.0 : wg / (s * s));
        gb[k] = h.b[k] < 0 ? 0.0 : d;
      }
    } else {
      for (int k = 0; k < 3; ++k) gb[k] = gc[k];
    }
    double gb0[3];
    if (o.perspective) {
      const double* z = f.z;
      const double t[3] = {h.b0[0] * z[1] * z[2], h.b0[1] * z[0] * z[2], h.b0[2] * z[0] * z[1]};
      const double raw = t[0] + t[1] + t[2], d = std::max(raw, kEps);
      const double gd = raw >= kEps ? -(t[0] * gb[0] + t[1] * gb[1] + t[2] * gb[2]) / (d * d) : 0.0;
      double gt[3];
      for (int k = 0; k < 3; ++k) gt[k] = gb[k] / d + gd;
      gb0[0] = gt[0] * z[1] * z[2];
      gb0[1] = gt[1] * z[0] * z[2];
      gb0[2] = gt[2] * z[0] * z[1];
      gv[0][2] += gt[1] * h.b0[1] * z[2] + gt[2] * h.b0[2] * z[1];
      gv[1][2] += gt[0] * h.b0[0] * z[2] + gt[2] * h.b0[2] * z[0];
      gv[2][2] += gt[0] * h.b0[0] * z[1] + gt[1] * h.b0[1] * z[0];
    } else {
      for (int k = 0; k < 3; ++k) gb0[k] = gb[k];
    }
    // b0_k = e_k / A with e_k = edge(p, v_{k+1}, v_{k+2}) and A = edge(v2, v0, v1) + eps.
    const double A = f.denom;
    double gA = 0;
    for (int k = 0; k < 3; ++k) {
      const int a = (k + 1) % 3, b = (k + 2) % 3;
      const double ge = gb0[k] / A;
      gA -= gb0[k] * h.b0[k] / A;
      // d edge(p, a, b)/da = (p.y - b.y, b.x - p.x), /db = (a.y - p.y, p.x - a.x).
      gv[a][0] += ge * (py - y[b]);
      gv[a][1] += ge * (x[b] - px);
      gv[b][0] += ge * (y[a] - py);
      gv[b][1] += ge * (px - x[a]);
    }
    // A = edge(v2, v0, v1): d/dv2 = (v1.y - v0.y, v0.x - v1.x), /dv0 = (v2.y - v1.y, v1.x - v2.x),
    // /dv1 = (v0.y - v2.y, v2.x - v0.x).
    gv[2][0] += gA * (y[1] - y[0]);
    gv[2][1] += gA * (x[0] - x[1]);
    gv[0][0] += gA * (y[2] - y[1]);
    gv[0][1] += gA * (x[1] - x[2]);
    gv[1][0] += gA * (y[0] - y[2]);
    gv[1][1] += gA * (x[2] - x[0]);
  }
  // Squared distance to the nearest edge, at the closest point (its parameter is stationary).
  if (g_sdist != 0) {
    const double gd = h.inside ? -g_sdist : g_sdist;
    static const int ends[3][2] = {{0, 1}, {0, 2}, {1, 2}};
    const int a = ends[h.nearest][0], b = ends[h.nearest][1];
    const double ex = x[b] - x[a], ey = y[b] - y[a], l2 = ex * ex + ey * ey;
    if (l2 <= kEps) {
      gv[b][0] += gd * 2 * (x[b] - px);
      gv[b][1] += gd * 2 * (y[b] - py);
    } else {
      const double t = std::clamp((ex * (px - x[a]) + ey * (py - y[a])) / l2, 0.0, 1.0);
      const double qx = x[a] + t * ex - px, qy = y[a] + t * ey - py;
      gv[a][0] += gd * 2 * (1 - t) * qx;
      gv[a][1] += gd * 2 * (1 - t) * qy;
      gv[b][0] += gd * 2 * t * qx;
      gv[b][1] += gd * 2 * t * qy;
    }
  }
}

// ---- SoftPhong shading of one covered pixel --------------------------------------------------

struct ShadeConst {
  double light[3], cam[3];
  double amb[3], dif[3], spc[3];  // light colour times material colour
  double shininess, sigma, gamma, bg[3], znear, zfar;
};

struct ShadeIn {
  const double* P[3];    // world positions of the face's vertices
  const double* n[3];    // their unit vertex normals
  const double* col[3];  // their colours
  const double* c;       // barycentrics
  double sdist, pz;
};

// Intermediate values the adjoint needs.
struct ShadeState {
  double P[3], N[3], tex[3], L[3], Vw[3], nn[3], ln[3], vn[3], r[3];
  double Nlen, Llen, Vlen, cosA, rv, alpha, spow, color[3], prob, zinv, zmax, E, wn, delta, rgb[3];
};

inline void normalize_eps(const double* v, double* o, double& len) {
  len = std::sqrt(vm::dot3(v, v));
  const double d = std::max(len, 1e-6);
  for (int i = 0; i < 3; ++i) o[i] = v[i] / d;
}

// exp for arguments that are mostly far below the underflow point (libm's slow path), with
// results identical to std::exp there: 0 below -746, where the true value rounds to 0 anyway.
inline double exp_small(double x) { return x < -746 ? 0.0 : std::exp(x); }

// sigmoid(-d / sigma), bit-identical to 1 / (1 + exp(d / sigma)) without libm's overflow and
// underflow paths (below -40 the exponential is lost next to 1, above 710 it is infinite).
inline double sigmoid_neg(double d, double sigma) {
  const double x = d / sigma;
  if (x < -40) return 1.0;
  if (x > 710) return 0.0;
  return 1 / (1 + std::exp(x));
}

// a^e for the Phong exponent: repeated squaring when e is a small whole number (the reference's
// 64 needs six multiplications, and std::pow is slow on the many underflowing small bases).
inline double phong_pow(double a, double e) {
  if (e >= 0 && e <= 1024 && e == std::floor(e)) {
    double r = 1, b = a;
    for (unsigned n = unsigned(e); n; n >>= 1, b *= b)
      if (n & 1) r *= b;
    return r;
  }
  return std::pow(a, e);
}

inline void shade(const ShadeConst& k, const ShadeIn& in, ShadeState& s) {
  for (int i = 0; i < 3; ++i) {
    s.P[i] = in.c[0] * in.P[0][i] + in.c[1] * in.P[1][i] + in.c[2] * in.P[2][i];
    s.N[i] = in.c[0] * in.n[0][i] + in.c[1] * in.n[1][i] + in.c[2] * in.n[2][i];
    s.tex[i] = in.c[0] * in.col[0][i] + in.c[1] * in.col[1][i] + in.c[2] * in.col[2][i];
    s.L[i] = k.light[i] - s.P[i];
    s.Vw[i] = k.cam[i] - s.P[i];
  }
  normalize_eps(s.N, s.nn, s.Nlen);
  normalize_eps(s.L, s.ln, s.Llen);
  normalize_eps(s.Vw, s.vn, s.Vlen);
  s.cosA = vm::dot3(s.nn, s.ln);
  for (int i = 0; i < 3; ++i) s.r[i] = -s.ln[i] + 2 * s.cosA * s.nn[i];
  s.rv = vm::dot3(s.vn, s.r);
  s.alpha = s.cosA > 0 ? std::max(s.rv, 0.0) : 0.0;
  s.spow = phong_pow(s.alpha, k.shininess);
  const double relu_cos = std::max(s.cosA, 0.0);
  for (int i = 0; i < 3; ++i) s.color[i] = (k.amb[i] + k.dif[i] * relu_cos) * s.tex[i] + k.spc[i] * s.spow;
  // softmax_rgb_blend with one face: weight prob exp((zinv - zmax) / gamma) against a background
  // weight clamped at 1e-10, so covered pixels show the face colour up to ~1e-10.
  const double eps = 1e-10;
  s.prob = sigmoid_neg(in.sdist, k.sigma);
  s.zinv = (k.zfar - in.pz) / (k.zfar - k.znear);
  s.zmax = std::max(s.zinv, eps);
  s.E = exp_small((s.zinv - s.zmax) / k.gamma);
  s.wn = s.prob * s.E;
  s.delta = std::max(exp_small((eps - s.zmax) / k.gamma), eps);
  for (int i = 0; i < 3; ++i) s.rgb[i] = (s.wn * s.color[i] + s.delta * k.bg[i]) / (s.wn + s.delta);
}

inline void normalize_eps_backward(const double* n, double len, const double* gn, double* gv) {
  if (len < 1e-6) {
    for (int i = 0; i < 3; ++i) gv[i] = gn[i] / 1e-6;
    return;
  }
  const double d = vm::dot3(n, gn);
  for (int i = 0; i < 3; ++i) gv[i] = (gn[i] - n[i] * d) / len;
}

// Adjoint of rgb: adds into gP[k], gn[k], gcol[k] (may be null) and gc, and returns the
// gradients of sdist and pz through the blending.
inline void shade_backward(const ShadeConst& k, const ShadeIn& in, const ShadeState& s, const double* g_rgb,
                           double gP[3][3], double gn[3][3], double (*gcol)[3], double gc[3],
                           double& g_sdist, double& g_pz) {
  const double eps = 1e-10, den = s.wn + s.delta;
  double g_color[3], g_wn = 0, g_delta = 0;
  for (int i = 0; i < 3; ++i) {
    g_color[i] = g_rgb[i] * s.wn / den;
    g_wn += g_rgb[i] * (s.color[i] - s.rgb[i]) / den;
    g_delta += g_rgb[i] * (k.bg[i] - s.rgb[i]) / den;
  }
  const double g_prob = g_wn * s.E;
  double g_zinv = g_wn * s.prob * s.E / k.gamma, g_zmax = -g_wn * s.prob * s.E / k.gamma;
  const double ex = exp_small((eps - s.zmax) / k.gamma);
  if (ex >= eps) g_zmax -= g_delta * ex / k.gamma;
  if (s.zinv >= eps) g_zinv += g_zmax;
  g_pz = -g_zinv / (k.zfar - k.znear);
  g_sdist = -g_prob * s.prob * (1 - s.prob) / k.sigma;

  const double relu_cos = std::max(s.cosA, 0.0);
  double g_tex[3], g_relu = 0, g_spow = 0;
  for (int i = 0; i < 3; ++i) {
    g_tex[i] = g_color[i] * (k.amb[i] + k.dif[i] * relu_cos);
    g_relu += g_color[i] * k.dif[i] * s.tex[i];
    g_spow += g_color[i] * k.spc[i];
  }
  double g_cos = s.cosA > 0 ? g_relu : 0.0;
  const double g_alpha = s.alpha > 0 ? g_spow * k.shininess * phong_pow(s.alpha, k.shininess - 1) : 0.0;
  const double g_rv = (s.cosA > 0 && s.rv > 0) ? g_alpha : 0.0;
  double g_vn[3], g_ln[3], g_nn[3];
  const double g_rnn = 2 * (g_rv * vm::dot3(s.vn, s.nn));  // g_r . nn with g_r = g_rv vn
  g_cos += g_rnn;
  for (int i = 0; i < 3; ++i) {
    const double g_r = g_rv * s.vn[i];
    g_vn[i] = g_rv * s.r[i];
    g_ln[i] = -g_r;
    g_nn[i] = 2 * s.cosA * g_r;
  }
  for (int i = 0; i < 3; ++i) {
    g_nn[i] += g_cos * s.ln[i];
    g_ln[i] += g_cos * s.nn[i];
  }
  double g_N[3], g_L[3], g_V[3], g_Pw[3];
  normalize_eps_backward(s.nn, s.Nlen, g_nn, g_N);
  normalize_eps_backward(s.ln, s.Llen, g_ln, g_L);
  normalize_eps_backward(s.vn, s.Vlen, g_vn, g_V);
  for (int i = 0; i < 3; ++i) g_Pw[i] = -g_L[i] - g_V[i];
  for (int v = 0; v < 3; ++v) {
    const double cv = in.c[v];
    for (int i = 0; i < 3; ++i) {
      gP[v][i] += cv * g_Pw[i];
      gn[v][i] += cv * g_N[i];
      if (gcol) gcol[v][i] += cv * g_tex[i];
    }
    gc[v] += vm::dot3(in.P[v], g_Pw) + vm::dot3(in.n[v], g_N) + vm::dot3(in.col[v], g_tex);
  }
}

}  // namespace pup::anim::px
