#include "rig/bone_heat.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <numeric>

#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>

#include "core/error.h"

namespace pup::rig {

namespace {

constexpr const char* kWhere = "bone_heat";
// Cotangents beyond this (angles under ~0.06 degrees) come from needles whose exact weights are
// numerically meaningless and can make the stiffness matrix indefinite.
constexpr double kMaxCot = 1e3;
// Joints whose distance is within this relative margin of the nearest share the vertex's heat
// (the paper's equidistant case; around a joint, parent and child bone meet at one point).
constexpr double kTieMargin = 1e-4;
// A vertex that cannot see its nearest bones through this many tries gets its weight from
// diffusion alone; testing every bone of a big rig from every hidden vertex buys nothing.
constexpr int kMaxVisibilityTests = 24;
constexpr int kMaxTies = 8;

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

Vec3d to_d(const Vec3& p) { return {double(p[0]), double(p[1]), double(p[2])}; }

Vec3d normalized(const Vec3d& v, double* len) {
  const double n = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  if (len) *len = n;
  return n > 0 ? Vec3d{v[0] / n, v[1] / n, v[2] / n} : Vec3d{0, 0, 0};
}

double diagonal(const std::vector<Vec3>& p) {
  Bounds b = bounds(p);
  double d = 0;
  for (int c = 0; c < 3; ++c) {
    double e = double(b.max[size_t(c)]) - double(b.min[size_t(c)]);
    d += e > 0 ? e * e : 0;
  }
  return std::sqrt(d);
}

// Heat source of one vertex: h = c / d^2 towards the tied joints (p = 1 / count each).
struct Source {
  double h = 0;
  int32_t count = 0;
  std::array<int32_t, kMaxTies> joints{};  // indices into the deform-joint list
};

struct JointDistance {
  double d;       // the distance heat and ordering use (normal-weighted when a normal is given)
  double length;  // Euclidean distance to `closest`
  int32_t joint;  // deform-joint list index
  Vec3d closest;
};

// Distances from p to every deform joint (its nearest segment), nearest first, ties by index.
// With a unit normal n, a bone counts at d / ((cos + 1.001) / 2), cos the cosine between n and
// the direction from the bone to p (Blender's refinement, not in the paper): the skin prefers a
// bone it faces away from, the one it wraps, over one lying beside or in front of it.
void joint_distances(const Vec3d& p, const Vec3d* n, const std::vector<BoneSegment>& segs,
                     const std::vector<int32_t>& seg_joint, int32_t num_deform, std::vector<JointDistance>& out) {
  out.assign(size_t(num_deform), {std::numeric_limits<double>::infinity(), 0, 0, {0, 0, 0}});
  for (int32_t j = 0; j < num_deform; ++j) out[size_t(j)].joint = j;
  for (size_t k = 0; k < segs.size(); ++k) {
    Vec3d q;
    const double len = point_segment_distance(p, segs[k].a, segs[k].b, &q);
    double d = len;
    if (n && len > 0) {
      const double c = ((p[0] - q[0]) * (*n)[0] + (p[1] - q[1]) * (*n)[1] + (p[2] - q[2]) * (*n)[2]) / len;
      d = len / (0.5 * (c + 1.001));
    }
    JointDistance& jd = out[size_t(seg_joint[k])];
    if (d < jd.d) {
      jd.d = d;
      jd.length = len;
      jd.closest = q;
    }
  }
  std::sort(out.begin(), out.end(), [](const JointDistance& a, const JointDistance& b) {
    return a.d != b.d ? a.d < b.d : a.joint < b.joint;
  });
}

struct Visibility {
  const TriangleBvh* bvh = nullptr;  // null: everything visible
  double offset = 0;                 // start the test this far from the vertex
  bool front_only = false;
};

Source find_source(int32_t v, const Vec3d& p, const Vec3d* normal, int32_t group,
                   const std::vector<BoneSegment>& segs, const std::vector<int32_t>& seg_joint, int32_t num_deform,
                   const Visibility& vis, bool nearest_only, double min_dist, double c,
                   std::vector<JointDistance>& scratch) {
  joint_distances(p, normal, segs, seg_joint, num_deform, scratch);
  auto visible = [&](const JointDistance& jd) {
    if (!vis.bvh || jd.length <= vis.offset) return true;
    SegmentQuery q;
    q.a = p;
    q.b = jd.closest;
    q.front_only = vis.front_only;
    q.t_min = vis.offset / jd.length;
    q.t_max = 1.0;
    q.skip_vertex = v;
    q.group = group;
    return !vis.bvh->segment_blocked(q);
  };
  Source s;
  // The paper's rule starts at the nearest joint whether or not it is visible; otherwise the
  // search walks outwards to the first visible one.
  size_t start = 0;
  if (!nearest_only) {
    const size_t tests = std::min<size_t>(scratch.size(), vis.bvh ? kMaxVisibilityTests : 1);
    while (start < tests && !visible(scratch[start])) ++start;
    if (start == tests) return s;
  }
  const double best = scratch[start].d;
  for (size_t k = start; k < scratch.size() && s.count < kMaxTies; ++k) {
    if (scratch[k].d > best * (1 + kTieMargin)) break;
    if ((k == start && !nearest_only) || visible(scratch[k])) s.joints[size_t(s.count++)] = scratch[k].joint;
  }
  if (s.count == 0) return s;
  const double d = std::max(best, min_dist);
  s.h = c / (d * d);
  return s;
}

// Inverse-square falloff over the joints near p: the weight of last resort.
void falloff_row(const Vec3d& p, const std::vector<BoneSegment>& segs, const std::vector<int32_t>& seg_joint,
                 int32_t num_deform, double min_dist, std::vector<JointDistance>& scratch, float* row) {
  joint_distances(p, nullptr, segs, seg_joint, num_deform, scratch);
  const double d0 = std::max(scratch[0].d, min_dist);
  double total = 0;
  for (const JointDistance& jd : scratch) {
    const double d = std::max(jd.d, min_dist);
    if (d > 1.5 * d0) break;
    total += 1 / (d * d);
  }
  std::fill(row, row + num_deform, 0.0f);
  for (const JointDistance& jd : scratch) {
    const double d = std::max(jd.d, min_dist);
    if (d > 1.5 * d0) break;
    row[jd.joint] = float(1 / (d * d) / total);
  }
}

void warn(const BoneHeatOptions& o, BoneHeatReport& r, const std::string& msg) {
  r.warnings.push_back(msg);
  if (o.warn) o.warn(msg);
}

}  // namespace

double point_segment_distance(const Vec3d& p, const Vec3& a, const Vec3& b, Vec3d* closest) {
  const Vec3d ad = to_d(a);
  const Vec3d ab{double(b[0]) - ad[0], double(b[1]) - ad[1], double(b[2]) - ad[2]};
  const Vec3d ap{p[0] - ad[0], p[1] - ad[1], p[2] - ad[2]};
  const double len2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
  double t = len2 > 0 ? (ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / len2 : 0.0;
  t = std::clamp(t, 0.0, 1.0);
  const Vec3d q{ad[0] + t * ab[0], ad[1] + t * ab[1], ad[2] + t * ab[2]};
  if (closest) *closest = q;
  const double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

std::vector<BoneSegment> bone_segments(const Skeleton& s, const std::vector<char>& deform, const SegmentOptions& o,
                                       const TriangleBvh* surface) {
  const int32_t J = s.num_joints();
  const char* where = "bone_segments";
  PUP_CHECK(deform.empty() || deform.size() == size_t(J), where, "deform mask: got ", deform.size(),
            " entries, expected ", J);
  auto children = s.children();
  auto centroid_dir = [&](int32_t j, double* len) {
    Vec3d m{0, 0, 0};
    const auto& ch = children[size_t(j)];
    for (int32_t c : ch)
      for (int k = 0; k < 3; ++k)
        m[size_t(k)] += (double(s.joints[size_t(c)][size_t(k)]) - s.joints[size_t(j)][size_t(k)]) / double(ch.size());
    return normalized(m, len);
  };
  // Where a ray from p along dir finally leaves the surface within max_len (-1: never meets it).
  auto ray_length = [&](const Vec3& p, const Vec3d& dir, double max_len) {
    if (!surface || o.leaf_reach <= 0 || max_len <= 0) return -1.0;
    SegmentQuery r;
    r.a = to_d(p);
    for (int k = 0; k < 3; ++k) r.b[size_t(k)] = r.a[size_t(k)] + dir[size_t(k)] * max_len;
    const double t = surface->last_hit(r);
    return t > 0 ? t * max_len : -1.0;
  };
  auto along = [](const Vec3& p, const Vec3d& dir, double len) {
    return Vec3{float(p[0] + dir[0] * len), float(p[1] + dir[1] * len), float(p[2] + dir[2] * len)};
  };
  std::vector<BoneSegment> out;
  for (int32_t j = 0; j < J; ++j) {
    if (!deform.empty() && !deform[size_t(j)]) continue;
    const Vec3& p = s.joints[size_t(j)];
    const auto& ch = children[size_t(j)];
    if (!ch.empty()) {
      double len = 0;
      Vec3d dir = centroid_dir(j, &len);
      if (o.children == ChildSegments::Each) {
        for (int32_t c : ch) out.push_back({j, p, s.joints[size_t(c)]});
      } else {
        out.push_back({j, p, along(p, dir, len)});
      }
      continue;
    }
    const int32_t par = s.parents[size_t(j)];
    if (par < 0) {
      out.push_back({j, p, p});
      continue;
    }
    const Vec3& q = s.joints[size_t(par)];
    double len = 0;
    Vec3d dir = normalized({double(p[0]) - q[0], double(p[1]) - q[1], double(p[2]) - q[2]}, &len);
    double leaf = o.leaf_fraction * len;
    if (len > 0) {
      const double hit = ray_length(p, dir, double(o.leaf_max) * len);
      if (hit > 0) leaf = o.leaf_reach * hit;
    }
    out.push_back({j, p, along(p, dir, leaf)});
  }
  return out;
}

std::vector<Vec3d> vertex_normals(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles) {
  std::vector<Vec3d> n(positions.size(), Vec3d{0, 0, 0});
  for (const Tri& t : triangles) {
    const Vec3d a = to_d(positions[size_t(t[0])]), b = to_d(positions[size_t(t[1])]), c = to_d(positions[size_t(t[2])]);
    const Vec3d u{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w{c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    const Vec3d f{u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
    for (int k = 0; k < 3; ++k)
      for (int c2 = 0; c2 < 3; ++c2) n[size_t(t[size_t(k)])][size_t(c2)] += f[size_t(c2)];
  }
  for (Vec3d& x : n) {
    const double l = std::sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    if (l > 0) x = {x[0] / l, x[1] / l, x[2] / l};
  }
  return n;
}

std::vector<int32_t> vertex_components(int64_t num_vertices, const std::vector<Tri>& triangles, int32_t* count) {
  std::vector<int32_t> parent(static_cast<size_t>(num_vertices));
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int32_t x) {
    while (parent[size_t(x)] != x) {
      parent[size_t(x)] = parent[size_t(parent[size_t(x)])];
      x = parent[size_t(x)];
    }
    return x;
  };
  std::vector<char> used(static_cast<size_t>(num_vertices), 0);
  for (const Tri& t : triangles)
    for (int k = 0; k < 3; ++k) {
      used[size_t(t[size_t(k)])] = 1;
      int32_t a = find(t[size_t(k)]), b = find(t[size_t((k + 1) % 3)]);
      if (a != b) parent[size_t(std::max(a, b))] = std::min(a, b);
    }
  std::vector<int32_t> id(static_cast<size_t>(num_vertices), -1), root_id(static_cast<size_t>(num_vertices), -1);
  int32_t n = 0;
  for (int64_t v = 0; v < num_vertices; ++v) {
    if (!used[size_t(v)]) continue;
    int32_t r = find(int32_t(v));
    if (root_id[size_t(r)] < 0) root_id[size_t(r)] = n++;
    id[size_t(v)] = root_id[size_t(r)];
  }
  if (count) *count = n;
  return id;
}

CotanLaplacian cotan_laplacian(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles) {
  CotanLaplacian L;
  L.areas.assign(positions.size(), 0.0);
  L.rows.reserve(triangles.size() * 9);
  L.cols.reserve(triangles.size() * 9);
  L.values.reserve(triangles.size() * 9);
  for (const Tri& t : triangles) {
    Vec3d p[3] = {to_d(positions[size_t(t[0])]), to_d(positions[size_t(t[1])]), to_d(positions[size_t(t[2])])};
    double cot[3];
    double twice_area = 0;
    bool needle = false;
    for (int k = 0; k < 3; ++k) {
      const Vec3d& o = p[k];
      const Vec3d& a = p[(k + 1) % 3];
      const Vec3d& b = p[(k + 2) % 3];
      const Vec3d u{a[0] - o[0], a[1] - o[1], a[2] - o[2]}, w{b[0] - o[0], b[1] - o[1], b[2] - o[2]};
      const double dt = u[0] * w[0] + u[1] * w[1] + u[2] * w[2];
      const Vec3d cr{u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
      const double cn = std::sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]);
      if (k == 0) twice_area = cn;
      // dt / 0 is +-inf (or 0 / 0 for a repeated point: taken as 0), caught by the needle rule.
      cot[k] = cn > 0 ? dt / cn : (dt > 0 ? kMaxCot * 2 : (dt < 0 ? -kMaxCot * 2 : 0.0));
      if (!(std::abs(cot[k]) <= kMaxCot)) needle = true;
    }
    if (needle) {
      ++L.clamped_triangles;
      for (double& c : cot) c = std::clamp(c, 0.0, kMaxCot);
    }
    for (int k = 0; k < 3; ++k) {
      const int32_t i = t[size_t((k + 1) % 3)], j = t[size_t((k + 2) % 3)];
      const double w = cot[k] / 2;
      L.rows.insert(L.rows.end(), {i, j, i, j});
      L.cols.insert(L.cols.end(), {j, i, i, j});
      L.values.insert(L.values.end(), {-w, -w, w, w});
      L.areas[size_t(t[size_t(k)])] += twice_area / 6;
    }
  }
  return L;
}

SkinWeights bone_heat(const Mesh& mesh, const Skeleton& s, const BoneHeatOptions& o, BoneHeatReport* report) {
  validate(mesh);
  WeldedMesh w = weld(mesh, o.weld_tolerance);
  SkinWeights ww = bone_heat(w.positions, w.triangles, s, o, report);
  SkinWeights out;
  out.num_vertices = mesh.num_vertices();
  out.num_joints = ww.num_joints;
  out.w.resize(size_t(out.num_vertices) * size_t(out.num_joints));
  const size_t J = size_t(out.num_joints);
  for (size_t v = 0; v < size_t(out.num_vertices); ++v) {
    const float* src = ww.w.data() + size_t(w.from_original[v]) * J;
    std::copy(src, src + J, out.w.data() + v * J);
  }
  return out;
}

SkinWeights bone_heat(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles, const Skeleton& s,
                      const BoneHeatOptions& o, BoneHeatReport* report_out) {
  validate(s, kWhere);
  BoneHeatReport rep;
  const int32_t J = s.num_joints();
  const int64_t V = int64_t(positions.size());
  PUP_CHECK(o.deform.empty() || o.deform.size() == size_t(J), kWhere, "deform mask: got ", o.deform.size(),
            " entries, expected ", J);
  PUP_CHECK(o.heat_scale > 0, kWhere, "heat_scale: got ", o.heat_scale, ", expected > 0");
  for (size_t f = 0; f < triangles.size(); ++f)
    for (int k = 0; k < 3; ++k)
      PUP_CHECK(triangles[f][size_t(k)] >= 0 && triangles[f][size_t(k)] < V, kWhere, "triangle ", f, ": vertex ",
                triangles[f][size_t(k)], " out of range, expected < ", V);
  std::vector<int32_t> deform_joints;  // deform-list index -> joint
  for (int32_t j = 0; j < J; ++j)
    if (o.deform.empty() || o.deform[size_t(j)]) deform_joints.push_back(j);
  const int32_t D = int32_t(deform_joints.size());
  PUP_CHECK(D > 0, kWhere, "deform joints: got none of ", J, ", expected at least one");
  rep.deform_joints = D;
  rep.welded_vertices = V;

  SkinWeights out;
  out.num_vertices = V;
  out.num_joints = J;
  out.w.assign(size_t(V) * size_t(J), 0.0f);
  if (V == 0) {
    if (report_out) *report_out = rep;
    return out;
  }
  const double diag = std::max(diagonal(positions), 1e-30);
  const double min_dist = 1e-6 * diag;

  int32_t ncomp = 0;
  std::vector<int32_t> comp = vertex_components(V, triangles, &ncomp);
  rep.components = ncomp;
  std::vector<int32_t> tri_group(triangles.size());
  for (size_t f = 0; f < triangles.size(); ++f) tri_group[f] = comp[size_t(triangles[f][0])];

  // ---- heat sources
  auto t0 = Clock::now();
  std::unique_ptr<TriangleBvh> bvh;
  if (o.occluders != Occluders::None && !triangles.empty())
    bvh = std::make_unique<TriangleBvh>(positions, triangles,
                                        o.occluders == Occluders::AllTriangles ? std::vector<int32_t>{} : tri_group);
  Visibility vis{bvh.get(), 1e-6 * diag, o.front_faces_block};
  std::vector<Vec3d> normals;
  if (o.normal_weighted_distance) normals = vertex_normals(positions, triangles);
  // Leaves measure their reach against the whole surface, whatever the occluder rule.
  std::unique_ptr<TriangleBvh> all;
  if (!triangles.empty() && o.segments.leaf_reach > 0 && o.occluders == Occluders::None)
    all = std::make_unique<TriangleBvh>(positions, triangles);
  std::vector<BoneSegment> segs = bone_segments(s, o.deform, o.segments, all ? all.get() : bvh.get());
  std::vector<int32_t> list_of_joint(size_t(J), -1), seg_joint(segs.size());
  for (int32_t k = 0; k < D; ++k) list_of_joint[size_t(deform_joints[size_t(k)])] = k;
  for (size_t k = 0; k < segs.size(); ++k) seg_joint[k] = list_of_joint[size_t(segs[k].joint)];
  const bool own_first = o.occluders == Occluders::SameComponent;
  const bool own_retry = o.occluders == Occluders::AllThenOwn;
  std::vector<Source> src(static_cast<size_t>(V));
#pragma omp parallel
  {
    std::vector<JointDistance> scratch;
#pragma omp for schedule(dynamic, 256)
    for (int64_t v = 0; v < V; ++v) {
      if (comp[size_t(v)] < 0) continue;
      const Vec3d p = to_d(positions[size_t(v)]);
      const Vec3d* n = normals.empty() ? nullptr : &normals[size_t(v)];
      Source sc = find_source(int32_t(v), p, n, own_first ? comp[size_t(v)] : -1, segs, seg_joint, D, vis,
                              o.nearest_only, min_dist, o.heat_scale, scratch);
      if (own_retry && sc.count == 0)
        sc = find_source(int32_t(v), p, n, comp[size_t(v)], segs, seg_joint, D, vis, o.nearest_only, min_dist,
                         o.heat_scale, scratch);
      src[size_t(v)] = sc;
    }
  }
  std::vector<int64_t> comp_size(size_t(ncomp), 0), comp_seen(size_t(ncomp), 0);
  for (int64_t v = 0; v < V; ++v)
    if (comp[size_t(v)] >= 0) {
      ++comp_size[size_t(comp[size_t(v)])];
      comp_seen[size_t(comp[size_t(v)])] += src[size_t(v)].h > 0;
    }
  std::vector<char> blind(size_t(ncomp), 0);
  for (int32_t c = 0; c < ncomp; ++c)
    if (comp_seen[size_t(c)] == 0) {
      blind[size_t(c)] = 1;
      ++rep.blind_components;
      rep.blind_vertices += comp_size[size_t(c)];
      warn(o, rep, str("bone_heat: component ", c, " (", comp_size[size_t(c)],
                       " vertices) sees no bone; using heat from its nearest bones without the visibility test"));
    } else {
      rep.unseeing_vertices += comp_size[size_t(c)] - comp_seen[size_t(c)];
    }
  if (rep.blind_components > 0) {
    Visibility none;
#pragma omp parallel
    {
      std::vector<JointDistance> scratch;
#pragma omp for schedule(dynamic, 256)
      for (int64_t v = 0; v < V; ++v) {
        if (comp[size_t(v)] < 0 || !blind[size_t(comp[size_t(v)])]) continue;
        src[size_t(v)] = find_source(int32_t(v), to_d(positions[size_t(v)]),
                                     normals.empty() ? nullptr : &normals[size_t(v)], -1, segs, seg_joint, D, none,
                                     true, min_dist, o.heat_scale, scratch);
      }
    }
  }
  rep.seconds_visibility = since(t0);

  // ---- one factorisation of K + A H over the vertices in triangles
  t0 = Clock::now();
  std::vector<int32_t> active(size_t(V), -1), active_vertex;
  for (int64_t v = 0; v < V; ++v)
    if (comp[size_t(v)] >= 0) {
      active[size_t(v)] = int32_t(active_vertex.size());
      active_vertex.push_back(int32_t(v));
    }
  const int64_t n = int64_t(active_vertex.size());
  std::vector<float> wd(size_t(V) * size_t(D), 0.0f);  // [V, D] deform-list columns
  std::vector<char> needs_falloff(size_t(V), 0);
  for (int64_t v = 0; v < V; ++v) needs_falloff[size_t(v)] = comp[size_t(v)] < 0;
  if (n > 0) {
    CotanLaplacian L = cotan_laplacian(positions, triangles);
    if (L.clamped_triangles > 0)
      warn(o, rep, str("bone_heat: ", L.clamped_triangles,
                       " needle triangles got clamped non-negative Laplacian weights"));
    std::vector<Eigen::Triplet<double>> trip;
    trip.reserve(L.values.size() + size_t(n));
    double diag_sum = 0;
    for (size_t k = 0; k < L.values.size(); ++k) {
      trip.emplace_back(active[size_t(L.rows[k])], active[size_t(L.cols[k])], L.values[k]);
      if (L.rows[k] == L.cols[k]) diag_sum += L.values[k];
    }
    // A whisper of mass on every vertex keeps the matrix definite where degenerate triangles
    // leave a vertex without stiffness; rows it starves are caught by the falloff below.
    const double reg = 1e-10 * std::max(diag_sum / double(n), 1e-30);
    std::vector<double> ah(static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i) {
      const int32_t v = active_vertex[size_t(i)];
      ah[size_t(i)] = L.areas[size_t(v)] * src[size_t(v)].h;
      trip.emplace_back(int32_t(i), int32_t(i), ah[size_t(i)] + reg);
    }
    Eigen::SparseMatrix<double> M(n, n);
    M.setFromTriplets(trip.begin(), trip.end());
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
    solver.compute(M);
    rep.seconds_factor = since(t0);
    t0 = Clock::now();
    if (solver.info() != Eigen::Success) {
      warn(o, rep, "bone_heat: the heat system could not be factorised; every vertex gets distance falloff");
      for (int64_t i = 0; i < n; ++i) needs_falloff[size_t(active_vertex[size_t(i)])] = 1;
    } else {
      // One right-hand side per deform joint, solved in parallel against the shared factor.
      std::vector<std::vector<int32_t>> rows_of(static_cast<size_t>(D));
      for (int64_t i = 0; i < n; ++i) {
        const Source& sc = src[size_t(active_vertex[size_t(i)])];
        for (int32_t k = 0; k < sc.count; ++k) rows_of[size_t(sc.joints[size_t(k)])].push_back(int32_t(i));
      }
#pragma omp parallel
      {
        Eigen::VectorXd b(n), x(n);
#pragma omp for schedule(dynamic, 1)
        for (int32_t j = 0; j < D; ++j) {
          if (rows_of[size_t(j)].empty()) continue;
          b.setZero();
          for (int32_t i : rows_of[size_t(j)]) {
            const Source& sc = src[size_t(active_vertex[size_t(i)])];
            b[i] += ah[size_t(i)] / double(sc.count);
          }
          x = solver.solve(b);
          for (int64_t i = 0; i < n; ++i) {
            const double val = x[i];
            wd[size_t(active_vertex[size_t(i)]) * size_t(D) + size_t(j)] = val > 0 ? float(val) : 0.0f;
          }
        }
      }
    }
    rep.seconds_solve = since(t0);
  }

  // ---- normalise; rows left empty (or never solved) fall back to distance falloff
  {
    std::vector<JointDistance> scratch;
    for (int64_t v = 0; v < V; ++v) {
      float* row = wd.data() + size_t(v) * size_t(D);
      double t = 0;
      for (int32_t j = 0; j < D; ++j) t += row[j];
      if (!needs_falloff[size_t(v)] && t > 1e-6 && std::isfinite(t)) {
        for (int32_t j = 0; j < D; ++j) row[j] = float(row[j] / t);
        continue;
      }
      needs_falloff[size_t(v)] = 1;
      ++rep.falloff_vertices;
      falloff_row(to_d(positions[size_t(v)]), segs, seg_joint, D, min_dist, scratch, row);
    }
    if (rep.falloff_vertices > 0)
      warn(o, rep, str("bone_heat: ", rep.falloff_vertices,
                       " vertices (in no triangle, or without heat after the solve) weighted by distance falloff"));
  }

  // ---- optional smoothing over the 1-ring, then pruning
  if (o.smooth_iterations > 0 && !triangles.empty()) {
    std::vector<std::vector<int32_t>> nb(static_cast<size_t>(V));
    for (const Tri& t : triangles)
      for (int k = 0; k < 3; ++k) {
        nb[size_t(t[size_t(k)])].push_back(t[size_t((k + 1) % 3)]);
        nb[size_t(t[size_t(k)])].push_back(t[size_t((k + 2) % 3)]);
      }
    for (auto& l : nb) {
      std::sort(l.begin(), l.end());
      l.erase(std::unique(l.begin(), l.end()), l.end());
    }
    std::vector<float> next(wd.size());
    const float f = o.smooth_factor;
    for (int it = 0; it < o.smooth_iterations; ++it) {
#pragma omp parallel for schedule(static)
      for (int64_t v = 0; v < V; ++v) {
        const float* row = wd.data() + size_t(v) * size_t(D);
        float* dst = next.data() + size_t(v) * size_t(D);
        const auto& l = nb[size_t(v)];
        if (l.empty()) {
          std::copy(row, row + D, dst);
          continue;
        }
        for (int32_t j = 0; j < D; ++j) {
          double m = 0;
          for (int32_t u : l) m += wd[size_t(u) * size_t(D) + size_t(j)];
          dst[j] = float((1 - f) * row[j] + f * m / double(l.size()));
        }
      }
      wd.swap(next);
    }
  }
  std::vector<int32_t> idx(static_cast<size_t>(D));
  for (int64_t v = 0; v < V; ++v) {
    float* row = wd.data() + size_t(v) * size_t(D);
    const float mx = *std::max_element(row, row + D);
    if (o.min_weight > 0)
      for (int32_t j = 0; j < D; ++j)
        if (row[j] < o.min_weight && row[j] != mx) row[j] = 0;
    if (o.max_influences > 0 && o.max_influences < D) {
      std::iota(idx.begin(), idx.end(), 0);
      std::partial_sort(idx.begin(), idx.begin() + o.max_influences, idx.end(), [&](int32_t a, int32_t b) {
        return row[a] != row[b] ? row[a] > row[b] : a < b;
      });
      for (int32_t k = o.max_influences; k < D; ++k) row[idx[size_t(k)]] = 0;
    }
    double t = 0;
    for (int32_t j = 0; j < D; ++j) t += row[j];
    for (int32_t j = 0; j < D; ++j)
      out.at(v, deform_joints[size_t(j)]) = t > 0 ? float(row[j] / t) : 0.0f;
  }
  if (report_out) *report_out = std::move(rep);
  return out;
}

}  // namespace pup::rig
