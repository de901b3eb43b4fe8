#include "rig/skeleton_merge.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace pup::rig {

namespace {

double dist_f64(const Vec3& a, const Vec3& b) {
  double s = 0;
  for (int c = 0; c < 3; ++c) {
    double d = double(a[size_t(c)]) - double(b[size_t(c)]);
    s += d * d;
  }
  return std::sqrt(s);
}

}  // namespace

JointGraph merge_duplicate_joints_and_fix_bones(const JointGraph& g, double tolerance) {
  const int32_t n = int32_t(g.joints.size());
  const char* where = "merge_duplicate_joints_and_fix_bones";
  PUP_CHECK(g.root < n, where, "root: got ", g.root, ", expected < ", n);
  for (const Bone& b : g.bones)
    PUP_CHECK(b[0] >= 0 && b[0] < n && b[1] >= 0 && b[1] < n, where, "bone (", b[0], ", ", b[1],
              "): joint index out of range, expected < ", n);
  std::vector<char> used(static_cast<size_t>(n), 0);
  std::vector<int32_t> rep(static_cast<size_t>(n));
  for (int32_t i = 0; i < n; ++i) {
    if (used[size_t(i)]) continue;
    std::vector<int32_t> group{i};
    for (int32_t j = i + 1; j < n; ++j)
      if (!used[size_t(j)] && dist_f64(g.joints[size_t(i)], g.joints[size_t(j)]) < tolerance) {
        group.push_back(j);
        used[size_t(j)] = 1;
      }
    used[size_t(i)] = 1;
    const bool has_root = g.root >= 0 && std::find(group.begin(), group.end(), g.root) != group.end();
    for (int32_t k : group) rep[size_t(k)] = has_root ? g.root : i;
  }
  const int32_t mid_root = g.root >= 0 ? rep[size_t(g.root)] : -1;
  std::vector<Bone> bones;
  for (const Bone& b : g.bones) {
    Bone m{rep[size_t(b[0])], rep[size_t(b[1])]};
    if (m[0] != m[1] && std::find(bones.begin(), bones.end(), m) == bones.end()) bones.push_back(m);
  }
  std::vector<char> keep(size_t(n), 0);
  for (const Bone& b : bones) keep[size_t(b[0])] = keep[size_t(b[1])] = 1;
  if (mid_root >= 0) keep[size_t(mid_root)] = 1;
  std::vector<int32_t> new_index(size_t(n), -1);
  JointGraph m;
  for (int32_t i = 0; i < n; ++i)
    if (keep[size_t(i)]) {
      new_index[size_t(i)] = int32_t(m.joints.size());
      m.joints.push_back(g.joints[size_t(i)]);
    }
  for (const Bone& b : bones) m.bones.push_back({new_index[size_t(b[0])], new_index[size_t(b[1])]});
  m.root = mid_root >= 0 ? new_index[size_t(mid_root)] : -1;
  return ensure_connectivity(m, tolerance * 8, int64_t(m.joints.size()));
}

}  // namespace pup::rig
