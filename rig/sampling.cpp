#include "rig/sampling.h"

#include <algorithm>
#include <cmath>

#include "core/dtype.h"
#include "core/error.h"

namespace pup::rig {

namespace {

Vec3d cross_of(const std::vector<Vec3>& x, const Tri& t) {
  const Vec3 &a = x[size_t(t[0])], &b = x[size_t(t[1])], &c = x[size_t(t[2])];
  double u[3], v[3];
  for (int k = 0; k < 3; ++k) {
    u[k] = double(b[size_t(k)]) - double(a[size_t(k)]);
    v[k] = double(c[size_t(k)]) - double(a[size_t(k)]);
  }
  return {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
}

double norm(const Vec3d& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

void check_indices(const std::vector<Vec3>& x, const std::vector<Tri>& tris, const char* where) {
  for (size_t f = 0; f < tris.size(); ++f)
    for (int c = 0; c < 3; ++c)
      PUP_CHECK(tris[f][size_t(c)] >= 0 && size_t(tris[f][size_t(c)]) < x.size(), where, "triangle ", f,
                " vertex index: got ", tris[f][size_t(c)], ", expected in [0, ", x.size(), ")");
}

// NumPy's float16 loops: both operands widened to float, one float op, rounded back to half.
inline float h(float v) { return f16_to_f32(f32_to_f16(v)); }

}  // namespace

std::vector<Vec3d> face_normals(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles) {
  check_indices(positions, triangles, "face_normals");
  std::vector<Vec3d> n(triangles.size());
#pragma omp parallel for schedule(static) if (triangles.size() > 65536)
  for (int64_t f = 0; f < int64_t(triangles.size()); ++f) {
    Vec3d c = cross_of(positions, triangles[size_t(f)]);
    double l = norm(c);
    n[size_t(f)] = l > 0 && std::isfinite(l) ? Vec3d{c[0] / l, c[1] / l, c[2] / l} : Vec3d{0, 0, 0};
  }
  return n;
}

SurfaceSamples sample_surface(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles, int64_t count,
                              Generator& gen) {
  PUP_CHECK(count >= 0, "sample_surface", "sample count: got ", count, ", expected >= 0");
  PUP_CHECK(!triangles.empty(), "sample_surface", "triangle count: got 0, expected > 0");
  std::vector<Vec3d> normals = face_normals(positions, triangles);
  // Cumulative doubled areas, summed in a fixed order; degenerate faces add nothing, so the
  // upper-bound search below can never land on them.
  std::vector<double> cum(triangles.size());
  double total = 0;
  int64_t last_positive = -1;
  for (size_t f = 0; f < triangles.size(); ++f) {
    double a = normals[f][0] == 0 && normals[f][1] == 0 && normals[f][2] == 0 ? 0.0 : norm(cross_of(positions, triangles[f]));
    total += a;
    cum[f] = total;
    if (a > 0) last_positive = int64_t(f);
  }
  PUP_CHECK(total > 0 && std::isfinite(total), "sample_surface", "surface area: got ", total / 2,
            ", expected a positive finite area");
  SurfaceSamples s;
  s.points.resize(size_t(count));
  s.normals.resize(size_t(count));
  s.faces.resize(size_t(count));
  const uint64_t base = gen.advance(3 * uint64_t(count));
#pragma omp parallel for schedule(static) if (count > 4096)
  for (int64_t i = 0; i < count; ++i) {
    double pick = gen.uniform01(base + 3 * uint64_t(i)) * total;
    int64_t f = int64_t(std::upper_bound(cum.begin(), cum.end(), pick) - cum.begin());
    if (f >= int64_t(cum.size())) f = last_positive;  // pick rounded up to the total
    double u = gen.uniform01(base + 3 * uint64_t(i) + 1), v = gen.uniform01(base + 3 * uint64_t(i) + 2);
    if (u + v > 1) {  // fold the unit square onto the triangle
      u = 1 - u;
      v = 1 - v;
    }
    const Tri& t = triangles[size_t(f)];
    const Vec3 &a = positions[size_t(t[0])], &b = positions[size_t(t[1])], &c = positions[size_t(t[2])];
    Vec3d p;
    for (int k = 0; k < 3; ++k)
      p[size_t(k)] = double(a[size_t(k)]) + u * (double(b[size_t(k)]) - double(a[size_t(k)])) +
                     v * (double(c[size_t(k)]) - double(a[size_t(k)]));
    s.points[size_t(i)] = p;
    s.normals[size_t(i)] = normals[size_t(f)];
    s.faces[size_t(i)] = int32_t(f);
  }
  return s;
}

double round_to_f16(double x) {
  if (std::isnan(x)) return x;
  double a = std::fabs(x);
  double r;
  if (a >= 65520.0) {
    r = INFINITY;  // at or past the midpoint above the largest half, 65504
  } else if (a < 0x1p-14) {
    r = std::nearbyint(a * 0x1p24) * 0x1p-24;  // subnormal steps of 2^-24, ties to even
  } else {
    int e;
    double f = std::frexp(a, &e);  // a = f * 2^e, f in [0.5, 1)
    r = std::ldexp(std::nearbyint(std::ldexp(f, 11)), e - 11);  // 11 significant bits, ties to even
    if (r > 65504.0) r = INFINITY;
  }
  return std::signbit(x) ? -r : r;
}

Affine unit_cube_f16(std::vector<Vec3d>& points, double s) {
  PUP_CHECK(!points.empty(), "unit_cube_f16", "point count: got 0, expected > 0");
  Affine t;
  for (int a = 0; a < 3; ++a) {
    float lo = float(points[0][size_t(a)]), hi = lo;
    for (const Vec3d& p : points) {
      lo = std::min(lo, float(p[size_t(a)]));
      hi = std::max(hi, float(p[size_t(a)]));
    }
    t.center[size_t(a)] = h(h(hi + lo) / 2.0f);
  }
  float m = 0;
  for (Vec3d& p : points)
    for (int a = 0; a < 3; ++a) {
      float v = h(float(p[size_t(a)]) - float(t.center[size_t(a)]));
      p[size_t(a)] = v;
      m = std::max(m, std::fabs(v));
    }
  PUP_CHECK(m > 0 && std::isfinite(m), "unit_cube_f16", "point spread: got ", m, ", expected a positive finite extent");
  // Python float / float16 scalar promotes to double; the in-place multiply then runs the half
  // loop, which takes the scale as a half.
  double scale = 1.0 / double(m) * s;
  float scale16 = float(round_to_f16(scale));
  for (Vec3d& p : points)
    for (int a = 0; a < 3; ++a) p[size_t(a)] = h(float(p[size_t(a)]) * scale16);
  t.scale = double(float(scale));
  return t;
}

}  // namespace pup::rig
