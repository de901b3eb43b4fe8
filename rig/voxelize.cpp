#include "rig/voxelize.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"

namespace pup::rig {

namespace {

Vec3d sub(const Vec3d& a, const Vec3d& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3d cross(const Vec3d& a, const Vec3d& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot(const Vec3d& a, const Vec3d& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

// True when the projections of the triangle and of the box on `axis` are disjoint.
bool separated(const Vec3d& axis, const Vec3d& v0, const Vec3d& v1, const Vec3d& v2, double hs) {
  double p0 = dot(axis, v0), p1 = dot(axis, v1), p2 = dot(axis, v2);
  double r = hs * (std::abs(axis[0]) + std::abs(axis[1]) + std::abs(axis[2]));
  double lo = std::min({p0, p1, p2}), hi = std::max({p0, p1, p2});
  return lo > r || hi < -r;
}

constexpr double kFar = 1e20;

// Lower envelope of parabolas along one line (Felzenszwalb & Huttenlocher), in place via scratch.
void edt_line(const double* f, int n, double* d, int* v, double* z) {
  int k = 0;
  v[0] = 0;
  z[0] = -std::numeric_limits<double>::infinity();
  z[1] = std::numeric_limits<double>::infinity();
  for (int q = 1; q < n; ++q) {
    auto meet = [&](int p) { return ((f[q] + double(q) * q) - (f[p] + double(p) * p)) / (2.0 * (q - p)); };
    double s = meet(v[k]);
    while (s <= z[k]) {  // terminates at k = 0, where z is -inf
      --k;
      s = meet(v[k]);
    }
    ++k;
    v[k] = q;
    z[k] = s;
    z[k + 1] = std::numeric_limits<double>::infinity();
  }
  k = 0;
  for (int q = 0; q < n; ++q) {
    while (z[k + 1] < q) ++k;
    double dq = double(q - v[k]);
    d[q] = dq * dq + f[v[k]];
  }
}

}  // namespace

int64_t VoxelGrid::count() const {
  int64_t c = 0;
  for (uint8_t x : v) c += x != 0;
  return c;
}

bool triangle_box_overlap(const Vec3d& c, double hs, const Vec3d& a, const Vec3d& b, const Vec3d& d) {
  // A hair of slack so triangles lying exactly on a voxel face mark both sides consistently.
  hs *= 1.0 + 1e-9;
  Vec3d v0 = sub(a, c), v1 = sub(b, c), v2 = sub(d, c);
  for (int k = 0; k < 3; ++k) {
    double lo = std::min({v0[size_t(k)], v1[size_t(k)], v2[size_t(k)]});
    double hi = std::max({v0[size_t(k)], v1[size_t(k)], v2[size_t(k)]});
    if (lo > hs || hi < -hs) return false;
  }
  Vec3d e[3] = {sub(v1, v0), sub(v2, v1), sub(v0, v2)};
  for (int k = 0; k < 3; ++k) {
    Vec3d u{0, 0, 0};
    u[size_t(k)] = 1;
    for (const Vec3d& ei : e)
      if (separated(cross(u, ei), v0, v1, v2, hs)) return false;
  }
  Vec3d n = cross(e[0], e[1]);
  return !separated(n, v0, v1, v2, hs);
}

VoxelGrid voxelize_surface(const std::vector<Vec3d>& positions, const std::vector<Tri>& triangles,
                           const Vec3d& origin, double h, std::array<int32_t, 3> dims) {
  PUP_CHECK(h > 0 && dims[0] > 0 && dims[1] > 0 && dims[2] > 0, "voxelize_surface", "bad grid: h ", h, ", dims ",
            dims[0], "x", dims[1], "x", dims[2]);
  VoxelGrid g;
  g.dims = dims;
  g.origin = origin;
  g.h = h;
  g.v.assign(size_t(g.size()), 0);
  const int64_t nv = int64_t(positions.size());
  for (size_t f = 0; f < triangles.size(); ++f) {
    const Tri& t = triangles[f];
    PUP_CHECK(t[0] >= 0 && t[1] >= 0 && t[2] >= 0 && t[0] < nv && t[1] < nv && t[2] < nv, "voxelize_surface",
              "triangle ", f, " has an index out of range: got ", t[0], ", ", t[1], ", ", t[2], ", expected < ", nv);
    const Vec3d& a = positions[size_t(t[0])];
    const Vec3d& b = positions[size_t(t[1])];
    const Vec3d& c = positions[size_t(t[2])];
    std::array<int32_t, 3> lo{}, hi{};
    for (int k = 0; k < 3; ++k) {
      double mn = std::min({a[size_t(k)], b[size_t(k)], c[size_t(k)]}), mx = std::max({a[size_t(k)], b[size_t(k)], c[size_t(k)]});
      lo[size_t(k)] = std::max(0, int32_t(std::floor((mn - origin[size_t(k)]) / h)) - 1);
      hi[size_t(k)] = std::min(dims[size_t(k)] - 1, int32_t(std::floor((mx - origin[size_t(k)]) / h)) + 1);
    }
    for (int32_t i = lo[0]; i <= hi[0]; ++i)
      for (int32_t j = lo[1]; j <= hi[1]; ++j)
        for (int32_t k = lo[2]; k <= hi[2]; ++k) {
          int64_t idx = g.index(i, j, k);
          if (g.v[size_t(idx)]) continue;
          if (triangle_box_overlap(g.center(i, j, k), h / 2, a, b, c)) g.v[size_t(idx)] = 1;
        }
  }
  return g;
}

VoxelGrid dilate(const VoxelGrid& g) {
  VoxelGrid out = g;
  const auto& d = g.dims;
#pragma omp parallel for schedule(static)
  for (int32_t i = 0; i < d[0]; ++i)
    for (int32_t j = 0; j < d[1]; ++j)
      for (int32_t k = 0; k < d[2]; ++k) {
        if (g.v[size_t(g.index(i, j, k))]) continue;
        bool any = false;
        for (int di = -1; di <= 1 && !any; ++di)
          for (int dj = -1; dj <= 1 && !any; ++dj)
            for (int dk = -1; dk <= 1 && !any; ++dk)
              if (g.inside(i + di, j + dj, k + dk) && g.v[size_t(g.index(i + di, j + dj, k + dk))]) any = true;
        if (any) out.v[size_t(g.index(i, j, k))] = 1;
      }
  return out;
}

VoxelGrid solid_from_shell(const VoxelGrid& shell, int close_iterations) {
  VoxelGrid blocked = shell;
  for (int it = 0; it < close_iterations; ++it) blocked = dilate(blocked);
  const auto& d = shell.dims;
  std::vector<uint8_t> outside(size_t(shell.size()), 0);
  std::vector<int64_t> queue;
  for (int32_t i = 0; i < d[0]; ++i)
    for (int32_t j = 0; j < d[1]; ++j)
      for (int32_t k = 0; k < d[2]; ++k) {
        bool border = i == 0 || j == 0 || k == 0 || i == d[0] - 1 || j == d[1] - 1 || k == d[2] - 1;
        int64_t idx = shell.index(i, j, k);
        if (border && !blocked.v[size_t(idx)]) {
          outside[size_t(idx)] = 1;
          queue.push_back(idx);
        }
      }
  static const int off[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  for (size_t q = 0; q < queue.size(); ++q) {
    auto c = shell.coords(queue[q]);
    for (const auto& o : off) {
      int32_t i = c[0] + o[0], j = c[1] + o[1], k = c[2] + o[2];
      if (!shell.inside(i, j, k)) continue;
      int64_t idx = shell.index(i, j, k);
      if (outside[size_t(idx)] || blocked.v[size_t(idx)]) continue;
      outside[size_t(idx)] = 1;
      queue.push_back(idx);
    }
  }
  // Grow the exterior back over the dilation, never into the shell, so the solid hugs the surface.
  for (int it = 0; it < close_iterations; ++it) {
    VoxelGrid ext;
    ext.dims = d;
    ext.v = outside;
    VoxelGrid grown = dilate(ext);
    for (size_t x = 0; x < outside.size(); ++x)
      if (grown.v[x] && !shell.v[x]) outside[x] = 1;
  }
  VoxelGrid solid = shell;
  for (size_t x = 0; x < outside.size(); ++x) solid.v[x] = outside[x] ? 0 : 1;
  return solid;
}

std::vector<double> squared_distance_to_empty(const VoxelGrid& g) {
  const auto& d = g.dims;
  std::vector<double> f(size_t(g.size()));
  for (size_t x = 0; x < f.size(); ++x) f[x] = g.v[x] ? kFar : 0.0;
  const int nmax = std::max({d[0], d[1], d[2]});
  // One pass per axis; each line is independent, so threads only ever write disjoint lines.
  for (int axis = 2; axis >= 0; --axis) {
    const int n = d[size_t(axis)];
    const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
    const int64_t lines = int64_t(d[size_t(a1)]) * d[size_t(a2)];
#pragma omp parallel
    {
      std::vector<double> in(static_cast<size_t>(nmax)), out(static_cast<size_t>(nmax)), z(static_cast<size_t>(nmax) + 1);
      std::vector<int> v(static_cast<size_t>(nmax));
#pragma omp for schedule(static)
      for (int64_t l = 0; l < lines; ++l) {
        std::array<int32_t, 3> c{};
        c[size_t(a1)] = int32_t(l / d[size_t(a2)]);
        c[size_t(a2)] = int32_t(l % d[size_t(a2)]);
        for (int q = 0; q < n; ++q) {
          c[size_t(axis)] = q;
          in[size_t(q)] = f[size_t(g.index(c[0], c[1], c[2]))];
        }
        edt_line(in.data(), n, out.data(), v.data(), z.data());
        for (int q = 0; q < n; ++q) {
          c[size_t(axis)] = q;
          f[size_t(g.index(c[0], c[1], c[2]))] = std::min(out[size_t(q)], kFar);
        }
      }
    }
  }
  return f;
}

std::vector<double> squared_distance_to_empty_naive(const VoxelGrid& g) {
  std::vector<int64_t> empty;
  for (int64_t x = 0; x < g.size(); ++x)
    if (!g.v[size_t(x)]) empty.push_back(x);
  std::vector<double> out(size_t(g.size()), kFar);
  for (int64_t x = 0; x < g.size(); ++x) {
    if (!g.v[size_t(x)]) {
      out[size_t(x)] = 0;
      continue;
    }
    auto a = g.coords(x);
    for (int64_t e : empty) {
      auto b = g.coords(e);
      double dd = 0;
      for (int k = 0; k < 3; ++k) dd += double(a[size_t(k)] - b[size_t(k)]) * (a[size_t(k)] - b[size_t(k)]);
      out[size_t(x)] = std::min(out[size_t(x)], dd);
    }
  }
  return out;
}

}  // namespace pup::rig
