#include "rig/skin_postprocess.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <set>
#include <sstream>

#include "core/error.h"
#include "core/ops/view.h"

namespace pup::rig {

namespace {

constexpr int32_t kLeaf = 8;

double dist2(const Vec3& a, const Vec3& b) {
  double s = 0;
  for (size_t k = 0; k < 3; ++k) {
    double d = double(a[k]) - double(b[k]);
    s += d * d;
  }
  return s;
}

// The better of two candidates under the tie rule (smaller distance, then smaller index).
bool better(double d, int64_t i, double best, int64_t best_i) { return d < best || (d == best && i < best_i); }

std::vector<std::string> split_ws(const std::string& line) {
  std::istringstream is(line);
  std::vector<std::string> out;
  std::string tok;
  while (is >> tok) out.push_back(tok);
  return out;
}

}  // namespace

// ---------------------------------------------------------------- nearest neighbours

PointKdTree::PointKdTree(std::vector<Vec3> points) : points_(std::move(points)) {
  PUP_CHECK(!points_.empty(), "PointKdTree", "points: got 0, expected at least one");
  PUP_CHECK(points_.size() < size_t(std::numeric_limits<int32_t>::max()), "PointKdTree", "points: got ",
            points_.size(), ", expected fewer than 2^31");
  for (size_t i = 0; i < points_.size(); ++i)
    for (size_t a = 0; a < 3; ++a)
      PUP_CHECK(std::isfinite(points_[i][a]), "PointKdTree", "point ", i, ": non-finite coordinate");
  order_.resize(points_.size());
  for (size_t i = 0; i < order_.size(); ++i) order_[i] = int32_t(i);
  nodes_.reserve(2 * points_.size() / kLeaf + 2);
  build(0, int32_t(points_.size()), 0);
}

int32_t PointKdTree::build(int32_t begin, int32_t end, int depth) {
  int32_t id = int32_t(nodes_.size());
  nodes_.push_back(Node{begin, end, -1, -1, -1, 0});
  if (end - begin <= kLeaf || depth > 60) return id;
  // Split the widest axis at the median.
  Vec3 lo = points_[size_t(order_[size_t(begin)])], hi = lo;
  for (int32_t i = begin; i < end; ++i)
    for (size_t a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], points_[size_t(order_[size_t(i)])][a]);
      hi[a] = std::max(hi[a], points_[size_t(order_[size_t(i)])][a]);
    }
  int axis = 0;
  for (int a = 1; a < 3; ++a)
    if (hi[size_t(a)] - lo[size_t(a)] > hi[size_t(axis)] - lo[size_t(axis)]) axis = a;
  if (hi[size_t(axis)] == lo[size_t(axis)]) return id;  // all points equal: one leaf
  int32_t mid = begin + (end - begin) / 2;
  std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                   [&](int32_t a, int32_t b) { return points_[size_t(a)][size_t(axis)] < points_[size_t(b)][size_t(axis)]; });
  float split = points_[size_t(order_[size_t(mid)])][size_t(axis)];
  int32_t l = build(begin, mid, depth + 1);
  int32_t r = build(mid, end, depth + 1);
  nodes_[size_t(id)].left = l;
  nodes_[size_t(id)].right = r;
  nodes_[size_t(id)].axis = int8_t(axis);
  nodes_[size_t(id)].split = split;
  return id;
}

void PointKdTree::search(int32_t id, const Vec3& q, double& best, int64_t& best_i) const {
  const Node& n = nodes_[size_t(id)];
  if (n.axis < 0) {
    for (int32_t k = n.begin; k < n.end; ++k) {
      int64_t i = order_[size_t(k)];
      double d = dist2(q, points_[size_t(i)]);
      if (better(d, i, best, best_i)) {
        best = d;
        best_i = i;
      }
    }
    return;
  }
  // Left holds coordinates <= split, right >= split.
  double diff = double(q[size_t(n.axis)]) - double(n.split);
  int32_t near = diff < 0 ? n.left : n.right, far = diff < 0 ? n.right : n.left;
  search(near, q, best, best_i);
  if (diff * diff <= best) search(far, q, best, best_i);  // <=: an equidistant lower index may sit there
}

int64_t PointKdTree::nearest(const Vec3& q) const {
  double best = std::numeric_limits<double>::infinity();
  int64_t best_i = std::numeric_limits<int64_t>::max();
  search(0, q, best, best_i);
  return best_i;
}

std::vector<int64_t> PointKdTree::nearest(const std::vector<Vec3>& queries) const {
  std::vector<int64_t> out(queries.size());
  const int64_t n = int64_t(queries.size());
#pragma omp parallel for schedule(static) if (n > 2048)
  for (int64_t i = 0; i < n; ++i) out[size_t(i)] = nearest(queries[size_t(i)]);
  return out;
}

std::vector<int64_t> nearest_points_naive(const std::vector<Vec3>& points, const std::vector<Vec3>& queries) {
  PUP_CHECK(!points.empty(), "nearest_points_naive", "points: got 0, expected at least one");
  std::vector<int64_t> out;
  for (const Vec3& q : queries) {
    double best = std::numeric_limits<double>::infinity();
    int64_t bi = 0;
    for (size_t i = 0; i < points.size(); ++i) {
      double d = dist2(q, points[i]);
      if (d < best) {  // strict: the first of equals wins
        best = d;
        bi = int64_t(i);
      }
    }
    out.push_back(bi);
  }
  return out;
}

std::vector<Vec3> tensor_points(const Tensor& xyz) {
  PUP_CHECK(xyz.defined() && xyz.dim() == 2 && xyz.size(1) >= 3, "tensor_points", "points: got ",
            xyz.defined() ? xyz.str() : std::string("undefined"), ", expected [N, >= 3]");
  std::vector<float> v = narrow(xyz, 1, 0, 3).to_vector<float>();
  std::vector<Vec3> p(size_t(xyz.size(0)));
  for (size_t i = 0; i < p.size(); ++i) p[i] = {v[i * 3], v[i * 3 + 1], v[i * 3 + 2]};
  return p;
}

// ---------------------------------------------------------------- weights

SkinWeights gather_vertex_weights(const Tensor& weights_in, const std::vector<int64_t>& nn, const Tensor& valid) {
  const char* kW = "gather_vertex_weights";
  Tensor weights = weights_in;
  if (weights.defined() && weights.dim() == 3 && weights.size(0) == 1) weights = select(weights, 0, 0);
  PUP_CHECK(weights.defined() && weights.dim() == 2, kW, "weights: got ",
            weights.defined() ? weights.str() : std::string("undefined"), ", expected [Q, Nj]");
  const int64_t Q = weights.size(0), Nj = weights.size(1);
  PUP_CHECK(valid.defined() && valid.dim() == 1 && valid.size(0) == Nj, kW, "valid mask: got ",
            valid.defined() ? valid.str() : std::string("undefined"), ", expected [", Nj, "]");
  std::vector<double> vm = valid.to_vector<double>();
  std::vector<int64_t> cols;
  for (int64_t j = 0; j < Nj; ++j)
    if (vm[size_t(j)] != 0) cols.push_back(j);
  std::vector<float> w = weights.to_vector<float>();
  SkinWeights out;
  out.num_vertices = int64_t(nn.size());
  out.num_joints = int32_t(cols.size());
  out.w.resize(nn.size() * cols.size());
  for (size_t v = 0; v < nn.size(); ++v) {
    PUP_CHECK(nn[v] >= 0 && nn[v] < Q, kW, "nn_index[", v, "]: got ", nn[v], ", expected in [0, ", Q, ")");
    for (size_t c = 0; c < cols.size(); ++c) out.w[v * cols.size() + c] = w[size_t(nn[v] * Nj + cols[c])];
  }
  return out;
}

std::vector<std::array<int64_t, 2>> edges_from_tensor(const Tensor& edges) {
  PUP_CHECK(edges.defined() && edges.dim() == 2 && edges.size(1) == 2, "edges_from_tensor", "edges: got ",
            edges.defined() ? edges.str() : std::string("undefined"), ", expected [E, 2]");
  std::vector<int64_t> e = edges.to_vector<int64_t>();
  std::vector<std::array<int64_t, 2>> out(size_t(edges.size(0)));
  for (size_t i = 0; i < out.size(); ++i) out[i] = {e[2 * i], e[2 * i + 1]};
  return out;
}

SkinWeights post_filter(const SkinWeights& w, const std::vector<std::array<int64_t, 2>>& edges, int num_ring) {
  const char* kW = "post_filter";
  PUP_CHECK(num_ring >= 0, kW, "num_ring: got ", num_ring, ", expected >= 0");
  const int64_t V = w.num_vertices;
  const size_t J = size_t(w.num_joints);
  std::vector<std::vector<int64_t>> adj(static_cast<size_t>(V));
  for (const auto& e : edges) {
    PUP_CHECK(e[0] >= 0 && e[0] < V && e[1] >= 0 && e[1] < V, kW, "edge (", e[0], ", ", e[1],
              "): expected vertex indices in [0, ", V, ")");
    adj[size_t(e[0])].push_back(e[1]);  // one direction only, as the reference builds it
  }
  SkinWeights out = w;
#pragma omp parallel for schedule(static) if (V > 4096)
  for (int64_t v = 0; v < V; ++v) {
    std::set<int64_t> visited{v}, ring{v}, all;
    for (int r = 0; r < num_ring; ++r) {
      std::set<int64_t> next;
      for (int64_t s : ring)
        for (int64_t nb : adj[size_t(s)])
          if (visited.insert(nb).second) next.insert(nb);
      all.insert(next.begin(), next.end());
      if (next.empty()) break;
      ring = std::move(next);
    }
    all.erase(v);
    if (all.empty()) continue;  // keeps its own row
    float* o = out.w.data() + size_t(v) * J;
    std::fill(o, o + J, 0.0f);
    for (int64_t nb : all)  // np.mean over axis 0: float32 running sums, then / count
      for (size_t j = 0; j < J; ++j) o[j] += w.w[size_t(nb) * J + j];
    for (size_t j = 0; j < J; ++j) o[j] /= float(all.size());
  }
  return out;
}

void threshold_and_renormalize(SkinWeights& w, float ratio, float eps) {
  const size_t J = size_t(w.num_joints);
  if (J == 0) return;
  for (int64_t v = 0; v < w.num_vertices; ++v) {
    float* r = w.w.data() + size_t(v) * J;
    float mx = *std::max_element(r, r + J);
    float thr = mx * ratio;
    float s = 0;
    for (size_t j = 0; j < J; ++j) {
      if (r[j] < thr) r[j] = 0.0f;
      s += r[j];
    }
    for (size_t j = 0; j < J; ++j) r[j] = r[j] / (s + eps);
  }
}

SkinPostOptions SkinPostOptions::generate(bool post_filter) {
  SkinPostOptions o;
  o.post_filter = post_filter;
  return o;
}

SkinPostOptions SkinPostOptions::evaluate(float filter_thre, bool post_filter) {
  SkinPostOptions o;
  o.post_filter = post_filter;
  o.threshold = filter_thre;
  o.small_cut = 1e-3f;
  o.eps = 1e-10f;
  return o;
}

SkinPostResult postprocess_skin(const Tensor& weights, const Tensor& query_xyz, const Tensor& vertices,
                                const Tensor& valid, const std::vector<std::array<int64_t, 2>>& edges,
                                const SkinPostOptions& o) {
  SkinPostResult r;
  PointKdTree tree(tensor_points(query_xyz));
  r.nn_index = tree.nearest(tensor_points(vertices));
  Tensor vm = valid.dim() == 2 && valid.size(0) == 1 ? select(valid, 0, 0) : valid;
  r.raw = gather_vertex_weights(weights, r.nn_index, vm);
  PUP_CHECK(r.raw.num_joints > 0, "postprocess_skin", "valid joints: got 0, expected at least one");
  r.filtered = r.raw;
  if (o.small_cut > 0)
    for (float& x : r.filtered.w)
      if (x < o.small_cut) x = 0.0f;
  if (o.post_filter) r.filtered = post_filter(r.filtered, edges, o.num_ring);
  r.weights = r.filtered;
  threshold_and_renormalize(r.weights, o.threshold, o.eps);
  return r;
}

// ---------------------------------------------------------------- RigNet text

std::string format_skin_txt(const std::string& rig_text, const SkinWeights& w) {
  std::vector<std::string> names;
  std::string kept;
  std::istringstream is(rig_text);
  std::string line;
  while (std::getline(is, line)) {
    auto t = split_ws(line);
    if (t.empty()) continue;
    if (t[0] == "joints" || t[0] == "root" || t[0] == "hier") kept += line + "\n";
    if (t[0] == "joints" && t.size() >= 2) names.push_back(t[1]);
  }
  PUP_CHECK(size_t(w.num_joints) <= names.size() || names.empty(), "format_skin_txt", "weight columns: got ",
            w.num_joints, ", expected at most the rig's ", names.size(), " joints");
  std::string out = kept;
  const size_t J = size_t(w.num_joints);
  char buf[64];
  for (int64_t v = 0; v < w.num_vertices; ++v) {
    const float* r = w.w.data() + size_t(v) * J;
    float s = 0;
    for (size_t j = 0; j < J; ++j) s += r[j];
    out += "skin " + std::to_string(v) + " ";
    for (size_t j = 0; j < J && j < names.size(); ++j) {
      float x = r[j] / s;
      if (double(x) > 1e-5) {  // numpy compares the float32 scalar with the Python float in double
        std::snprintf(buf, sizeof buf, "%.6f", double(x));
        out += names[j] + " " + buf + " ";
      }
    }
    out += "\n";
  }
  return out;
}

}  // namespace pup::rig
