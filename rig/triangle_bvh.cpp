#include "rig/triangle_bvh.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace pup::rig {

namespace {

constexpr int32_t kLeafSize = 4;

Vec3d sub(const Vec3& a, const Vec3& b) {
  return {double(a[0]) - b[0], double(a[1]) - b[1], double(a[2]) - b[2]};
}
Vec3d sub(const Vec3d& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3d cross(const Vec3d& a, const Vec3d& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot(const Vec3d& a, const Vec3d& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

bool uses(const Tri& t, int32_t v) { return t[0] == v || t[1] == v || t[2] == v; }

// Slab test of the parameter range [q.t_min, t_max] against a box.
bool segment_meets_box(const SegmentQuery& q, double t_max, const std::array<float, 3>& lo,
                       const std::array<float, 3>& hi) {
  double t0 = q.t_min, t1 = t_max;
  for (int c = 0; c < 3; ++c) {
    const double o = q.a[size_t(c)], d = q.b[size_t(c)] - q.a[size_t(c)];
    if (d == 0) {
      if (o < lo[size_t(c)] || o > hi[size_t(c)]) return false;
      continue;
    }
    double ta = (double(lo[size_t(c)]) - o) / d, tb = (double(hi[size_t(c)]) - o) / d;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  return true;
}

}  // namespace

double segment_triangle_hit(const SegmentQuery& q, const Vec3& p0, const Vec3& p1, const Vec3& p2) {
  const Vec3d d{q.b[0] - q.a[0], q.b[1] - q.a[1], q.b[2] - q.a[2]};
  const Vec3d e1 = sub(p1, p0), e2 = sub(p2, p0);
  const Vec3d pv = cross(d, e2);
  const double det = dot(e1, pv);
  // A segment in the triangle's plane (det 0) grazes it; a solid never hides behind that alone.
  const double scale = std::sqrt(dot(d, d) * dot(e1, e1) * dot(e2, e2));
  if (!(std::abs(det) > 1e-14 * scale)) return -1;
  // det = -(d . normal): positive when the triangle faces the segment's start.
  if (q.front_only && det < 0) return -1;
  const double inv = 1.0 / det;
  const Vec3d s = sub(q.a, p0);
  const double u = dot(s, pv) * inv;
  constexpr double eps = 1e-12;
  if (u < -eps || u > 1 + eps) return -1;
  const Vec3d qv = cross(s, e1);
  const double v = dot(d, qv) * inv;
  if (v < -eps || u + v > 1 + eps) return -1;
  const double t = dot(e2, qv) * inv;
  return t >= q.t_min && t <= q.t_max ? t : -1;
}

TriangleBvh::TriangleBvh(std::vector<Vec3> positions, std::vector<Tri> triangles, std::vector<int32_t> groups)
    : positions_(std::move(positions)), triangles_(std::move(triangles)), groups_(std::move(groups)) {
  const int32_t n = int32_t(triangles_.size());
  PUP_CHECK(groups_.empty() || groups_.size() == triangles_.size(), "TriangleBvh", "groups: got ",
            groups_.size(), " entries, expected ", n);
  std::vector<std::array<float, 3>> centroids(triangles_.size());
  for (int32_t f = 0; f < n; ++f) {
    const Tri& t = triangles_[size_t(f)];
    for (int32_t k = 0; k < 3; ++k)
      PUP_CHECK(t[size_t(k)] >= 0 && size_t(t[size_t(k)]) < positions_.size(), "TriangleBvh", "triangle ", f,
                ": vertex ", t[size_t(k)], " out of range, expected < ", positions_.size());
    for (int c = 0; c < 3; ++c)
      centroids[size_t(f)][size_t(c)] =
          (positions_[size_t(t[0])][size_t(c)] + positions_[size_t(t[1])][size_t(c)] + positions_[size_t(t[2])][size_t(c)]) / 3;
  }
  order_.resize(triangles_.size());
  for (int32_t f = 0; f < n; ++f) order_[size_t(f)] = f;
  nodes_.reserve(size_t(2 * n / kLeafSize + 2));
  if (n > 0) build(0, n, centroids);
}

int32_t TriangleBvh::build(int32_t first, int32_t count, std::vector<std::array<float, 3>>& centroids) {
  const int32_t id = int32_t(nodes_.size());
  nodes_.push_back({});
  Node nd;
  nd.lo = {1e30f, 1e30f, 1e30f};
  nd.hi = {-1e30f, -1e30f, -1e30f};
  std::array<float, 3> clo = nd.lo, chi = nd.hi;
  for (int32_t i = first; i < first + count; ++i) {
    const int32_t f = order_[size_t(i)];
    for (int32_t k = 0; k < 3; ++k) {
      const Vec3& p = positions_[size_t(triangles_[size_t(f)][size_t(k)])];
      for (int c = 0; c < 3; ++c) {
        nd.lo[size_t(c)] = std::min(nd.lo[size_t(c)], p[size_t(c)]);
        nd.hi[size_t(c)] = std::max(nd.hi[size_t(c)], p[size_t(c)]);
      }
    }
    for (int c = 0; c < 3; ++c) {
      clo[size_t(c)] = std::min(clo[size_t(c)], centroids[size_t(f)][size_t(c)]);
      chi[size_t(c)] = std::max(chi[size_t(c)], centroids[size_t(f)][size_t(c)]);
    }
  }
  // Padded so a hit the edge tolerance of segment_triangle_hit admits is never culled by rounding.
  for (int c = 0; c < 3; ++c) {
    const float pad = 1e-6f * (std::abs(nd.lo[size_t(c)]) + std::abs(nd.hi[size_t(c)]) + (nd.hi[size_t(c)] - nd.lo[size_t(c)]));
    nd.lo[size_t(c)] -= pad;
    nd.hi[size_t(c)] += pad;
  }
  if (count <= kLeafSize) {
    nd.first = first;
    nd.count = count;
    nodes_[size_t(id)] = nd;
    return id;
  }
  int axis = 0;
  for (int c = 1; c < 3; ++c)
    if (chi[size_t(c)] - clo[size_t(c)] > chi[size_t(axis)] - clo[size_t(axis)]) axis = c;
  // Median split on the widest centroid axis; ties by triangle index keep the tree reproducible.
  const int32_t half = count / 2;
  auto b = order_.begin() + first;
  std::nth_element(b, b + half, b + count, [&](int32_t x, int32_t y) {
    float cx = centroids[size_t(x)][size_t(axis)], cy = centroids[size_t(y)][size_t(axis)];
    return cx != cy ? cx < cy : x < y;
  });
  nd.left = build(first, half, centroids);
  nd.right = build(first + half, count - half, centroids);
  nodes_[size_t(id)] = nd;
  return id;
}

bool TriangleBvh::triangle_counts(int32_t f, const SegmentQuery& q) const {
  if (q.group >= 0 && !groups_.empty() && groups_[size_t(f)] != q.group) return false;
  const Tri& t = triangles_[size_t(f)];
  if (q.skip_vertex >= 0 && uses(t, q.skip_vertex)) return false;
  return true;
}

bool TriangleBvh::segment_blocked(const SegmentQuery& q) const {
  if (nodes_.empty()) return false;
  int32_t stack[128];
  int top = 0;
  stack[top++] = 0;
  while (top > 0) {
    const Node& nd = nodes_[size_t(stack[--top])];
    if (!segment_meets_box(q, q.t_max, nd.lo, nd.hi)) continue;
    if (nd.left < 0) {
      for (int32_t i = nd.first; i < nd.first + nd.count; ++i) {
        const int32_t f = order_[size_t(i)];
        if (!triangle_counts(f, q)) continue;
        const Tri& t = triangles_[size_t(f)];
        if (segment_hits_triangle(q, positions_[size_t(t[0])], positions_[size_t(t[1])], positions_[size_t(t[2])]))
          return true;
      }
      continue;
    }
    // Median splits keep the depth near log2(F / 4), far below the stack size.
    stack[top++] = nd.right;
    stack[top++] = nd.left;
  }
  return false;
}

double TriangleBvh::first_hit(const SegmentQuery& q) const { return extreme_hit(q, false); }
double TriangleBvh::last_hit(const SegmentQuery& q) const { return extreme_hit(q, true); }

double TriangleBvh::extreme_hit(const SegmentQuery& q, bool last) const {
  double best = -1;
  if (nodes_.empty()) return best;
  int32_t stack[128];
  int top = 0;
  stack[top++] = 0;
  while (top > 0) {
    const Node& nd = nodes_[size_t(stack[--top])];
    // Looking for the first hit, boxes beyond the best so far cannot improve it.
    if (!segment_meets_box(q, (!last && best >= 0) ? best : q.t_max, nd.lo, nd.hi)) continue;
    if (nd.left < 0) {
      for (int32_t i = nd.first; i < nd.first + nd.count; ++i) {
        const int32_t f = order_[size_t(i)];
        if (!triangle_counts(f, q)) continue;
        const Tri& t = triangles_[size_t(f)];
        const double h =
            segment_triangle_hit(q, positions_[size_t(t[0])], positions_[size_t(t[1])], positions_[size_t(t[2])]);
        if (h >= 0 && (best < 0 || (last ? h > best : h < best))) best = h;
      }
      continue;
    }
    stack[top++] = nd.right;
    stack[top++] = nd.left;
  }
  return best;
}

double first_hit_naive(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles,
                       const std::vector<int32_t>& groups, const SegmentQuery& q) {
  double best = -1;
  for (size_t f = 0; f < triangles.size(); ++f) {
    if (q.group >= 0 && !groups.empty() && groups[f] != q.group) continue;
    const Tri& t = triangles[f];
    if (q.skip_vertex >= 0 && uses(t, q.skip_vertex)) continue;
    const double h = segment_triangle_hit(q, positions[size_t(t[0])], positions[size_t(t[1])], positions[size_t(t[2])]);
    if (h >= 0 && (best < 0 || h < best)) best = h;
  }
  return best;
}

double last_hit_naive(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles,
                      const std::vector<int32_t>& groups, const SegmentQuery& q) {
  double best = -1;
  for (size_t f = 0; f < triangles.size(); ++f) {
    if (q.group >= 0 && !groups.empty() && groups[f] != q.group) continue;
    const Tri& t = triangles[f];
    if (q.skip_vertex >= 0 && uses(t, q.skip_vertex)) continue;
    const double h = segment_triangle_hit(q, positions[size_t(t[0])], positions[size_t(t[1])], positions[size_t(t[2])]);
    if (h >= 0 && h > best) best = h;
  }
  return best;
}

bool segment_blocked_naive(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles,
                           const std::vector<int32_t>& groups, const SegmentQuery& q) {
  for (size_t f = 0; f < triangles.size(); ++f) {
    if (q.group >= 0 && !groups.empty() && groups[f] != q.group) continue;
    const Tri& t = triangles[f];
    if (q.skip_vertex >= 0 && uses(t, q.skip_vertex)) continue;
    if (segment_hits_triangle(q, positions[size_t(t[0])], positions[size_t(t[1])], positions[size_t(t[2])]))
      return true;
  }
  return false;
}

}  // namespace pup::rig
