#include "rig/curve_skeleton.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <set>
#include <utility>

namespace pup::rig {

namespace {

// The 26 neighbour offsets (slot s in 0..25 maps to cube position pos[s] in 0..26, centre 13
// skipped) and their adjacency masks, built once.
struct NeighborTables {
  int pos[26];
  int off[26][3];
  uint32_t adj26[26];  // 26-adjacent slots
  uint32_t adj6[26];   // 6-adjacent slots, both within the 18-neighbourhood
  uint32_t n18 = 0;    // slots in the 18-neighbourhood (not corners)
  uint32_t n6 = 0;     // face slots
  NeighborTables() {
    int s = 0;
    for (int p = 0; p < 27; ++p) {
      if (p == 13) continue;
      pos[s] = p;
      off[s][0] = p / 9 - 1;
      off[s][1] = (p / 3) % 3 - 1;
      off[s][2] = p % 3 - 1;
      ++s;
    }
    for (int a = 0; a < 26; ++a) {
      int l1 = std::abs(off[a][0]) + std::abs(off[a][1]) + std::abs(off[a][2]);
      if (l1 <= 2) n18 |= 1u << a;
      if (l1 == 1) n6 |= 1u << a;
      adj26[a] = adj6[a] = 0;
    }
    for (int a = 0; a < 26; ++a)
      for (int b = 0; b < 26; ++b) {
        if (a == b) continue;
        int dx = std::abs(off[a][0] - off[b][0]), dy = std::abs(off[a][1] - off[b][1]), dz = std::abs(off[a][2] - off[b][2]);
        if (std::max({dx, dy, dz}) == 1) adj26[a] |= 1u << b;
        if (dx + dy + dz == 1 && (n18 >> a & 1) && (n18 >> b & 1)) adj6[a] |= 1u << b;
      }
  }
};

const NeighborTables& tables() {
  static const NeighborTables t;
  return t;
}

// The connected component of `set` containing slot `seed` under `adj`.
uint32_t component(uint32_t set, int seed, const uint32_t* adj) {
  uint32_t comp = 1u << seed, frontier = comp;
  while (frontier) {
    uint32_t next = 0;
    for (uint32_t f = frontier; f; f &= f - 1) next |= adj[__builtin_ctz(f)];
    next &= set & ~comp;
    comp |= next;
    frontier = next;
  }
  return comp;
}

void gather(const VoxelGrid& g, const std::vector<uint8_t>& v, int64_t idx, uint8_t nb[27]) {
  auto c = g.coords(idx);
  const auto& t = tables();
  bool interior = c[0] > 0 && c[1] > 0 && c[2] > 0 && c[0] + 1 < g.dims[0] && c[1] + 1 < g.dims[1] && c[2] + 1 < g.dims[2];
  nb[13] = v[size_t(idx)];
  for (int s = 0; s < 26; ++s) {
    int32_t i = c[0] + t.off[s][0], j = c[1] + t.off[s][1], k = c[2] + t.off[s][2];
    nb[t.pos[s]] = (interior || g.inside(i, j, k)) ? v[size_t(g.index(i, j, k))] : 0;
  }
}

double dist(const Vec3d& a, const Vec3d& b) {
  return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
}

struct UnionFind {
  std::vector<int32_t> p;
  explicit UnionFind(size_t n) : p(n) { std::iota(p.begin(), p.end(), 0); }
  int32_t find(int32_t x) {
    while (p[size_t(x)] != x) x = p[size_t(x)] = p[size_t(p[size_t(x)])];
    return x;
  }
  bool unite(int32_t a, int32_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return false;
    p[size_t(std::max(a, b))] = std::min(a, b);
    return true;
  }
};

}  // namespace

int count_neighbors(const uint8_t nb[27]) {
  int c = 0;
  for (int p = 0; p < 27; ++p)
    if (p != 13 && nb[p]) ++c;
  return c;
}

bool is_simple_point(const uint8_t nb[27]) {
  const auto& t = tables();
  uint32_t fg = 0;
  for (int s = 0; s < 26; ++s)
    if (nb[t.pos[s]]) fg |= 1u << s;
  if (!fg) return false;  // isolated voxel: removing it deletes a component
  // T26(object) == 1
  if (component(fg, __builtin_ctz(fg), t.adj26) != fg) return false;
  // T6(background in N18) == 1, counting only components that touch a face neighbour
  uint32_t bg = ~fg & ((1u << 26) - 1) & t.n18;
  uint32_t faces = bg & t.n6;
  if (!faces) return false;  // interior voxel: removing it opens a cavity
  uint32_t comp = component(bg, __builtin_ctz(faces), t.adj6);
  return (faces & ~comp) == 0;
}

VoxelGrid thin_curve_skeleton(const VoxelGrid& solid, const std::function<void(float)>& progress) {
  VoxelGrid g = solid;
  std::vector<int64_t> alive;
  for (int64_t x = 0; x < g.size(); ++x)
    if (g.v[size_t(x)]) alive.push_back(x);
  const double start = double(alive.size());
  static const int dirs[6][3] = {{0, 0, 1}, {0, 0, -1}, {0, 1, 0}, {0, -1, 0}, {1, 0, 0}, {-1, 0, 0}};
  std::vector<int64_t> cand;
  uint8_t nb[27];
  for (bool changed = true; changed;) {
    changed = false;
    for (const auto& d : dirs) {
      const int dpos = (d[0] + 1) * 9 + (d[1] + 1) * 3 + (d[2] + 1);
      cand.clear();
      for (int64_t x : alive) {
        gather(g, g.v, x, nb);
        if (nb[dpos]) continue;                  // not a border voxel in this direction
        if (count_neighbors(nb) <= 1) continue;  // curve end point
        if (is_simple_point(nb)) cand.push_back(x);
      }
      // Re-check in parity-subfield order: a plain scan order eats two-voxel ribbons from one end.
      auto parity = [&](int64_t x) {
        auto c = g.coords(x);
        return (c[0] & 1) | (c[1] & 1) << 1 | (c[2] & 1) << 2;
      };
      std::stable_sort(cand.begin(), cand.end(), [&](int64_t a, int64_t b) { return parity(a) < parity(b); });
      for (int64_t x : cand) {
        gather(g, g.v, x, nb);
        if (count_neighbors(nb) <= 1 || !is_simple_point(nb)) continue;
        g.v[size_t(x)] = 0;
        changed = true;
      }
      if (!cand.empty())
        alive.erase(std::remove_if(alive.begin(), alive.end(), [&](int64_t x) { return !g.v[size_t(x)]; }), alive.end());
    }
    if (progress && start > 0) progress(float(1.0 - double(alive.size()) / start));
  }
  return g;
}

std::vector<int32_t> SkeletonGraph::degrees() const {
  std::vector<int32_t> d(nodes.size(), 0);
  for (const Edge& e : edges)
    if (e.alive) {
      ++d[size_t(e.a)];
      ++d[size_t(e.b)];
    }
  return d;
}

std::vector<std::vector<int32_t>> SkeletonGraph::incident() const {
  std::vector<std::vector<int32_t>> inc(nodes.size());
  for (size_t i = 0; i < edges.size(); ++i)
    if (edges[i].alive) {
      inc[size_t(edges[i].a)].push_back(int32_t(i));
      if (edges[i].b != edges[i].a) inc[size_t(edges[i].b)].push_back(int32_t(i));
    }
  return inc;
}

std::vector<SkeletonGraph::Point> SkeletonGraph::polyline(const Edge& e) const {
  std::vector<Point> p;
  p.reserve(e.pts.size() + 2);
  p.push_back(nodes[size_t(e.a)].at);
  p.insert(p.end(), e.pts.begin(), e.pts.end());
  p.push_back(nodes[size_t(e.b)].at);
  return p;
}

double SkeletonGraph::length(const Edge& e) const {
  auto p = polyline(e);
  double l = 0;
  for (size_t i = 1; i < p.size(); ++i) l += dist(p[i - 1].p, p[i].p);
  return l;
}

SkeletonGraph skeleton_graph(const VoxelGrid& skel, const std::vector<double>& dist2) {
  SkeletonGraph g;
  const auto& t = tables();
  std::vector<int64_t> vox;
  for (int64_t x = 0; x < skel.size(); ++x)
    if (skel.v[size_t(x)]) vox.push_back(x);
  std::vector<int32_t> id(size_t(skel.size()), -1);
  for (size_t i = 0; i < vox.size(); ++i) id[size_t(vox[i])] = int32_t(i);
  std::vector<std::vector<int32_t>> nbrs(vox.size());
  for (size_t i = 0; i < vox.size(); ++i) {
    auto c = skel.coords(vox[i]);
    for (int s = 0; s < 26; ++s) {
      int32_t a = c[0] + t.off[s][0], b = c[1] + t.off[s][1], d = c[2] + t.off[s][2];
      if (!skel.inside(a, b, d)) continue;
      int32_t n = id[size_t(skel.index(a, b, d))];
      if (n >= 0) nbrs[i].push_back(n);
    }
  }
  auto point_of = [&](int32_t i) {
    auto c = skel.coords(vox[size_t(i)]);
    return SkeletonGraph::Point{{double(c[0]), double(c[1]), double(c[2])}, std::sqrt(dist2[size_t(vox[size_t(i)])])};
  };
  // Nodes: clusters of adjacent junction voxels (>= 3 neighbours), and every end or isolated voxel.
  std::vector<int32_t> node_of(vox.size(), -1);
  UnionFind uf(vox.size());
  for (size_t i = 0; i < vox.size(); ++i)
    if (nbrs[i].size() >= 3)
      for (int32_t n : nbrs[i])
        if (nbrs[size_t(n)].size() >= 3) uf.unite(int32_t(i), n);
  std::vector<int32_t> root_node(vox.size(), -1);
  std::vector<int32_t> cluster_size;
  auto make_nodes = [&](const std::vector<int32_t>& members) {
    for (int32_t i : members) {
      int32_t r = uf.find(i);
      if (root_node[size_t(r)] < 0) {
        root_node[size_t(r)] = int32_t(g.nodes.size());
        g.nodes.push_back({});
        g.nodes.back().at.p = {0, 0, 0};
        cluster_size.push_back(0);
      }
      int32_t n = root_node[size_t(r)];
      node_of[size_t(i)] = n;
      auto pt = point_of(i);
      auto& at = g.nodes[size_t(n)].at;
      for (int k = 0; k < 3; ++k) at.p[size_t(k)] += pt.p[size_t(k)];
      at.r = std::max(at.r, pt.r);
      ++cluster_size[size_t(n)];
    }
  };
  std::vector<int32_t> node_voxels;
  for (size_t i = 0; i < vox.size(); ++i)
    if (nbrs[i].size() != 2) node_voxels.push_back(int32_t(i));
  make_nodes(node_voxels);
  std::vector<char> visited(vox.size(), 0);
  std::set<std::pair<int32_t, int32_t>> direct;
  auto trace_from = [&](int32_t v) {
    for (int32_t u : nbrs[size_t(v)]) {
      if (node_of[size_t(u)] >= 0) {
        int32_t a = node_of[size_t(v)], b = node_of[size_t(u)];
        if (a != b && direct.insert(std::minmax(a, b)).second) g.edges.push_back({a, b, {}, true});
        continue;
      }
      if (visited[size_t(u)]) continue;
      SkeletonGraph::Edge e;
      e.a = node_of[size_t(v)];
      int32_t prev = v, cur = u;
      for (;;) {
        visited[size_t(cur)] = 1;
        e.pts.push_back(point_of(cur));
        int32_t next = nbrs[size_t(cur)][0] == prev ? nbrs[size_t(cur)][1] : nbrs[size_t(cur)][0];
        if (node_of[size_t(next)] >= 0) {
          e.b = node_of[size_t(next)];
          break;
        }
        if (visited[size_t(next)]) {  // cannot happen on a proper chain; end here defensively
          e.b = e.a;
          break;
        }
        prev = cur;
        cur = next;
      }
      g.edges.push_back(std::move(e));
    }
  };
  for (int32_t v : node_voxels) trace_from(v);
  // Rings without any node: promote one voxel of each.
  for (size_t i = 0; i < vox.size(); ++i) {
    if (visited[i] || node_of[i] >= 0) continue;
    make_nodes({int32_t(i)});
    visited[i] = 1;
    trace_from(int32_t(i));
  }
  for (size_t n = 0; n < g.nodes.size(); ++n)
    for (int k = 0; k < 3; ++k) g.nodes[n].at.p[size_t(k)] /= cluster_size[n];
  return g;
}

void break_cycles(SkeletonGraph& g) {
  std::vector<int32_t> order;
  std::vector<double> len(g.edges.size(), 0);
  for (size_t i = 0; i < g.edges.size(); ++i)
    if (g.edges[i].alive) {
      order.push_back(int32_t(i));
      len[i] = g.length(g.edges[i]);
    }
  std::stable_sort(order.begin(), order.end(), [&](int32_t a, int32_t b) { return len[size_t(a)] < len[size_t(b)]; });
  UnionFind uf(g.nodes.size());
  for (int32_t ei : order) {
    SkeletonGraph::Edge& e = g.edges[size_t(ei)];
    if (uf.unite(e.a, e.b)) continue;
    e.alive = false;
    if (e.pts.size() <= 2) continue;
    // Cut in the middle: two dangling branches, each ending at a new node.
    size_t mid = e.pts.size() / 2;
    SkeletonGraph::Edge first{e.a, int32_t(g.nodes.size()), {e.pts.begin(), e.pts.begin() + long(mid) - 1}, true};
    g.nodes.push_back({e.pts[mid - 1], true});
    SkeletonGraph::Edge second{int32_t(g.nodes.size()), e.b, {e.pts.begin() + long(mid) + 1, e.pts.end()}, true};
    g.nodes.push_back({e.pts[mid], true});
    uf.p.push_back(int32_t(uf.p.size()));
    uf.p.push_back(int32_t(uf.p.size()));
    g.edges.push_back(std::move(first));
    g.edges.push_back(std::move(second));
  }
}

void dissolve_degree_two(SkeletonGraph& g) {
  for (bool changed = true; changed;) {
    changed = false;
    auto inc = g.incident();
    for (size_t n = 0; n < g.nodes.size(); ++n) {
      if (!g.nodes[n].alive || inc[n].size() != 2) continue;
      SkeletonGraph::Edge& e1 = g.edges[size_t(inc[n][0])];
      SkeletonGraph::Edge& e2 = g.edges[size_t(inc[n][1])];
      if (!e1.alive || !e2.alive) continue;
      int32_t x = e1.a == int32_t(n) ? e1.b : e1.a;
      int32_t y = e2.a == int32_t(n) ? e2.b : e2.a;
      if (x == int32_t(n) || y == int32_t(n) || x == y) continue;  // loops stay (break_cycles cuts them)
      SkeletonGraph::Edge m{x, y, {}, true};
      std::vector<SkeletonGraph::Point> p1 = e1.pts, p2 = e2.pts;
      if (e1.a == int32_t(n)) std::reverse(p1.begin(), p1.end());  // now x -> n
      if (e2.b == int32_t(n)) std::reverse(p2.begin(), p2.end());  // now n -> y
      m.pts = p1;
      m.pts.push_back(g.nodes[n].at);
      m.pts.insert(m.pts.end(), p2.begin(), p2.end());
      e1.alive = e2.alive = false;
      g.nodes[n].alive = false;
      g.edges.push_back(std::move(m));
      changed = true;
      inc = g.incident();
    }
  }
}

// Thick junctions thin into clusters of branch points joined by short branches; each cluster
// becomes one node so spurs are measured from the junction's centre.
bool contract_junctions(SkeletonGraph& g) {
  bool any = false;
  for (bool changed = true; changed;) {
    changed = false;
    auto deg = g.degrees();
    for (auto& e : g.edges) {
      if (!e.alive || e.a == e.b || deg[size_t(e.a)] < 3 || deg[size_t(e.b)] < 3) continue;
      auto& na = g.nodes[size_t(e.a)].at;
      auto& nb = g.nodes[size_t(e.b)].at;
      if (g.length(e) >= 0.75 * std::max(na.r, nb.r)) continue;
      // Keep the thicker node's position: it is nearer the junction's centre.
      if (nb.r > na.r) na = nb;
      int32_t from = e.b, to = e.a;
      e.alive = false;
      g.nodes[size_t(from)].alive = false;
      for (auto& f : g.edges) {
        if (!f.alive) continue;
        if (f.a == from) f.a = to;
        if (f.b == from) f.b = to;
        if (f.a == f.b) f.alive = false;  // a loop inside the junction
      }
      changed = any = true;
      break;
    }
  }
  return any;
}

void prune_spurs(SkeletonGraph& g, double prune_factor) {
  dissolve_degree_two(g);
  for (bool changed = true; changed;) {
    changed = contract_junctions(g);
    auto deg = g.degrees();
    struct Cand {
      double ratio;
      int32_t edge, end, junction;
    };
    std::vector<Cand> cands;
    for (size_t i = 0; i < g.edges.size(); ++i) {
      const auto& e = g.edges[i];
      if (!e.alive || e.a == e.b) continue;
      for (int side = 0; side < 2; ++side) {
        int32_t end = side ? e.b : e.a, junc = side ? e.a : e.b;
        if (deg[size_t(end)] != 1 || deg[size_t(junc)] < 3) continue;
        double rj = std::max(g.nodes[size_t(junc)].at.r, 1.0);
        double reach = g.length(e) + g.nodes[size_t(end)].at.r;
        if (reach < prune_factor * rj) cands.push_back({reach / rj, int32_t(i), end, junc});
      }
    }
    std::stable_sort(cands.begin(), cands.end(), [](const Cand& a, const Cand& b) { return a.ratio < b.ratio; });
    for (const Cand& c : cands) {
      if (!g.edges[size_t(c.edge)].alive || deg[size_t(c.junction)] < 3) continue;
      g.edges[size_t(c.edge)].alive = false;
      g.nodes[size_t(c.end)].alive = false;
      --deg[size_t(c.junction)];
      changed = true;
    }
    if (changed) dissolve_degree_two(g);
  }
}

SkeletonGraph curve_skeleton(const VoxelGrid& solid, const CurveSkeletonOptions& options) {
  auto dist2 = squared_distance_to_empty(solid);
  VoxelGrid thin = thin_curve_skeleton(solid, options.progress);
  SkeletonGraph g = skeleton_graph(thin, dist2);
  break_cycles(g);
  prune_spurs(g, options.prune_factor);
  return g;
}

}  // namespace pup::rig
