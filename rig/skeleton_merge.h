#pragma once
// The evaluation's merge_duplicate_joints_and_fix_bones (PUP skeleton/utils/save_utils.py, called
// by skeleton/evaluate.py on both skeletons before the Chamfer metrics), on joints whose distances
// the reference computes in float64.
//
// rig/skeleton_tokens.h has the same procedure for the decoder's output, but there numpy sees
// float16 joints and measures the merge distance in float16; evaluation data (npz joints, our
// metric inputs) is float32/float64, where that rounding would merge joints the reference keeps.
// This variant differs only in that distance; the connectivity repair is skeleton_tokens'
// ensure_connectivity (float64 cdist, as the reference) reused as is.
#include "rig/skeleton_tokens.h"

namespace pup::rig {

// Joints closer than `tolerance` (Euclidean, float64) to an earlier unmerged joint join its group;
// the group keeps its first joint, or the root when the root is in it (root-aware when
// g.root >= 0). Self-loop and repeated bones are dropped, joints no bone (or the root) uses are
// removed keeping the order, and ensure_connectivity(.., 8 * tolerance, joints left) runs last.
JointGraph merge_duplicate_joints_and_fix_bones(const JointGraph& g, double tolerance = 0.0025);

}  // namespace pup::rig
