#include "rig/skeleton_tokens.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <deque>
#include <limits>
#include <map>

#include "core/dtype.h"
#include "core/error.h"

// The reference's arithmetic is plain IEEE per operation (numpy, scipy); a fused multiply-add
// would round differently, so none is formed in this file.
#pragma GCC optimize("fp-contract=off")

namespace pup::rig {

namespace {

float f16r(float x) { return f16_to_f32(f32_to_f16(x)); }

bool row_less(const Vec3& a, const Vec3& b) {
  if (a[0] != b[0]) return a[0] < b[0];
  if (a[1] != b[1]) return a[1] < b[1];
  return a[2] < b[2];
}
bool row_equal(const Vec3& a, const Vec3& b) { return a[0] == b[0] && a[1] == b[1] && a[2] == b[2]; }

// np.linalg.norm(a - b) on float16 rows: float16 differences, a float-accumulated dot rounded to
// float16 (numpy's HALF_dot), then a float16 square root.
double norm_f16(const Vec3& a, const Vec3& b) {
  float s = 0.f;
  for (int c = 0; c < 3; ++c) {
    float d = f16r(f16r(a[c]) - f16r(b[c]));
    s = s + d * d;
  }
  return double(f16r(std::sqrt(f16r(s))));
}

// scipy cdist 'euclidean' on float16 rows promoted to float64.
double dist_f64(const Vec3& a, const Vec3& b) {
  double s = 0;
  for (int c = 0; c < 3; ++c) {
    double d = double(a[c]) - double(b[c]);
    s = s + d * d;
  }
  return std::sqrt(s);
}

// Components by BFS from each unvisited joint in index order, neighbours in bone-listing order
// (save_utils.find_connected_components); the visit order matters for the tie rule downstream.
std::vector<std::vector<int32_t>> components(int32_t n, const std::vector<Bone>& bones) {
  std::vector<std::vector<int32_t>> adj(static_cast<size_t>(n));
  for (const Bone& b : bones) {
    adj[size_t(b[0])].push_back(b[1]);
    adj[size_t(b[1])].push_back(b[0]);
  }
  std::vector<char> seen(static_cast<size_t>(n), 0);
  std::vector<std::vector<int32_t>> comps;
  for (int32_t i = 0; i < n; ++i) {
    if (seen[size_t(i)]) continue;
    std::vector<int32_t> comp;
    std::deque<int32_t> q{i};
    seen[size_t(i)] = 1;
    while (!q.empty()) {
      int32_t u = q.front();
      q.pop_front();
      comp.push_back(u);
      for (int32_t w : adj[size_t(u)])
        if (!seen[size_t(w)]) {
          seen[size_t(w)] = 1;
          q.push_back(w);
        }
    }
    comps.push_back(std::move(comp));
  }
  return comps;
}

// CPython 3.10's set of small non-negative ints (hash(i) == i): open addressing with 9 linear
// probes then perturbed jumps, growth when 3/5 full, iteration in slot order. Enough of it to
// know which element `list(set(a) - set(b))[0]` is.
class PyIntSet {
 public:
  PyIntSet() : table_(8, kEmpty), mask_(7) {}

  static PyIntSet from_list(const std::vector<int64_t>& xs) {
    PyIntSet s;
    for (int64_t x : xs) s.add(x);
    return s;
  }

  bool contains(int64_t key) const {
    size_t i = size_t(key) & mask_, perturb = size_t(key);
    for (;;) {
      const size_t probes = i + kLinearProbes <= mask_ ? kLinearProbes : 0;
      for (size_t j = 0; j <= probes; ++j) {
        int64_t e = table_[i + j];
        if (e == kEmpty) return false;
        if (e == key) return true;
      }
      perturb >>= kPerturbShift;
      i = (i * 5 + 1 + perturb) & mask_;
    }
  }

  void add(int64_t key) {
    PUP_CHECK(key >= 0, "PyIntSet", "key: got ", key, ", expected >= 0");
    size_t i = size_t(key) & mask_, perturb = size_t(key);
    size_t freeslot = kNone, slot = kNone;
    for (;;) {
      const size_t probes = i + kLinearProbes <= mask_ ? kLinearProbes : 0;
      for (size_t j = 0; j <= probes && slot == kNone; ++j) {
        int64_t e = table_[i + j];
        if (e == kEmpty) slot = i + j;
        else if (e == key) return;
        else if (e == kDummy && freeslot == kNone) freeslot = i + j;
      }
      if (slot != kNone) break;
      perturb >>= kPerturbShift;
      i = (i * 5 + 1 + perturb) & mask_;
    }
    if (freeslot != kNone) {
      table_[freeslot] = key;
      ++used_;
      return;
    }
    table_[slot] = key;
    ++fill_;
    ++used_;
    if (fill_ * 5 < mask_ * 3) return;
    resize(used_ > 50000 ? used_ * 2 : used_ * 4);
  }

  void discard(int64_t key) {
    size_t i = size_t(key) & mask_, perturb = size_t(key);
    for (;;) {
      const size_t probes = i + kLinearProbes <= mask_ ? kLinearProbes : 0;
      for (size_t j = 0; j <= probes; ++j) {
        int64_t& e = table_[i + j];
        if (e == kEmpty) return;
        if (e == key) {
          e = kDummy;
          --used_;
          return;
        }
      }
      perturb >>= kPerturbShift;
      i = (i * 5 + 1 + perturb) & mask_;
    }
  }

  // set(self) as set_merge builds it: one resize up front, then a slot copy or clean inserts.
  PyIntSet copy() const {
    PyIntSet r;
    if (used_ == 0) return r;
    if ((r.fill_ + used_) * 5 >= r.mask_ * 3) r.resize((r.used_ + used_) * 2);
    if (r.mask_ == mask_ && fill_ == used_) {
      for (size_t i = 0; i <= mask_; ++i)
        if (table_[i] >= 0) r.table_[i] = table_[i];
    } else {
      for (size_t i = 0; i <= mask_; ++i)
        if (table_[i] >= 0) insert_clean(r.table_, r.mask_, table_[i]);
    }
    r.fill_ = r.used_ = used_;
    return r;
  }

  // set_difference: copy-and-discard when self is much larger than other, else a fresh set of
  // self's elements (slot order) missing from other.
  PyIntSet difference(const PyIntSet& other) const {
    if ((used_ >> 2) > other.used_) {
      PyIntSet r = copy();
      for (int64_t x : other.items()) r.discard(x);
      return r;
    }
    PyIntSet r;
    for (int64_t x : items())
      if (!other.contains(x)) r.add(x);
    return r;
  }

  std::vector<int64_t> items() const {
    std::vector<int64_t> out;
    for (int64_t e : table_)
      if (e >= 0) out.push_back(e);
    return out;
  }

 private:
  static constexpr int64_t kEmpty = -1, kDummy = -2;
  static constexpr size_t kLinearProbes = 9, kPerturbShift = 5, kNone = ~size_t(0);

  static void insert_clean(std::vector<int64_t>& table, size_t mask, int64_t key) {
    size_t i = size_t(key) & mask, perturb = size_t(key);
    for (;;) {
      const size_t probes = i + kLinearProbes <= mask ? kLinearProbes : 0;
      for (size_t j = 0; j <= probes; ++j)
        if (table[i + j] == kEmpty) {
          table[i + j] = key;
          return;
        }
      perturb >>= kPerturbShift;
      i = (i * 5 + 1 + perturb) & mask;
    }
  }

  void resize(size_t minused) {
    size_t newsize = 8;
    while (newsize <= minused) newsize <<= 1;
    std::vector<int64_t> old;
    old.swap(table_);
    table_.assign(newsize, kEmpty);
    mask_ = newsize - 1;
    fill_ = used_;
    for (int64_t e : old)
      if (e >= 0) insert_clean(table_, mask_, e);
  }

  std::vector<int64_t> table_;
  size_t mask_, fill_ = 0, used_ = 0;
};

// Parent map in dict insertion order: the first bone listing each child wins, then the root is
// forced to None (keeping its place if it was a child).
RigHierarchy hierarchy_with_root(const std::vector<Bone>& bones, int32_t num_joints, int32_t root) {
  RigHierarchy h;
  h.root = root;
  h.parents.assign(size_t(num_joints), -1);
  std::vector<int32_t> order;
  std::vector<char> in_map(static_cast<size_t>(num_joints), 0);
  for (const Bone& b : bones) {
    if (in_map[size_t(b[1])]) continue;
    in_map[size_t(b[1])] = 1;
    h.parents[size_t(b[1])] = b[0];
    order.push_back(b[1]);
  }
  if (root >= 0) h.parents[size_t(root)] = -1;
  for (int32_t c : order)
    if (c != root) h.hier.push_back({h.parents[size_t(c)], c});
  return h;
}

void check_bones(const std::vector<Bone>& bones, int32_t n, const char* where) {
  for (size_t k = 0; k < bones.size(); ++k)
    PUP_CHECK(bones[k][0] >= 0 && bones[k][0] < n && bones[k][1] >= 0 && bones[k][1] < n, where, "bone ", k,
              ": got (", bones[k][0], ", ", bones[k][1], "), expected joint indices in [0, ", n, ")");
}

}  // namespace

int64_t tokens_per_group(TokenLayout layout) { return layout == TokenLayout::Joint ? 4 : 6; }

float coord_from_value(int64_t value, int64_t bins) {
  PUP_CHECK(bins > 0 && value >= 0 && value < bins, "coord_from_value", "value: got ", value,
            ", expected in [0, ", bins, ")");
  float t = float(value) / float(bins);
  t = t * 1.0f + -0.5f;
  return f16r(t);
}

int64_t value_from_coord(float c, int64_t bins) {
  double v = std::floor((double(c) + 0.5) * double(bins));
  if (!(v >= 0)) return 0;  // also NaN
  return std::min<int64_t>(int64_t(v), bins - 1);
}

std::vector<int64_t> output_values(const std::vector<int64_t>& generated, int64_t generate_length) {
  const char* where = "output_values";
  PUP_CHECK(generate_length >= 2, where, "generate_length: got ", generate_length, ", expected >= 2");
  PUP_CHECK(int64_t(generated.size()) <= generate_length, where, "generated ids: got ", generated.size(),
            ", expected at most generate_length = ", generate_length);
  std::vector<int64_t> buf(size_t(generate_length), kTokenEos);
  std::copy(generated.begin(), generated.end(), buf.begin());
  std::vector<int64_t> out;
  out.reserve(size_t(generate_length - 2));
  for (int64_t i = 1; i + 1 < generate_length; ++i) {
    int64_t id = buf[size_t(i)];
    PUP_CHECK(id >= 0, where, "id ", i, ": got ", id, ", expected >= 0");
    out.push_back(is_special_token(id) ? -1 : id - kTokenValueOffset);
  }
  return out;
}

Detokenized detokenize(const std::vector<int64_t>& values, TokenLayout layout, int64_t bins) {
  Detokenized d;
  std::vector<int64_t> v;
  for (int64_t x : values)
    if (x != -1) {
      PUP_CHECK(x >= 0, "detokenize", "value: got ", x, ", expected >= 0 or -1 (removed)");
      v.push_back(x);
    }
  const size_t G = size_t(tokens_per_group(layout));
  if (v.size() % G != 0) {
    d.reason = str("value count ", v.size(), " is not a multiple of ", G);
    return d;
  }
  auto coord3 = [&](size_t at, Vec3& out) -> bool {
    for (size_t c = 0; c < 3; ++c) {
      if (v[at + c] >= bins) return false;
      out[c] = coord_from_value(v[at + c], bins);
    }
    return true;
  };
  const size_t groups = v.size() / G;
  if (layout == TokenLayout::Joint) {
    std::vector<Vec3> coords(groups);
    for (size_t k = 0; k < groups; ++k)
      if (!coord3(4 * k, coords[k])) {
        d.reason = str("joint ", k, ": coordinate value outside [0, ", bins, ")");
        return d;
      }
    for (size_t k = 0; k < groups; ++k) {
      int64_t p = v[4 * k + 3];
      if (p <= 0) continue;
      if (size_t(p - 1) >= groups) {
        d.reason = str("joint ", k, ": parent value ", p, " refers to joint ", p - 1, ", but only ", groups,
                       " joints exist");
        return d;
      }
      d.bones.push_back({coords[size_t(p - 1)], coords[k]});
    }
  } else {
    for (size_t k = 0; k < groups; ++k) {
      std::array<Vec3, 2> b;
      if (!coord3(6 * k, b[0]) || !coord3(6 * k + 3, b[1])) {
        d.reason = str("bone ", k, ": coordinate value outside [0, ", bins, ")");
        return d;
      }
      d.bones.push_back(b);
    }
  }
  if (d.bones.empty()) {
    d.reason = "no bones";
    return d;
  }
  d.valid = true;
  return d;
}

JointGraph unique_joints_and_bones(const BoneCoords& bones) {
  JointGraph g;
  std::vector<Vec3> rows;
  rows.reserve(2 * bones.size());
  for (const auto& b : bones) rows.push_back(b[0]);
  for (const auto& b : bones) rows.push_back(b[1]);
  g.joints = rows;
  std::sort(g.joints.begin(), g.joints.end(), row_less);
  g.joints.erase(std::unique(g.joints.begin(), g.joints.end(), row_equal), g.joints.end());
  auto index = [&](const Vec3& r) {
    return int32_t(std::lower_bound(g.joints.begin(), g.joints.end(), r, row_less) - g.joints.begin());
  };
  const size_t b = bones.size();
  for (size_t k = 0; k < b; ++k) {
    int32_t p = index(rows[k]), c = index(rows[b + k]);
    if (p != c) g.bones.push_back({p, c});
  }
  return g;
}

JointGraph ensure_connectivity(const JointGraph& g, double merge_threshold, int64_t max_iterations) {
  JointGraph r = g;
  check_bones(r.bones, int32_t(r.joints.size()), "ensure_connectivity");
  int64_t iteration = 0;
  for (;;) {
    auto comps = components(int32_t(r.joints.size()), r.bones);
    if (comps.size() == 1) break;
    double best = std::numeric_limits<double>::infinity();
    int32_t ja = -1, jb = -1;
    for (size_t i = 0; i < comps.size(); ++i)
      for (size_t j = i + 1; j < comps.size(); ++j)
        for (int32_t a : comps[i])
          for (int32_t b : comps[j]) {
            double d = dist_f64(r.joints[size_t(a)], r.joints[size_t(b)]);
            if (d < best) {
              best = d;
              ja = a;
              jb = b;
            }
          }
    if (ja < 0) break;  // no pair (no joints): the reference warns and stops
    if (best < merge_threshold) {
      // joint jb disappears into ja; later indices shift down by one.
      auto remap = [&](int32_t x) {
        if (x == jb) x = ja;
        return x > jb ? x - 1 : x;
      };
      std::vector<Bone> nb;
      for (const Bone& bn : r.bones) {
        int32_t p = bn[0] == jb ? ja : bn[0], c = bn[1] == jb ? ja : bn[1];
        if (p != c) nb.push_back({remap(p), remap(c)});
      }
      r.bones = std::move(nb);
      if (r.root >= 0) r.root = remap(r.root);
      r.joints.erase(r.joints.begin() + jb);
    } else {
      r.bones.push_back({ja, jb});
    }
    ++iteration;
    if (iteration > max_iterations) break;
  }
  return r;
}

JointGraph merge_duplicate_joints(const JointGraph& g, double tolerance) {
  const int32_t n = int32_t(g.joints.size());
  check_bones(g.bones, n, "merge_duplicate_joints");
  PUP_CHECK(g.root < n, "merge_duplicate_joints", "root: got ", g.root, ", expected < ", n);
  std::vector<char> used(static_cast<size_t>(n), 0);
  std::vector<int32_t> rep(static_cast<size_t>(n));
  for (int32_t i = 0; i < n; ++i) {
    if (used[size_t(i)]) continue;
    std::vector<int32_t> group{i};
    for (int32_t j = i + 1; j < n; ++j)
      if (!used[size_t(j)] && norm_f16(g.joints[size_t(i)], g.joints[size_t(j)]) < tolerance) {
        group.push_back(j);
        used[size_t(j)] = 1;
      }
    used[size_t(i)] = 1;
    int32_t r = (g.root >= 0 && std::find(group.begin(), group.end(), g.root) != group.end()) ? g.root : i;
    for (int32_t k : group) rep[size_t(k)] = r;
  }
  const int32_t mid_root = g.root >= 0 ? rep[size_t(g.root)] : -1;
  std::vector<Bone> bones;
  for (const Bone& b : g.bones) {
    Bone m{rep[size_t(b[0])], rep[size_t(b[1])]};
    if (m[0] == m[1]) continue;
    if (std::find(bones.begin(), bones.end(), m) == bones.end()) bones.push_back(m);
  }
  std::vector<char> keep(static_cast<size_t>(n), 0);
  for (const Bone& b : bones) keep[size_t(b[0])] = keep[size_t(b[1])] = 1;
  if (mid_root >= 0) keep[size_t(mid_root)] = 1;
  std::vector<int32_t> old_to_new(static_cast<size_t>(n), -1);
  JointGraph m;
  for (int32_t i = 0; i < n; ++i)
    if (keep[size_t(i)]) {
      old_to_new[size_t(i)] = int32_t(m.joints.size());
      m.joints.push_back(g.joints[size_t(i)]);
    }
  for (const Bone& b : bones) m.bones.push_back({old_to_new[size_t(b[0])], old_to_new[size_t(b[1])]});
  m.root = mid_root >= 0 ? old_to_new[size_t(mid_root)] : -1;
  return ensure_connectivity(m, tolerance * 8, int64_t(m.joints.size()));
}

JointFrame JointFrame::from_params(const std::array<float, 8>& p) {
  return JointFrame{{p[0], p[1], p[2]}, p[3], {p[4], p[5], p[6]}, p[7]};
}

std::vector<Vec3> denormalize_joints(const std::vector<Vec3>& joints, const JointFrame& f) {
  const float s16 = f16r(f.pc_scale);
  std::vector<Vec3> out(joints.size());
  for (size_t k = 0; k < joints.size(); ++k)
    for (int c = 0; c < 3; ++c) {
      float a = f16r(f16r(joints[k][size_t(c)]) * s16);
      float b = a + f.pc_center[size_t(c)];
      float d = b / f.scale;
      out[k][size_t(c)] = d + f.center[size_t(c)];
    }
  return out;
}

int64_t python_set_difference_first(const std::vector<int64_t>& a, const std::vector<int64_t>& b) {
  PyIntSet sa = PyIntSet::from_list(a), sb = PyIntSet::from_list(b);
  std::vector<int64_t> items = sa.difference(sb).items();
  return items.empty() ? -1 : items.front();
}

RigHierarchy hierarchy_joint_token(const std::vector<Bone>& bones, int32_t num_joints) {
  const char* where = "hierarchy_joint_token";
  check_bones(bones, num_joints, where);
  PUP_CHECK(!bones.empty(), where, "no bones (the reference fails on pred_bones[0, 0])");
  std::vector<int64_t> parents, children;
  for (const Bone& b : bones) {
    parents.push_back(b[0]);
    children.push_back(b[1]);
  }
  int64_t root = python_set_difference_first(parents, children);
  if (root < 0) root = bones[0][0];
  return hierarchy_with_root(bones, num_joints, int32_t(root));
}

RigHierarchy hierarchy_from_bones(const std::vector<Bone>& bones, int32_t num_joints, int32_t root) {
  check_bones(bones, num_joints, "hierarchy_from_bones");
  PUP_CHECK(root >= 0 && root < num_joints, "hierarchy_from_bones", "root: got ", root, ", expected in [0, ",
            num_joints, ")");
  return hierarchy_with_root(bones, num_joints, root);
}

RigHierarchy hierarchy_spatial(const std::vector<Vec3>& joints, const std::vector<Bone>& bones,
                               const std::array<double, 3>& centroid) {
  const int32_t n = int32_t(joints.size());
  check_bones(bones, n, "hierarchy_spatial");
  PUP_CHECK(n > 0, "hierarchy_spatial", "no joints");
  int32_t root = 0;
  double best = std::numeric_limits<double>::infinity();
  for (int32_t k = 0; k < n; ++k) {
    double s = 0;
    for (int c = 0; c < 3; ++c) {
      double d = double(joints[size_t(k)][size_t(c)]) - centroid[size_t(c)];
      s = s + d * d;
    }
    double d = std::sqrt(s);
    if (d < best) {
      best = d;
      root = k;
    }
  }
  std::vector<std::vector<int32_t>> adj(static_cast<size_t>(n));
  for (const Bone& b : bones) {
    adj[size_t(b[0])].push_back(b[1]);
    adj[size_t(b[1])].push_back(b[0]);
  }
  RigHierarchy h;
  h.root = root;
  h.parents.assign(size_t(n), -1);
  std::vector<char> seen(static_cast<size_t>(n), 0);
  seen[size_t(root)] = 1;
  std::deque<int32_t> q{root};
  while (!q.empty()) {
    int32_t u = q.front();
    q.pop_front();
    for (int32_t w : adj[size_t(u)])
      if (!seen[size_t(w)]) {
        seen[size_t(w)] = 1;
        h.parents[size_t(w)] = u;
        h.hier.push_back({u, w});
        q.push_back(w);
      }
  }
  return h;
}

std::string format_rignet_txt(const std::vector<Vec3>& joints, const RigHierarchy& h) {
  std::string out;
  char line[256];
  for (size_t k = 0; k < joints.size(); ++k) {
    std::snprintf(line, sizeof line, "joints joint%zu %.8f %.8f %.8f\n", k, double(joints[k][0]),
                  double(joints[k][1]), double(joints[k][2]));
    out += line;
  }
  if (h.root >= 0) out += str("root joint", h.root, "\n");
  for (const Bone& b : h.hier) out += str("hier joint", b[0], " joint", b[1], "\n");
  return out;
}

Skeleton to_skeleton(const std::vector<Vec3>& joints, const RigHierarchy& h, const std::vector<Bone>& bones) {
  const int32_t n = int32_t(joints.size());
  const char* where = "to_skeleton";
  PUP_CHECK(n > 0 && h.root >= 0 && h.root < n && h.parents.size() == size_t(n), where, "hierarchy: got ", n,
            " joints, root ", h.root, ", ", h.parents.size(), " parents");
  check_bones(bones, n, where);
  std::vector<int32_t> parent = h.parents;
  parent[size_t(h.root)] = -1;
  std::vector<std::vector<int32_t>> kids(static_cast<size_t>(n));
  for (int32_t j = 0; j < n; ++j)
    if (parent[size_t(j)] >= 0) kids[size_t(parent[size_t(j)])].push_back(j);
  // Joints reachable from the root through the parent map keep their parents.
  std::vector<char> in(static_cast<size_t>(n), 0);
  std::deque<int32_t> q{h.root};
  in[size_t(h.root)] = 1;
  std::vector<int32_t> reached;
  while (!q.empty()) {
    int32_t u = q.front();
    q.pop_front();
    reached.push_back(u);
    for (int32_t w : kids[size_t(u)])
      if (!in[size_t(w)]) {
        in[size_t(w)] = 1;
        q.push_back(w);
      }
  }
  // The rest hang off the first reached neighbour along the bones, else off the root.
  std::vector<std::vector<int32_t>> adj(static_cast<size_t>(n));
  for (const Bone& b : bones) {
    adj[size_t(b[0])].push_back(b[1]);
    adj[size_t(b[1])].push_back(b[0]);
  }
  std::deque<int32_t> q2(reached.begin(), reached.end());
  while (!q2.empty()) {
    int32_t u = q2.front();
    q2.pop_front();
    for (int32_t w : adj[size_t(u)])
      if (!in[size_t(w)]) {
        in[size_t(w)] = 1;
        parent[size_t(w)] = u;
        q2.push_back(w);
      }
  }
  for (int32_t j = 0; j < n; ++j)
    if (!in[size_t(j)]) parent[size_t(j)] = h.root;
  Skeleton s;
  s.joints = joints;
  s.parents = parent;
  for (int32_t j = 0; j < n; ++j) s.names.push_back(str("joint", j));
  return sort_parents_first(s);
}

SkeletonPostprocess postprocess_tokens(const std::vector<int64_t>& generated, const PostprocessOptions& o) {
  SkeletonPostprocess r;
  r.values = output_values(generated, o.generate_length);
  Detokenized d = detokenize(r.values, o.layout, o.bins);
  if (!d.valid) {
    r.reason = d.reason;
    return r;
  }
  r.bone_coords = d.bones;
  r.unique = unique_joints_and_bones(d.bones);
  if (o.root == RootRule::Hierarchical) {
    if (r.unique.bones.empty()) {
      r.reason = "every bone joins a joint to itself";
      return r;
    }
    r.unique.root = r.unique.bones[0][0];
  }
  r.merged = merge_duplicate_joints(r.unique, o.merge_tolerance);
  if (r.merged.joints.empty() || (o.root != RootRule::Hierarchical && r.merged.bones.empty())) {
    r.reason = "every bone joins a joint to itself";
    return r;
  }
  r.denorm_joints = denormalize_joints(r.merged.joints, o.frame);
  const int32_t n = int32_t(r.merged.joints.size());
  switch (o.root) {
    case RootRule::JointToken: r.hierarchy = hierarchy_joint_token(r.merged.bones, n); break;
    case RootRule::Hierarchical: r.hierarchy = hierarchy_from_bones(r.merged.bones, n, r.merged.root); break;
    case RootRule::Spatial: r.hierarchy = hierarchy_spatial(r.denorm_joints, r.merged.bones, o.mesh_centroid); break;
  }
  r.rig_txt = format_rignet_txt(r.denorm_joints, r.hierarchy);
  r.skeleton = to_skeleton(r.denorm_joints, r.hierarchy, r.merged.bones);
  r.valid = true;
  return r;
}

}  // namespace pup::rig
