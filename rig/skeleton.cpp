#include "rig/skeleton.h"

#include <algorithm>
#include <deque>
#include <set>

#include "core/error.h"

namespace pup::rig {

int32_t Skeleton::root() const {
  for (int32_t j = 0; j < num_joints(); ++j)
    if (parents[size_t(j)] < 0) return j;
  return -1;
}

std::vector<std::vector<int32_t>> Skeleton::children() const {
  std::vector<std::vector<int32_t>> c(joints.size());
  for (int32_t j = 0; j < num_joints(); ++j)
    if (parents[size_t(j)] >= 0) c[size_t(parents[size_t(j)])].push_back(j);
  return c;
}

void validate(const Skeleton& s, const std::string& where) {
  int32_t n = s.num_joints();
  PUP_CHECK(n > 0, where, "skeleton has no joints");
  PUP_CHECK(s.parents.size() == size_t(n) && s.names.size() == size_t(n), where,
            "sizes: got ", n, " joints, ", s.parents.size(), " parents, ", s.names.size(), " names");
  int roots = 0;
  std::set<std::string> names;
  for (int32_t j = 0; j < n; ++j) {
    int32_t p = s.parents[size_t(j)];
    if (p < 0) ++roots;
    PUP_CHECK(p < j, where, "joint ", j, " ('", s.names[size_t(j)], "') has parent ", p,
              ", expected a parent listed before it");
    PUP_CHECK(names.insert(s.names[size_t(j)]).second, where, "duplicate joint name '",
              s.names[size_t(j)], "'");
  }
  PUP_CHECK(roots == 1, where, "root count: got ", roots, ", expected 1");
}

Skeleton sort_parents_first(const Skeleton& s, std::vector<int32_t>* order_out) {
  int32_t n = s.num_joints();
  std::vector<std::vector<int32_t>> kids(static_cast<size_t>(n));
  int32_t root = -1;
  for (int32_t j = 0; j < n; ++j) {
    int32_t p = s.parents[size_t(j)];
    if (p < 0) {
      PUP_CHECK(root < 0, "skeleton", "two roots: joints ", root, " and ", j);
      root = j;
    } else {
      PUP_CHECK(p < n, "skeleton", "joint ", j, " parent: got ", p, ", expected < ", n);
      kids[size_t(p)].push_back(j);
    }
  }
  PUP_CHECK(root >= 0, "skeleton", "no root joint (every joint has a parent: a cycle)");
  std::vector<int32_t> order;
  std::deque<int32_t> q{root};
  while (!q.empty()) {
    int32_t j = q.front();
    q.pop_front();
    order.push_back(j);
    for (int32_t c : kids[size_t(j)]) q.push_back(c);
  }
  PUP_CHECK(int32_t(order.size()) == n, "skeleton", "joints unreachable from the root: ",
            n - int32_t(order.size()), " (a cycle or a second tree)");
  std::vector<int32_t> new_of(static_cast<size_t>(n));
  for (int32_t i = 0; i < n; ++i) new_of[size_t(order[size_t(i)])] = i;
  Skeleton r;
  for (int32_t i = 0; i < n; ++i) {
    int32_t o = order[size_t(i)];
    r.joints.push_back(s.joints[size_t(o)]);
    r.names.push_back(s.names.empty() ? "joint_" + std::to_string(o) : s.names[size_t(o)]);
    int32_t p = s.parents[size_t(o)];
    r.parents.push_back(p < 0 ? -1 : new_of[size_t(p)]);
  }
  if (order_out) *order_out = order;
  return r;
}

void normalize_rows(SkinWeights& s) {
  for (int64_t v = 0; v < s.num_vertices; ++v) {
    double t = 0;
    for (int32_t j = 0; j < s.num_joints; ++j) t += s.at(v, j);
    if (t <= 0) continue;
    for (int32_t j = 0; j < s.num_joints; ++j) s.at(v, j) = float(s.at(v, j) / t);
  }
}

SkinWeights keep_top_k(const SkinWeights& s, int k) {
  SkinWeights r = s;
  std::vector<int32_t> idx(size_t(s.num_joints));
  for (int64_t v = 0; v < s.num_vertices; ++v) {
    for (int32_t j = 0; j < s.num_joints; ++j) idx[size_t(j)] = j;
    int kk = std::min<int>(k, s.num_joints);
    // Largest first; ties by lower joint index, so the choice is deterministic.
    std::partial_sort(idx.begin(), idx.begin() + kk, idx.end(), [&](int32_t a, int32_t b) {
      float wa = s.at(v, a), wb = s.at(v, b);
      return wa != wb ? wa > wb : a < b;
    });
    for (int32_t j = 0; j < s.num_joints; ++j) r.at(v, j) = 0;
    for (int i = 0; i < kk; ++i) r.at(v, idx[size_t(i)]) = s.at(v, idx[size_t(i)]);
  }
  normalize_rows(r);
  return r;
}

}  // namespace pup::rig
