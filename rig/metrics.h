#pragma once
// Evaluation metrics (spec 6): the skeleton Chamfer distances of PUP skeleton/evaluate.py and
// skeleton/utils/eval_utils.py, the skinning precision / recall / L1 of skinning/main.py
// evaluate(), the paper's plain thresholded form of the latter (what baselines.md measures), and
// the deformation error the paper's appendix describes but the repository does not implement.
//
// Skeleton metrics are plain distances in whatever frame the joints are given; the reference's
// frame is joint_metric_frame() below and the paper reports the values x100.
#include <cstdint>
#include <vector>

#include "rig/normalization.h"
#include "rig/skeleton.h"
#include "rig/skeleton_tokens.h"

namespace pup::rig {

// ---------------------------------------------------------------- skeleton

// sample_skel: every bone (p, c) gives n + 1 points p + (c - p) / n * i, i = 0..n, with
// n = round(|c - p| / step) (half to even, as np.round) and only p when n = 0. Bones in order.
std::vector<Vec3d> sample_bones(const std::vector<Vec3d>& joints, const std::vector<Bone>& bones,
                                double step = 0.005);

// Mean over `from` of the distance to the nearest point of `to` (Euclidean, not squared).
double oneway_chamfer(const std::vector<Vec3d>& from, const std::vector<Vec3d>& to);
// (oneway(a, b) + oneway(b, a)) / 2.
double chamfer_distance(const std::vector<Vec3d>& a, const std::vector<Vec3d>& b);

struct SkeletonMetrics {
  bool valid = false;  // false when either side has no bone after merging (evaluate.py skips it)
  double cd_j2j = 0, cd_j2b = 0, cd_b2b = 0;
};

// The three distances on the skeletons as given (no merging).
SkeletonMetrics skeleton_metrics_raw(const std::vector<Vec3d>& pred_joints, const std::vector<Bone>& pred_bones,
                                     const std::vector<Vec3d>& gt_joints, const std::vector<Bone>& gt_bones);

struct SkeletonEval {
  JointGraph pred, gt;  // after merge_duplicate_joints_and_fix_bones
  SkeletonMetrics metrics;
};
// evaluate.py: the prediction merged without a root (pred.root is ignored), the GT merged
// root-aware from gt.root, then the metrics (invalid when either has no bone left).
SkeletonEval evaluate_skeleton(const JointGraph& pred, const JointGraph& gt, double tolerance = 0.0025);

// A Skeleton as the evaluation's joints + (parent, child) bones in joint order, root kept.
JointGraph joint_graph(const Skeleton& s);
// Only the joints where keep[j]: each kept joint hangs from its nearest kept ancestor (a kept
// joint with none becomes a root; the first such is the graph's root, the others stay unattached
// for the merge's connectivity repair). How "only joints that carry weight" is applied to an
// artist skeleton whose helper joints carry none.
JointGraph joint_graph(const Skeleton& s, const std::vector<char>& keep);

// The reference's frame for skeleton metrics: normalize_to_unit_cube(mesh vertices, 0.5), i.e.
// bbox centre at 0 and longest side 1.
Affine joint_metric_frame(const std::vector<Vec3>& mesh_positions);
// g mapped by the frame; clip = true clamps every coordinate to [-0.5, 0.5] (done to the GT).
JointGraph map_joint_graph(const JointGraph& g, const Affine& frame, bool clip);

// ---------------------------------------------------------------- skinning

struct SkinMetrics {
  double precision = 0, recall = 0, l1 = 0;
  int64_t rows = 0;  // vertices evaluated
};

// skinning/main.py evaluate() on one sample, pred and gt [V, J] already restricted to the valid
// joints: pred < 1e-3 -> 0, pred < filter_thre * row max -> 0, pred / (row sum + 1e-10) (float32
// arithmetic as numpy), rows kept where |sum gt - 1| < 1e-2; precision and recall count entries
// > 0 (with the reference's + 1e-10 denominators), L1 = sum |pred - gt| / rows. `filtered`
// receives the kept rows of the filtered prediction.
SkinMetrics skin_metrics_reference(const SkinWeights& pred, const SkinWeights& gt, float filter_thre,
                                   SkinWeights* filtered = nullptr);

// The paper's definition as baselines.md measures it: columns restricted to `joints` (empty =
// all), every pred row renormalised to sum 1 (an all-zero row stays zero: every GT entry of it is
// a miss), vertices whose GT row is all zero dropped; an entry counts when > threshold.
SkinMetrics skin_metrics(const SkinWeights& pred, const SkinWeights& gt, const std::vector<char>& joints = {},
                         double threshold = 1e-4);

// [V, J'] of the columns where keep[j].
SkinWeights select_joints(const SkinWeights& w, const std::vector<char>& keep);
// keep[j] = some vertex has a weight > 0 on joint j ("deform joints").
std::vector<char> joints_with_weight(const SkinWeights& w);
// Fraction of vertices whose strongest pred joint is among the GT's strongest (ties count).
double top1_agreement(const SkinWeights& pred, const SkinWeights& gt);

// ---------------------------------------------------------------- deformation

struct DeformationOptions {
  int poses = 10;
  uint64_t seed = 0;
  double probability = 0.5;     // each deform joint is rotated with this probability
  double max_angle_deg = 45.0;  // angle uniform in [0, max], axis uniform on the sphere
};
// The paper appendix's "avg. Dist.": random poses of the skeleton (deform joints rotated about
// their bind positions, composed down the tree), the mesh posed by LBS with the GT and with the
// predicted weights, mean distance between the two over the vertices the GT weights, divided by
// the rest bounding-box diagonal and averaged over poses. Unweighted pred rows stay at rest.
// `deform` empty = joints_with_weight(gt).
double deformation_error(const std::vector<Vec3>& rest, const Skeleton& s, const SkinWeights& gt,
                         const SkinWeights& pred, const std::vector<char>& deform = {},
                         const DeformationOptions& o = {});

}  // namespace pup::rig
