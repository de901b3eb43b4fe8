#include "rig/geometric_skeleton.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <numeric>
#include <set>

#include "core/error.h"
#include "rig/curve_skeleton.h"
#include "rig/voxelize.h"

namespace pup::rig {

namespace {

using Point = SkeletonGraph::Point;

Vec3d add(const Vec3d& a, const Vec3d& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
Vec3d sub(const Vec3d& a, const Vec3d& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3d mul(const Vec3d& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double dot(const Vec3d& a, const Vec3d& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double norm(const Vec3d& a) { return std::sqrt(dot(a, a)); }
double dist(const Vec3d& a, const Vec3d& b) { return norm(sub(a, b)); }

// Plane n . x = d in the principal frame.
struct Plane {
  Vec3d n{1, 0, 0};
  double d = 0;
  Vec3d mirror(const Vec3d& p) const { return sub(p, mul(n, 2 * (dot(n, p) - d))); }
  Vec3d project(const Vec3d& p) const { return sub(p, mul(n, dot(n, p) - d)); }
  double signed_distance(const Vec3d& p) const { return dot(n, p) - d; }
};

// Principal axes of the surface (area-weighted triangle centroids), each axis signed so the
// third moment along it is positive: the frame then moves with the mesh under rotations and
// reflections alike.
struct Frame {
  Vec3d mean{0, 0, 0};
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // rows are the axes: q = R (x - mean)
  Vec3d to_frame(const Vec3d& x) const {
    Eigen::Vector3d v = R * Eigen::Vector3d(x[0] - mean[0], x[1] - mean[1], x[2] - mean[2]);
    return {v[0], v[1], v[2]};
  }
  Vec3d to_mesh(const Vec3d& q) const {
    Eigen::Vector3d v = R.transpose() * Eigen::Vector3d(q[0], q[1], q[2]);
    return {v[0] + mean[0], v[1] + mean[1], v[2] + mean[2]};
  }
  Vec3d dir_to_mesh(const Vec3d& q) const {
    Eigen::Vector3d v = R.transpose() * Eigen::Vector3d(q[0], q[1], q[2]);
    return {v[0], v[1], v[2]};
  }
};

struct Sample {
  Vec3d p;
  double w;
};

Frame principal_frame(const std::vector<Sample>& s) {
  Frame f;
  double wsum = 0;
  Eigen::Vector3d m = Eigen::Vector3d::Zero();
  for (const Sample& x : s) {
    m += x.w * Eigen::Vector3d(x.p[0], x.p[1], x.p[2]);
    wsum += x.w;
  }
  if (wsum <= 0) return f;
  m /= wsum;
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (const Sample& x : s) {
    Eigen::Vector3d d = Eigen::Vector3d(x.p[0], x.p[1], x.p[2]) - m;
    C += x.w * d * d.transpose();
  }
  C /= wsum;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C);
  f.mean = {m[0], m[1], m[2]};
  for (int k = 0; k < 3; ++k) {
    Eigen::Vector3d axis = es.eigenvectors().col(2 - k);  // descending variance
    double m3 = 0;
    for (const Sample& x : s) {
      double t = axis.dot(Eigen::Vector3d(x.p[0], x.p[1], x.p[2]) - m);
      m3 += x.w * t * t * t;
    }
    if (m3 < 0) axis = -axis;
    f.R.row(k) = axis.transpose();
  }
  return f;
}

// Mean distance (voxels) from the mirrored surface samples to the surface, via the distance grid.
double mirror_score(const Plane& pl, const std::vector<Sample>& s, const VoxelGrid& g, const std::vector<double>& d2) {
  double sum = 0, wsum = 0;
  for (const Sample& x : s) {
    Vec3d m = pl.mirror(x.p);
    int32_t c[3];
    double outside = 0;
    for (int k = 0; k < 3; ++k) {
      double f = (m[size_t(k)] - g.origin[size_t(k)]) / g.h;
      int32_t i = int32_t(std::floor(f));
      if (i < 0) outside += -f, i = 0;
      if (i >= g.dims[size_t(k)]) outside += f - g.dims[size_t(k)], i = g.dims[size_t(k)] - 1;
      c[k] = i;
    }
    sum += x.w * (std::sqrt(d2[size_t(g.index(c[0], c[1], c[2]))]) + outside);
    wsum += x.w;
  }
  return wsum > 0 ? sum / wsum : 1e30;
}

Plane find_symmetry(const std::vector<Sample>& s, const VoxelGrid& shell, const Vec3d& box_center, double* score) {
  VoxelGrid empty_is_surface = shell;
  for (auto& v : empty_is_surface.v) v = v ? 0 : 1;
  auto d2 = squared_distance_to_empty(empty_is_surface);
  Plane best;
  double best_score = 1e30;
  for (int k = 0; k < 3; ++k) {
    Plane p;
    p.n = {0, 0, 0};
    p.n[size_t(k)] = 1;
    p.d = box_center[size_t(k)];
    double sc = mirror_score(p, s, shell, d2);
    // Local refinement: tilt the normal about the two other axes and shift the plane.
    for (double step : {4.0, 2.0, 1.0, 0.5}) {
      const double a = step * M_PI / 180.0;
      for (bool improved = true; improved;) {
        improved = false;
        for (int t = 0; t < 6; ++t) {
          Plane q = p;
          if (t < 4) {
            int axis = (k + 1 + t / 2) % 3;
            double sgn = (t % 2) ? -1 : 1;
            Vec3d n = p.n;
            n[size_t(axis)] += sgn * std::tan(a);
            double l = norm(n);
            q.n = mul(n, 1 / l);
            q.d = dot(q.n, p.project(box_center));
          } else {
            q.d += (t == 4 ? 1 : -1) * shell.h * step / 4;
          }
          double qs = mirror_score(q, s, shell, d2);
          if (qs < sc - 1e-9) {
            sc = qs;
            p = q;
            improved = true;
          }
        }
      }
    }
    if (sc < best_score) {
      best_score = sc;
      best = p;
    }
  }
  *score = best_score;
  return best;
}

// A node of the animation tree: a graph node (branch point, end, root, or a part's attachment
// point) and the branch from its parent that leads to it.
struct TreeNode {
  Point at;
  int32_t parent = -1;
  std::vector<Point> path;  // interior points from the parent to this node
  bool link = false;        // joins a separate part to the main one (a straight bone)
  int side = 0;             // -1, 0 (on the plane), +1
  int32_t partner = -1;     // mirrored tree node
  int32_t part = 0;
  std::vector<int32_t> children;
};

// Splits an edge at interior point `i`, returning the new node.
int32_t split_edge(SkeletonGraph& g, int32_t ei, size_t i) {
  SkeletonGraph::Edge e = g.edges[size_t(ei)];
  g.edges[size_t(ei)].alive = false;
  int32_t n = int32_t(g.nodes.size());
  g.nodes.push_back({e.pts[i], true});
  g.edges.push_back({e.a, n, {e.pts.begin(), e.pts.begin() + long(i)}, true});
  g.edges.push_back({n, e.b, {e.pts.begin() + long(i) + 1, e.pts.end()}, true});
  return n;
}

// Location of a point on the graph: a node, or interior point i of an edge.
struct GraphSpot {
  int32_t node = -1, edge = -1;
  size_t index = 0;
};

int32_t materialize(SkeletonGraph& g, const GraphSpot& s) { return s.node >= 0 ? s.node : split_edge(g, s.edge, s.index); }

// Douglas-Peucker on (position, radius): the indices kept between first and last.
void simplify(const std::vector<Point>& p, size_t i, size_t j, double tol, std::vector<size_t>& keep) {
  if (j <= i + 1) return;
  Vec3d ab = sub(p[j].p, p[i].p);
  double l2 = dot(ab, ab);
  double worst = -1;
  size_t at = i;
  for (size_t k = i + 1; k < j; ++k) {
    double t = l2 > 0 ? std::clamp(dot(sub(p[k].p, p[i].p), ab) / l2, 0.0, 1.0) : 0.0;
    Vec3d q = add(p[i].p, mul(ab, t));
    double dr = p[k].r - (p[i].r + t * (p[j].r - p[i].r));
    double dev = std::sqrt(dot(sub(p[k].p, q), sub(p[k].p, q)) + dr * dr);
    if (dev > worst) {
      worst = dev;
      at = k;
    }
  }
  if (worst <= tol) return;
  simplify(p, i, at, tol, keep);
  keep.push_back(at);
  simplify(p, at, j, tol, keep);
}

// Interior joints along a branch (first and last points are the joints at its ends).
std::vector<Vec3d> resample(std::vector<Point> p, double tol, double max_seg) {
  std::vector<Vec3d> out;
  if (p.size() < 2) return out;
  // Voxel staircases would read as direction changes: smooth the interior a little first.
  for (int pass = 0; pass < 3; ++pass) {
    std::vector<Point> q = p;
    for (size_t k = 1; k + 1 < p.size(); ++k)
      for (int c = 0; c < 3; ++c)
        q[k].p[size_t(c)] = 0.25 * p[k - 1].p[size_t(c)] + 0.5 * p[k].p[size_t(c)] + 0.25 * p[k + 1].p[size_t(c)];
    p = q;
  }
  std::vector<size_t> keep{0};
  simplify(p, 0, p.size() - 1, tol, keep);
  keep.push_back(p.size() - 1);
  std::vector<double> arc(p.size(), 0);
  for (size_t k = 1; k < p.size(); ++k) arc[k] = arc[k - 1] + dist(p[k - 1].p, p[k].p);
  auto at_arc = [&](double s) {
    size_t k = size_t(std::upper_bound(arc.begin(), arc.end(), s) - arc.begin());
    k = std::clamp<size_t>(k, 1, p.size() - 1);
    double span = arc[k] - arc[k - 1];
    double t = span > 0 ? (s - arc[k - 1]) / span : 0;
    return add(p[k - 1].p, mul(sub(p[k].p, p[k - 1].p), t));
  };
  for (size_t s = 0; s + 1 < keep.size(); ++s) {
    double a = arc[keep[s]], b = arc[keep[s + 1]];
    int pieces = std::max(1, int(std::ceil((b - a) / max_seg - 1e-9)));
    for (int q = 1; q < pieces; ++q) out.push_back(at_arc(a + (b - a) * q / pieces));
    if (s + 2 < keep.size()) out.push_back(p[keep[s + 1]].p);
  }
  return out;
}

}  // namespace

std::array<double, 3> SymmetryPlane::mirror(const std::array<double, 3>& p) const {
  double t = normal[0] * p[0] + normal[1] * p[1] + normal[2] * p[2] - offset;
  return {p[0] - 2 * t * normal[0], p[1] - 2 * t * normal[1], p[2] - 2 * t * normal[2]};
}

GeometricSkeletonResult geometric_skeleton_full(const Mesh& mesh, const GeometricSkeletonOptions& o) {
  const char* where = "geometric_skeleton";
  PUP_CHECK(!mesh.triangles.empty(), where, "mesh '", mesh.source, "' has no triangles");
  PUP_CHECK(o.resolution >= 8 && o.resolution <= 1024, where, "resolution: got ", o.resolution, ", expected 8..1024");
  PUP_CHECK(o.joints >= 0, where, "joints: got ", o.joints, ", expected >= 0");
  auto progress = [&](float f) {
    if (o.progress) o.progress(f);
  };
  const int64_t nv = mesh.num_vertices();
  std::vector<Vec3d> pos(static_cast<size_t>(nv));
  for (int64_t i = 0; i < nv; ++i) {
    const Vec3& p = mesh.positions[size_t(i)];
    PUP_CHECK(std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]), where, "mesh '", mesh.source,
              "': vertex ", i, " is not finite");
    pos[size_t(i)] = {p[0], p[1], p[2]};
  }
  std::vector<Sample> samples;
  samples.reserve(mesh.triangles.size());
  for (size_t f = 0; f < mesh.triangles.size(); ++f) {
    const Tri& t = mesh.triangles[f];
    for (int k = 0; k < 3; ++k)
      PUP_CHECK(t[size_t(k)] >= 0 && t[size_t(k)] < nv, where, "mesh '", mesh.source, "': triangle ", f,
                " index: got ", t[size_t(k)], ", expected < ", nv);
    const Vec3d &a = pos[size_t(t[0])], &b = pos[size_t(t[1])], &c = pos[size_t(t[2])];
    Vec3d e1 = sub(b, a), e2 = sub(c, a);
    Vec3d n{e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
    samples.push_back({mul(add(add(a, b), c), 1.0 / 3.0), 0.5 * norm(n)});
  }
  Frame frame = principal_frame(samples);
  std::vector<Vec3d> q(pos.size());
  Vec3d lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
  std::vector<char> used(pos.size(), 0);
  for (const Tri& t : mesh.triangles)
    for (int32_t v : t) used[size_t(v)] = 1;
  for (size_t i = 0; i < pos.size(); ++i) {
    q[i] = frame.to_frame(pos[i]);
    if (!used[i]) continue;
    for (int k = 0; k < 3; ++k) {
      lo[size_t(k)] = std::min(lo[size_t(k)], q[i][size_t(k)]);
      hi[size_t(k)] = std::max(hi[size_t(k)], q[i][size_t(k)]);
    }
  }
  for (Sample& s : samples) s.p = frame.to_frame(s.p);
  const double extent = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
  PUP_CHECK(extent > 0, where, "mesh '", mesh.source, "' has zero extent");
  const double h = extent / o.resolution;
  const int margin = 2 + std::max(0, o.close_iterations);
  std::array<int32_t, 3> dims{};
  Vec3d origin{}, box_center{};
  for (int k = 0; k < 3; ++k) {
    box_center[size_t(k)] = 0.5 * (lo[size_t(k)] + hi[size_t(k)]);
    dims[size_t(k)] = int32_t(std::ceil((hi[size_t(k)] - lo[size_t(k)]) / h - 1e-9)) + 2 * margin;
    origin[size_t(k)] = box_center[size_t(k)] - 0.5 * dims[size_t(k)] * h;
  }
  VoxelGrid shell = voxelize_surface(q, mesh.triangles, origin, h, dims);
  progress(0.1f);
  VoxelGrid solid = solid_from_shell(shell, std::max(0, o.close_iterations));
  progress(0.2f);

  GeometricSkeletonResult res;
  res.voxel_size = h;
  Plane plane;
  bool symmetric = false;
  if (o.symmetry) {
    double score = 0;
    plane = find_symmetry(samples, shell, box_center, &score);
    symmetric = score <= o.symmetry_tolerance;
    res.symmetry.found = symmetric;
    res.symmetry.score = score;
    Vec3d nm = frame.dir_to_mesh(plane.n);
    res.symmetry.normal = nm;
    res.symmetry.offset = dot(nm, frame.to_mesh(plane.project({0, 0, 0})));
  }
  progress(0.3f);

  CurveSkeletonOptions co;
  co.prune_factor = o.prune_factor;
  co.progress = [&](float f) { progress(0.3f + 0.5f * f); };
  SkeletonGraph g = curve_skeleton(solid, co);
  // Voxel index units -> principal frame.
  auto to_q = [&](Point& p) {
    for (int k = 0; k < 3; ++k) p.p[size_t(k)] = origin[size_t(k)] + (p.p[size_t(k)] + 0.5) * h;
    p.r *= h;
  };
  for (auto& n : g.nodes) to_q(n.at);
  for (auto& e : g.edges)
    for (auto& p : e.pts) to_q(p);
  progress(0.8f);

  // Parts: connected pieces of the graph, the main one the bulkiest (sum of r^2 along it).
  std::vector<int32_t> comp(g.nodes.size(), -1);
  auto inc = g.incident();
  int32_t ncomp = 0;
  for (size_t s = 0; s < g.nodes.size(); ++s) {
    if (!g.nodes[s].alive || comp[s] >= 0) continue;
    std::vector<int32_t> stack{int32_t(s)};
    comp[s] = ncomp;
    while (!stack.empty()) {
      int32_t n = stack.back();
      stack.pop_back();
      for (int32_t ei : inc[size_t(n)]) {
        const auto& e = g.edges[size_t(ei)];
        int32_t m = e.a == n ? e.b : e.a;
        if (comp[size_t(m)] < 0) {
          comp[size_t(m)] = ncomp;
          stack.push_back(m);
        }
      }
    }
    ++ncomp;
  }
  PUP_CHECK(ncomp > 0, where, "mesh '", mesh.source, "': the voxel skeleton is empty (resolution ", o.resolution, ")");
  std::vector<double> bulk(size_t(ncomp), 0);
  for (size_t n = 0; n < g.nodes.size(); ++n)
    if (g.nodes[n].alive) bulk[size_t(comp[n])] += g.nodes[n].at.r * g.nodes[n].at.r * h;
  for (const auto& e : g.edges) {
    if (!e.alive) continue;
    auto p = g.polyline(e);
    for (size_t k = 1; k < p.size(); ++k) bulk[size_t(comp[size_t(e.a)])] += p[k].r * p[k].r * dist(p[k - 1].p, p[k].p);
  }
  int32_t main = int32_t(std::max_element(bulk.begin(), bulk.end()) - bulk.begin());

  // Every candidate spot of a part (nodes and branch interiors).
  auto spots_of = [&](int32_t c, const std::function<void(const GraphSpot&, const Point&)>& fn) {
    for (size_t n = 0; n < g.nodes.size(); ++n)
      if (g.nodes[n].alive && comp[n] == c) fn({int32_t(n), -1, 0}, g.nodes[n].at);
    for (size_t ei = 0; ei < g.edges.size(); ++ei) {
      const auto& e = g.edges[ei];
      if (!e.alive || comp[size_t(e.a)] != c) continue;
      for (size_t i = 0; i < e.pts.size(); ++i) fn({-1, int32_t(ei), i}, e.pts[i]);
    }
  };
  // Root: thick and central (near the solid's centroid and, when symmetric, on the plane).
  Vec3d centroid{0, 0, 0};
  {
    double cnt = 0;
    for (int64_t x = 0; x < solid.size(); ++x)
      if (solid.v[size_t(x)]) {
        centroid = add(centroid, solid.center(x));
        cnt += 1;
      }
    if (cnt > 0) centroid = mul(centroid, 1.0 / cnt);
  }
  double rmax = 1e-12;
  spots_of(main, [&](const GraphSpot&, const Point& p) { rmax = std::max(rmax, p.r); });
  GraphSpot root_spot;
  double best = -1e300;
  Point root_pt;
  spots_of(main, [&](const GraphSpot& s, const Point& p) {
    double sc = p.r / rmax - dist(p.p, centroid) / extent;
    if (symmetric) sc -= 2 * std::abs(plane.signed_distance(p.p)) / extent;
    if (sc > best) {
      best = sc;
      root_spot = s;
      root_pt = p;
    }
  });
  // Prefer a branch point when one lies within the root's own thickness.
  {
    auto deg = g.degrees();
    double bestd = std::max(root_pt.r, 2 * h);
    for (size_t n = 0; n < g.nodes.size(); ++n) {
      if (!g.nodes[n].alive || comp[n] != main || deg[n] < 3) continue;
      double d = dist(g.nodes[n].at.p, root_pt.p);
      if (d <= bestd) {
        bestd = d;
        root_spot = {int32_t(n), -1, 0};
      }
    }
  }

  std::vector<TreeNode> tree;
  std::vector<int32_t> tree_of;  // graph node -> tree node
  // Grows the tree of one part from graph node `start` (BFS, branches in edge order).
  auto grow = [&](int32_t start, int32_t parent_tree, bool link, int32_t part) {
    tree_of.resize(g.nodes.size(), -1);
    auto incd = g.incident();
    TreeNode t;
    t.at = g.nodes[size_t(start)].at;
    t.parent = parent_tree;
    t.link = link;
    t.part = part;
    tree_of[size_t(start)] = int32_t(tree.size());
    tree.push_back(t);
    std::vector<int32_t> queue{start};
    for (size_t qi = 0; qi < queue.size(); ++qi) {
      int32_t n = queue[qi];
      for (int32_t ei : incd[size_t(n)]) {
        const auto& e = g.edges[size_t(ei)];
        int32_t m = e.a == n ? e.b : e.a;
        if (tree_of[size_t(m)] >= 0) continue;
        TreeNode c;
        c.at = g.nodes[size_t(m)].at;
        c.parent = tree_of[size_t(n)];
        c.path = e.pts;
        if (e.a != n) std::reverse(c.path.begin(), c.path.end());
        c.part = part;
        tree_of[size_t(m)] = int32_t(tree.size());
        tree.push_back(c);
        queue.push_back(m);
      }
    }
  };
  // Splitting an edge adds a node (and an edge starting at it): it belongs to the edge's part, and
  // comp must cover it before spots_of() looks at the graph again.
  auto place = [&](const GraphSpot& sp) {
    int32_t c = sp.node >= 0 ? comp[size_t(sp.node)] : comp[size_t(g.edges[size_t(sp.edge)].a)];
    int32_t n = materialize(g, sp);
    comp.resize(g.nodes.size(), c);
    return n;
  };
  grow(place(root_spot), -1, false, 0);
  // Other parts, largest first, each rooted at its spot nearest the tree so far.
  std::vector<int32_t> others;
  for (int32_t c = 0; c < ncomp; ++c)
    if (c != main && bulk[size_t(c)] >= o.min_part_fraction * bulk[size_t(main)]) others.push_back(c);
  std::stable_sort(others.begin(), others.end(), [&](int32_t a, int32_t b) { return bulk[size_t(a)] > bulk[size_t(b)]; });
  const size_t main_nodes = tree.size();
  int32_t part_id = 1;
  for (int32_t c : others) {
    double bd = 1e300;
    GraphSpot spot;
    int32_t attach = 0;
    spots_of(c, [&](const GraphSpot& s, const Point& p) {
      for (size_t t = 0; t < main_nodes; ++t) {
        double d = dist(p.p, tree[t].at.p);
        if (d < bd) {
          bd = d;
          spot = s;
          attach = int32_t(t);
        }
      }
    });
    grow(place(spot), attach, true, part_id++);
  }
  res.parts = part_id;
  for (size_t t = 0; t < tree.size(); ++t)
    if (tree[t].parent >= 0) tree[size_t(tree[t].parent)].children.push_back(int32_t(t));

  // Symmetry: sides, pairs and exact mirror images (tree order is parents first).
  if (symmetric) {
    for (size_t t = 0; t < tree.size(); ++t) {
      TreeNode& n = tree[t];
      double sd = plane.signed_distance(n.at.p);
      double tol_c = std::max(2 * h, 0.5 * n.at.r);
      if (n.parent < 0) {
        n.side = 0;
      } else {
        const TreeNode& p = tree[size_t(n.parent)];
        n.side = p.side != 0 ? p.side : (std::abs(sd) <= tol_c ? 0 : (sd > 0 ? 1 : -1));
      }
    }
    for (size_t t = 0; t < tree.size(); ++t) {
      TreeNode& a = tree[t];
      if (a.side != 1 || a.partner >= 0) continue;
      int32_t want_parent = a.parent < 0 ? -1 : (tree[size_t(a.parent)].side == 0 ? a.parent : tree[size_t(a.parent)].partner);
      if (want_parent < 0 && a.parent >= 0) continue;
      Vec3d ma = plane.mirror(a.at.p);
      double bd = 1e300;
      int32_t bi = -1;
      for (size_t u = 0; u < tree.size(); ++u) {
        const TreeNode& b = tree[u];
        if (b.side != -1 || b.partner >= 0 || b.parent != want_parent || b.link != a.link) continue;
        double d = dist(ma, b.at.p);
        if (d < bd) {
          bd = d;
          bi = int32_t(u);
        }
      }
      if (bi < 0 || bd > 4 * h + 0.5 * (a.at.r + tree[size_t(bi)].at.r)) continue;
      TreeNode& b = tree[size_t(bi)];
      a.partner = bi;
      b.partner = int32_t(t);
    }
    for (size_t t = 0; t < tree.size(); ++t) {
      TreeNode& a = tree[t];
      if (a.side == 0) {
        a.at.p = plane.project(a.at.p);
        if (a.parent >= 0 && tree[size_t(a.parent)].side == 0)
          for (auto& p : a.path) p.p = plane.project(p.p);
      } else if (a.side == 1 && a.partner >= 0) {
        TreeNode& b = tree[size_t(a.partner)];
        a.at.p = mul(add(a.at.p, plane.mirror(b.at.p)), 0.5);
        a.at.r = b.at.r = 0.5 * (a.at.r + b.at.r);
        b.at.p = plane.mirror(a.at.p);
        b.path = a.path;
        for (auto& p : b.path) p.p = plane.mirror(p.p);
      }
    }
  }

  // Joints along branches; `scale` trades joint count for fidelity.
  std::vector<double> radii;
  for (const auto& t : tree) radii.push_back(t.at.r);
  for (const auto& t : tree)
    for (const auto& p : t.path) radii.push_back(p.r);
  std::nth_element(radii.begin(), radii.begin() + long(radii.size() / 2), radii.end());
  const double r_med = std::max(radii[radii.size() / 2], h);
  auto interior_joints = [&](double scale) {
    std::vector<std::vector<Vec3d>> out(tree.size());
    for (size_t t = 0; t < tree.size(); ++t) {
      const TreeNode& n = tree[t];
      if (n.parent < 0 || n.link) continue;
      if (n.side == -1 && n.partner >= 0) continue;  // filled from the partner below
      std::vector<Point> p{tree[size_t(n.parent)].at};
      p.insert(p.end(), n.path.begin(), n.path.end());
      p.push_back(n.at);
      out[t] = resample(p, scale * std::max(0.6 * r_med, 1.5 * h), scale * 0.12 * extent);
      if (symmetric && n.side == 0)
        for (auto& x : out[t]) x = plane.project(x);
    }
    for (size_t t = 0; t < tree.size(); ++t) {
      const TreeNode& n = tree[t];
      if (n.side == -1 && n.partner >= 0) {
        out[t] = out[size_t(n.partner)];
        for (auto& x : out[t]) x = plane.mirror(x);
      }
    }
    return out;
  };
  auto count = [&](const std::vector<std::vector<Vec3d>>& in) {
    size_t c = tree.size();
    for (const auto& v : in) c += v.size();
    return c;
  };
  double scale = o.detail == GeometricSkeletonOptions::Detail::Low ? 2.0
                 : o.detail == GeometricSkeletonOptions::Detail::High ? 0.5
                                                                        : 1.0;
  if (o.joints > 0) {
    // The count falls as the scale grows: bisect in log scale, keep the closest.
    double a = std::log(0.02), b = std::log(50.0);
    long best_gap = -1;
    for (int it = 0; it < 40; ++it) {
      double m = 0.5 * (a + b);
      long c = long(count(interior_joints(std::exp(m))));
      long gap = std::labs(c - o.joints);
      if (best_gap < 0 || gap < best_gap) {
        best_gap = gap;
        scale = std::exp(m);
      }
      if (c == o.joints) break;
      if (c > o.joints) a = m;
      else b = m;
    }
  }
  auto inner = interior_joints(scale);

  // Names: chains of the tree with their side, the central path from the root is the spine.
  std::vector<std::string> base(tree.size());
  std::vector<char> on_spine(tree.size(), 0);
  {
    // Longest run of central (or, without symmetry, any) branches from the root.
    std::vector<double> reach(tree.size(), 0);
    std::vector<int32_t> next(tree.size(), -1);
    for (size_t t = tree.size(); t-- > 0;) {
      const TreeNode& n = tree[t];
      for (int32_t c : n.children) {
        const TreeNode& ch = tree[size_t(c)];
        if (ch.side != 0 || ch.link) continue;
        double l = dist(n.at.p, ch.at.p) + reach[size_t(c)];
        if (l > reach[t]) {
          reach[t] = l;
          next[t] = c;
        }
      }
    }
    for (int32_t t = next[0]; t >= 0; t = next[size_t(t)]) on_spine[size_t(t)] = 1;
  }
  std::map<std::string, int> counters;
  std::vector<std::string> unit(tree.size());
  std::vector<int> first_index(tree.size(), 0);
  int spine_count = 0;
  for (size_t t = 0; t < tree.size(); ++t) {
    const TreeNode& n = tree[t];
    if (n.parent < 0) continue;
    if (on_spine[t]) {
      unit[t] = "spine";
      first_index[t] = spine_count;
      spine_count += int(inner[t].size()) + 1;
      continue;
    }
    if (n.side == -1 && n.partner >= 0) continue;  // named with its partner
    const TreeNode& p = tree[size_t(n.parent)];
    std::string b;
    if (n.link) b = "part";
    else if (n.side == 0) b = symmetric ? "center" : "chain";
    else if (n.partner < 0) b = "limb";
    else if (p.side != 0) b = "digit";
    else {
      // Only the names look at `up` (glTF's +Y by default): a pair hanging down is a pair of legs.
      Vec3d dir = frame.dir_to_mesh(sub(n.at.p, p.at.p));
      double len = norm(dir), ul = norm(o.up);
      b = (len > 0 && ul > 0 && dot(dir, o.up) < -0.5 * len * ul) ? "leg" : "arm";
    }
    int k = ++counters[b];
    std::string u = k == 1 ? b : b + std::to_string(k);
    if (n.side != 0 && n.partner >= 0) {
      unit[t] = u + "_L";
      unit[size_t(n.partner)] = u + "_R";
    } else {
      unit[t] = u;
    }
  }

  // Assemble: per tree node, its interior joints then itself.
  Skeleton& s = res.skeleton;
  std::vector<int32_t> joint_of(tree.size(), -1);
  std::vector<std::vector<int32_t>> inner_ids(tree.size());
  std::set<std::string> taken;
  auto add_joint = [&](const std::string& name, const Vec3d& p, int32_t parent) {
    std::string nm = name;
    while (!taken.insert(nm).second) nm += "_b";
    s.names.push_back(nm);
    Vec3d m = frame.to_mesh(p);
    s.joints.push_back({float(m[0]), float(m[1]), float(m[2])});
    s.parents.push_back(parent);
    return int32_t(s.joints.size()) - 1;
  };
  for (size_t t = 0; t < tree.size(); ++t) {
    const TreeNode& n = tree[t];
    if (n.parent < 0) {
      joint_of[t] = add_joint("root", n.at.p, -1);
      continue;
    }
    int32_t parent = joint_of[size_t(n.parent)];
    int idx = first_index[t];
    for (const Vec3d& x : inner[t]) {
      parent = add_joint(unit[t] + "_" + std::to_string(idx++), x, parent);
      inner_ids[t].push_back(parent);
    }
    joint_of[t] = add_joint(unit[t] + "_" + std::to_string(idx), n.at.p, parent);
  }
  res.mirror.assign(s.joints.size(), -1);
  if (symmetric)
    for (size_t t = 0; t < tree.size(); ++t) {
      const TreeNode& n = tree[t];
      if (n.side == 0) {
        res.mirror[size_t(joint_of[t])] = joint_of[t];
        if (n.parent >= 0 && tree[size_t(n.parent)].side == 0)
          for (int32_t j : inner_ids[t]) res.mirror[size_t(j)] = j;
      } else if (n.partner >= 0) {
        res.mirror[size_t(joint_of[t])] = joint_of[size_t(n.partner)];
        for (size_t k = 0; k < inner_ids[t].size(); ++k) res.mirror[size_t(inner_ids[t][k])] = inner_ids[size_t(n.partner)][k];
      }
    }
  validate(s, where);
  progress(1.0f);
  return res;
}

Skeleton geometric_skeleton(const Mesh& mesh, const GeometricSkeletonOptions& options) {
  return geometric_skeleton_full(mesh, options).skeleton;
}

}  // namespace pup::rig
