#pragma once
// From the network's per-point weights to per-vertex skinning weights, as the reference's
// skinning/main.py (generate and evaluate) and utils/util.py do it:
//
//   nearest query point of every mesh vertex (cKDTree there, our k-d tree here)
//   -> that point's weights, valid joint columns only (file joint order)          [V, J]
//   (eval only) weights < 1e-3 -> 0
//   (optional) post_filter: mean over the 1-ring of *higher-index* neighbours (edges are stored
//              sorted and the adjacency is built one way only), the vertex itself excluded
//   -> zero weights < threshold * row max (0.35 generate, filter_thre 0.15 / 0.35 eval)
//   -> divide by the row sum (+1e-10 in eval, nothing in generate)
//   -> RigNet txt: the input's joints, root and hier lines, then 'skin' lines (%.6f, weights > 1e-5
//      after one more renormalisation)
//
// Arithmetic is float32 like the reference's numpy arrays; the threshold factor is the float32
// value of the literal (numpy casts the Python float to the array's type).
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::rig {

// Static 3-D k-d tree for nearest-point queries. Distances are squared Euclidean in double of
// the float coordinates; among equidistant points the lowest index wins.
class PointKdTree {
 public:
  explicit PointKdTree(std::vector<Vec3> points);
  int64_t size() const { return int64_t(points_.size()); }
  int64_t nearest(const Vec3& q) const;
  // One answer per query; parallel over queries (disjoint outputs, so thread-count independent).
  std::vector<int64_t> nearest(const std::vector<Vec3>& queries) const;

 private:
  struct Node {
    int32_t begin = 0, end = 0;     // range of order_ (leaves)
    int32_t left = -1, right = -1;  // children (inner nodes)
    int8_t axis = -1;
    float split = 0;
  };
  int32_t build(int32_t begin, int32_t end, int depth);
  void search(int32_t node, const Vec3& q, double& best, int64_t& best_i) const;
  std::vector<Vec3> points_;
  std::vector<int32_t> order_;
  std::vector<Node> nodes_;
};

// The brute-force twin the tree is tested against (same tie rule).
std::vector<int64_t> nearest_points_naive(const std::vector<Vec3>& points, const std::vector<Vec3>& queries);

// [N, >=3] f32/f64 tensor rows -> points (first three columns).
std::vector<Vec3> tensor_points(const Tensor& xyz);

// weights [Q, Nj] (or [1, Q, Nj]) picked at rows nn_index, columns where valid (bool / 0-1 [Nj]).
SkinWeights gather_vertex_weights(const Tensor& weights, const std::vector<int64_t>& nn_index, const Tensor& valid);

// post_filter(skin_weights, topology_edge, num_ring): edges [E][2] as stored (each edge gives
// the neighbour edge[1] to edge[0] only).
SkinWeights post_filter(const SkinWeights& w, const std::vector<std::array<int64_t, 2>>& edges, int num_ring = 1);
std::vector<std::array<int64_t, 2>> edges_from_tensor(const Tensor& edges);  // i64 [E, 2]

// In place: entries < ratio * row max -> 0, then rows divided by (row sum + eps).
void threshold_and_renormalize(SkinWeights& w, float ratio, float eps = 0.0f);

struct SkinPostOptions {
  bool post_filter = true;  // the demos pass --post_filter
  int num_ring = 1;
  float threshold = 0.35f;
  float small_cut = 0.0f;   // eval: weights < 1e-3 -> 0 before filtering
  float eps = 0.0f;         // eval: 1e-10 in the renormalisation

  static SkinPostOptions generate(bool post_filter = true);
  // evaluate(): filter_thre 0.15 (0.35 for the ModelsResource test set), post_filter off in eval.sh.
  static SkinPostOptions evaluate(float filter_thre = 0.15f, bool post_filter = false);
};

struct SkinPostResult {
  std::vector<int64_t> nn_index;  // [V] nearest query point of each vertex
  SkinWeights raw;                // [V, J] gathered, before any filtering
  SkinWeights filtered;           // after post_filter (= raw, or raw with the small cut, if off)
  SkinWeights weights;            // final
};

// weights [Q, Nj] of the network; query_xyz [Q, >=3] and vertices [V, 3] in the skinning frame.
SkinPostResult postprocess_skin(const Tensor& weights, const Tensor& query_xyz, const Tensor& vertices,
                                const Tensor& valid, const std::vector<std::array<int64_t, 2>>& edges,
                                const SkinPostOptions& options = {});

// save_skin_weights_to_rig: `rig_text` is the input rig file; its joints, root and hier lines are
// copied verbatim (blank lines dropped, a missing final newline added), then one 'skin' line per
// row of w (columns in the order of the rig's 'joints' lines).
std::string format_skin_txt(const std::string& rig_text, const SkinWeights& w);

}  // namespace pup::rig
