#pragma once
// A skeleton as every stage exchanges it: joint positions in the mesh's frame, parents ordered
// before children, names kept from the input or generated.
#include <string>
#include <vector>

#include "rig/mesh.h"

namespace pup::rig {

struct Skeleton {
  std::vector<std::string> names;  // [J], unique
  std::vector<Vec3> joints;        // [J] head positions
  std::vector<int32_t> parents;    // [J], -1 for the root; parents[j] < j

  int32_t num_joints() const { return int32_t(joints.size()); }
  int32_t root() const;  // the joint with parent -1
  std::vector<std::vector<int32_t>> children() const;
};

// Checks sizes, a single root, parents-first order, no cycles, unique names; throws naming `where`.
void validate(const Skeleton& s, const std::string& where);

// Reorders any tree (parents given by index, any order, one root) parents-first (BFS from the root,
// children in index order). `order[new] = old`. Throws on cycles, several roots or unreachable joints.
Skeleton sort_parents_first(const Skeleton& s, std::vector<int32_t>* order = nullptr);

// Dense skinning weights [V, J] row-major; each row sums to 1 for weighted vertices.
struct SkinWeights {
  int64_t num_vertices = 0;
  int32_t num_joints = 0;
  std::vector<float> w;  // [V*J]

  float& at(int64_t v, int32_t j) { return w[size_t(v * num_joints + j)]; }
  float at(int64_t v, int32_t j) const { return w[size_t(v * num_joints + j)]; }
};

// Keeps the k largest influences per vertex and renormalises each row (rows of zeros stay zero).
SkinWeights keep_top_k(const SkinWeights& s, int k);
void normalize_rows(SkinWeights& s);

}  // namespace pup::rig
