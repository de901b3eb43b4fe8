#pragma once
// A bounding-volume hierarchy over a triangle soup for one question: does a segment hit any
// triangle? Bone heat's visibility test asks it for every vertex. Triangles may carry a group id
// (a connected component) so a query can be limited to its own group, and a query skips the
// triangles that share its start vertex (the segment starts on them).
#include <array>
#include <cstdint>
#include <vector>

#include "rig/mesh.h"

namespace pup::rig {

using Vec3d = std::array<double, 3>;

struct SegmentQuery {
  Vec3d a{0, 0, 0}, b{0, 0, 0};
  double t_min = 0, t_max = 1;  // hits count for a + t (b - a), t in [t_min, t_max]
  int32_t skip_vertex = -1;     // triangles using this vertex are ignored
  int32_t group = -1;           // >= 0: only triangles of this group count
  // Only triangles facing the segment's start count (normal = (p1 - p0) x (p2 - p0) against
  // b - a): a segment leaving a closed surface from inside crosses only back faces.
  bool front_only = false;
};

// Moller-Trumbore in double; hits on edges and corners count (a closed surface has no gaps).
// Returns the hit's parameter t in [t_min, t_max], or a negative number when there is none.
double segment_triangle_hit(const SegmentQuery& q, const Vec3& p0, const Vec3& p1, const Vec3& p2);
inline bool segment_hits_triangle(const SegmentQuery& q, const Vec3& p0, const Vec3& p1, const Vec3& p2) {
  return segment_triangle_hit(q, p0, p1, p2) >= 0;
}

class TriangleBvh {
 public:
  // `groups` [F] or empty (every triangle in group 0).
  TriangleBvh(std::vector<Vec3> positions, std::vector<Tri> triangles, std::vector<int32_t> groups = {});
  bool segment_blocked(const SegmentQuery& q) const;
  // Smallest / largest t of any counted hit, or a negative number when the segment hits nothing.
  double first_hit(const SegmentQuery& q) const;
  double last_hit(const SegmentQuery& q) const;
  int64_t num_nodes() const { return int64_t(nodes_.size()); }

 private:
  struct Node {
    std::array<float, 3> lo, hi;
    int32_t first = 0, count = 0;  // leaf: triangles order_[first, first + count)
    int32_t left = -1, right = -1;
  };
  int32_t build(int32_t first, int32_t count, std::vector<std::array<float, 3>>& centroids);
  bool triangle_counts(int32_t f, const SegmentQuery& q) const;
  double extreme_hit(const SegmentQuery& q, bool last) const;
  std::vector<Vec3> positions_;
  std::vector<Tri> triangles_;
  std::vector<int32_t> groups_;
  std::vector<int32_t> order_;
  std::vector<Node> nodes_;
};

// The twins the tree is tested against: every triangle checked.
bool segment_blocked_naive(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles,
                           const std::vector<int32_t>& groups, const SegmentQuery& q);
double first_hit_naive(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles,
                       const std::vector<int32_t>& groups, const SegmentQuery& q);
double last_hit_naive(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles,
                      const std::vector<int32_t>& groups, const SegmentQuery& q);

}  // namespace pup::rig
