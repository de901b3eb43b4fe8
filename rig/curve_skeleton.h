#pragma once
// Curve skeleton of a voxel solid and its graph of branches.
//
// Thinning follows Lee, Kashyap & Chu, "Building skeleton models via 3-D medial surface/axis
// thinning algorithms" (CVGIP: Graphical Models and Image Processing 56(6), 1994): six directional
// sub-iterations peel border voxels that are simple and not curve end points; candidates are found
// on the state before each sub-iteration and re-checked one by one before deletion, so topology is
// kept exactly. The re-check visits candidates by parity subfield (all (even, even, even) voxels
// first, ...) rather than in scan order, which would eat two-voxel-wide ribbons from one end.
// The simple-point test is the
// (26, 6) topological-number characterisation of Bertrand & Malandain (Pattern Recognition Letters
// 15, 1994) rather than Lee's octree tables: one 26-component of object neighbours and one
// 6-component of background in the 18-neighbourhood that touches the voxel's faces.
//
// The thinned voxels become a graph (runs of 2-neighbour voxels are branches, everything else a
// node), cycles are cut in their longest branch, and spurs are pruned relative to the local
// thickness: an end branch goes when its length plus its tip's radius stays within
// `prune_factor` times the radius of the junction it hangs from (it lies inside that junction's
// maximal ball, so it is surface noise, not a limb).
#include <array>
#include <cstdint>
#include <functional>
#include <vector>

#include "rig/voxelize.h"

namespace pup::rig {

// nb[(di + 1) * 9 + (dj + 1) * 3 + (dk + 1)] != 0 for object voxels; the centre entry is ignored.
bool is_simple_point(const uint8_t nb[27]);
// Object neighbours in the 26-neighbourhood.
int count_neighbors(const uint8_t nb[27]);

// The one-voxel-thick curve skeleton (same grid); `progress` gets the fraction of removable
// voxels removed so far.
VoxelGrid thin_curve_skeleton(const VoxelGrid& solid, const std::function<void(float)>& progress = {});

// Positions are in voxel index units (voxel (i, j, k) is the point (i, j, k)), radii are the
// distance to the nearest empty voxel in the same units.
struct SkeletonGraph {
  struct Point {
    Vec3d p{0, 0, 0};
    double r = 0;
  };
  struct Node {
    Point at;
    bool alive = true;
  };
  struct Edge {
    int32_t a = -1, b = -1;
    std::vector<Point> pts;  // interior points from a to b
    bool alive = true;
  };
  std::vector<Node> nodes;
  std::vector<Edge> edges;

  std::vector<int32_t> degrees() const;                       // alive edges per node
  std::vector<std::vector<int32_t>> incident() const;         // alive edges per node
  double length(const Edge& e) const;                         // polyline a -> pts -> b
  // Points of e from its a end to its b end, both node points included.
  std::vector<Point> polyline(const Edge& e) const;
};

// Graph of a thinned grid; `dist2` the solid's squared_distance_to_empty.
SkeletonGraph skeleton_graph(const VoxelGrid& skeleton, const std::vector<double>& dist2);
// Makes every connected part a tree: Kruskal by length, and each edge closing a cycle is cut at its
// middle into two end branches (a short one, two points or fewer, is dropped instead).
void break_cycles(SkeletonGraph& g);
// Removes spurs (see above) and merges the two branches through any node left with two.
void prune_spurs(SkeletonGraph& g, double prune_factor);
// Merges branches through degree-2 nodes.
void dissolve_degree_two(SkeletonGraph& g);

struct CurveSkeletonOptions {
  double prune_factor = 1.5;
  std::function<void(float)> progress;
};

// thin_curve_skeleton + skeleton_graph + break_cycles + prune_spurs.
SkeletonGraph curve_skeleton(const VoxelGrid& solid, const CurveSkeletonOptions& options = {});

}  // namespace pup::rig
