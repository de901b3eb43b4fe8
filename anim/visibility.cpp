#include "anim/visibility.h"

#include <cmath>

#include "core/error.h"
#include "rig/triangle_bvh.h"

namespace pup::anim {
namespace {

struct Soup {
  std::vector<rig::Vec3> pos;
  std::vector<rig::Tri> tri;
};

Soup make_soup(const Tensor& verts, const Tensor& faces, const char* where) {
  PUP_CHECK(verts.dim() == 2 && verts.size(1) == 3, where, "verts: got ", verts.str(), ", expected [V, 3]");
  PUP_CHECK(faces.dim() == 2 && faces.size(1) == 3, where, "faces: got ", faces.str(), ", expected [F, 3]");
  Soup s;
  const auto v = verts.to_vector<double>();
  const auto f = faces.to_vector<int64_t>();
  const int64_t V = verts.size(0);
  s.pos.resize(size_t(V));
  for (int64_t i = 0; i < V; ++i)
    s.pos[size_t(i)] = {float(v[size_t(3 * i)]), float(v[size_t(3 * i + 1)]), float(v[size_t(3 * i + 2)])};
  s.tri.resize(f.size() / 3);
  for (size_t i = 0; i < s.tri.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      const int64_t idx = f[3 * i + size_t(k)];
      PUP_CHECK(idx >= 0 && idx < V, where, "face index: got ", idx, ", expected in [0, ", V, ")");
      s.tri[i][size_t(k)] = int32_t(idx);
    }
  }
  return s;
}

}  // namespace

std::vector<int32_t> ray_hit_counts(const Tensor& verts, const Tensor& faces, const Camera& cam,
                                    const Tensor& points, double tol) {
  const char* where = "anim.ray_hit_counts";
  const Soup s = make_soup(verts, faces, where);
  PUP_CHECK(points.dim() == 2 && points.size(1) == 3, where, "points: got ", points.str(), ", expected [N, 3]");
  const auto p = points.to_vector<double>();
  const int64_t N = points.size(0);
  const auto c = cam.center();
  std::vector<int32_t> hits(size_t(N), 0);
  // Few points (joints), every triangle: a brute-force count needs no tree that can count.
#pragma omp parallel for schedule(static) if (N * int64_t(s.tri.size()) > (1 << 16))
  for (int64_t i = 0; i < N; ++i) {
    rig::SegmentQuery q;
    q.a = {c[0], c[1], c[2]};
    q.b = {p[size_t(3 * i)], p[size_t(3 * i + 1)], p[size_t(3 * i + 2)]};
    const double dist = std::sqrt((q.b[0] - q.a[0]) * (q.b[0] - q.a[0]) + (q.b[1] - q.a[1]) * (q.b[1] - q.a[1]) +
                                  (q.b[2] - q.a[2]) * (q.b[2] - q.a[2]));
    if (!(dist > tol)) continue;
    q.t_min = 0;
    q.t_max = (dist - tol) / dist;  // segment parameter of world distance dist - tol
    int32_t n = 0;
    for (const auto& t : s.tri)
      if (rig::segment_hits_triangle(q, s.pos[size_t(t[0])], s.pos[size_t(t[1])], s.pos[size_t(t[2])])) ++n;
    hits[size_t(i)] = n;
  }
  return hits;
}

Tensor joint_visibility(const Tensor& verts, const Tensor& faces, const Camera& cam, const Tensor& joints,
                        int32_t max_hits) {
  const auto h = ray_hit_counts(verts, faces, cam, joints);
  std::vector<float> vis(h.size());
  for (size_t i = 0; i < h.size(); ++i) vis[i] = h[i] > max_hits ? 0.f : 1.f;
  return from_vector<float>(vis, {int64_t(h.size())});
}

Tensor vertex_visibility(const Tensor& verts, const Tensor& faces, const Camera& cam, const Tensor& ids,
                         double rel_tol) {
  const char* where = "anim.vertex_visibility";
  Soup s = make_soup(verts, faces, where);
  const int64_t V = int64_t(s.pos.size());
  std::vector<int64_t> idv;
  if (ids.defined()) {
    idv = ids.to_vector<int64_t>();
    for (int64_t i : idv) PUP_CHECK(i >= 0 && i < V, where, "vertex id: got ", i, ", expected in [0, ", V, ")");
  } else {
    idv.resize(size_t(V));
    for (int64_t i = 0; i < V; ++i) idv[size_t(i)] = i;
  }
  const std::vector<rig::Vec3> pos = s.pos;
  rig::TriangleBvh bvh(std::move(s.pos), std::move(s.tri));
  const auto c = cam.center();
  const int64_t N = int64_t(idv.size());
  std::vector<float> vis(size_t(N), 1.f);
#pragma omp parallel for schedule(dynamic, 256) if (N > 512)
  for (int64_t i = 0; i < N; ++i) {
    const int64_t v = idv[size_t(i)];
    rig::SegmentQuery q;
    q.a = {c[0], c[1], c[2]};
    q.b = {double(pos[size_t(v)][0]), double(pos[size_t(v)][1]), double(pos[size_t(v)][2])};
    q.t_min = 0;
    q.t_max = 1 - rel_tol;
    q.skip_vertex = int32_t(v);
    vis[size_t(i)] = bvh.segment_blocked(q) ? 0.f : 1.f;
  }
  return from_vector<float>(vis, {N});
}

}  // namespace pup::anim
