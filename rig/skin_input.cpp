#include "rig/skin_input.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include "core/dtype.h"
#include "core/error.h"

namespace pup::rig {

namespace {

// A float16 result of float32 arithmetic: numpy's half loops compute in float and round once.
float h(float x) { return f16_to_f32(f32_to_f16(x)); }

std::vector<std::string> split_ws(const std::string& line) {
  std::istringstream is(line);
  std::vector<std::string> out;
  std::string tok;
  while (is >> tok) out.push_back(tok);
  return out;
}

bool parse_double(const std::string& s, double* v) {
  try {
    size_t pos = 0;
    *v = std::stod(s, &pos);
    return pos == s.size();
  } catch (const std::exception&) {
    return false;
  }
}

bool starts_with(const std::string& s, const char* p) { return s.rfind(p, 0) == 0; }

}  // namespace

// ---------------------------------------------------------------- OBJ and rig text

ReferenceObj parse_reference_obj(const std::string& text, const std::string& source) {
  const char* kW = "parse_reference_obj";
  ReferenceObj o;
  std::istringstream is(text);
  std::string line;
  int64_t n = 0;
  std::vector<int64_t> face_line;
  while (std::getline(is, line)) {
    ++n;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (starts_with(line, "v ")) {
      auto t = split_ws(line);
      PUP_CHECK(t.size() >= 4, kW, "'", source, "' line ", n, ": got ", t.size() - 1,
                " coordinates, expected 3");
      Vec3d p{};
      for (int a = 0; a < 3; ++a)
        PUP_CHECK(parse_double(t[size_t(1 + a)], &p[size_t(a)]) && std::isfinite(p[size_t(a)]), kW, "'", source,
                  "' line ", n, ": coordinate '", t[size_t(1 + a)], "', expected a finite number");
      o.vertices.push_back(p);
    } else if (starts_with(line, "f ")) {
      auto t = split_ws(line);
      PUP_CHECK(t.size() >= 4, kW, "'", source, "' line ", n, ": got ", t.size() - 1,
                " face corners, expected at least 3");
      std::vector<int32_t> f;
      for (size_t i = 1; i < t.size(); ++i) {
        std::string first = t[i].substr(0, t[i].find('/'));
        double v = 0;
        PUP_CHECK(parse_double(first, &v) && v == std::floor(v) && v >= 1, kW, "'", source, "' line ", n,
                  ": vertex index '", t[i], "', expected a positive 1-based index");
        f.push_back(int32_t(v) - 1);
      }
      o.faces.push_back(std::move(f));
      face_line.push_back(n);
    }
  }
  for (size_t i = 0; i < o.faces.size(); ++i)
    for (int32_t v : o.faces[i])
      PUP_CHECK(v < int32_t(o.vertices.size()), kW, "'", source, "' line ", face_line[i], ": vertex index ", v + 1,
                ", expected <= ", o.vertices.size(), " (the 'v' lines)");
  return o;
}

std::vector<Tri> triangulate_fans(const std::vector<std::vector<int32_t>>& faces) {
  std::vector<Tri> out;
  for (const auto& f : faces)
    for (size_t i = 1; i + 1 < f.size(); ++i) out.push_back({f[0], f[i], f[i + 1]});
  return out;
}

std::vector<std::array<int64_t, 2>> polygon_edges(const std::vector<std::vector<int32_t>>& faces) {
  std::set<std::array<int64_t, 2>> s;
  for (const auto& f : faces)
    for (size_t i = 0; i < f.size(); ++i) {
      int64_t a = f[i], b = f[(i + 1) % f.size()];
      s.insert({std::min(a, b), std::max(a, b)});
    }
  return {s.begin(), s.end()};
}

SkinRig parse_skin_rig(const std::string& text, const std::string& source) {
  const char* kW = "parse_skin_rig";
  SkinRig r;
  std::map<std::string, int32_t> index;
  struct Named {
    std::string a, b;
    int64_t line;
  };
  std::vector<Named> hier;
  Named root{"", "", 0};
  std::istringstream is(text);
  std::string line;
  int64_t n = 0;
  while (std::getline(is, line)) {
    ++n;
    auto t = split_ws(line);
    if (t.empty()) continue;
    if (starts_with(line, "joints")) {
      PUP_CHECK(t.size() >= 5, kW, "'", source, "' line ", n, ": got ", t.size() - 1,
                " fields after 'joints', expected <name> <x> <y> <z>");
      Vec3d p{};
      for (int a = 0; a < 3; ++a)
        PUP_CHECK(parse_double(t[size_t(2 + a)], &p[size_t(a)]) && std::isfinite(p[size_t(a)]), kW, "'", source,
                  "' line ", n, ": coordinate '", t[size_t(2 + a)], "', expected a finite number");
      PUP_CHECK(!index.count(t[1]), kW, "'", source, "' line ", n, ": joint '", t[1], "' defined twice");
      index[t[1]] = int32_t(r.joints.size());
      r.names.push_back(t[1]);
      r.joints.push_back(p);
    } else if (starts_with(line, "hier")) {
      PUP_CHECK(t.size() >= 3, kW, "'", source, "' line ", n, ": got ", t.size() - 1,
                " fields after 'hier', expected <parent> <child>");
      hier.push_back({t[1], t[2], n});
    } else if (starts_with(line, "root")) {
      PUP_CHECK(t.size() >= 2, kW, "'", source, "' line ", n, ": 'root' without a joint name");
      root = {t[1], "", n};
    }
  }
  PUP_CHECK(!r.joints.empty(), kW, "'", source, "': no 'joints' lines");
  auto find = [&](const std::string& name, int64_t l) {
    auto it = index.find(name);
    PUP_CHECK(it != index.end(), kW, "'", source, "' line ", l, ": unknown joint '", name, "'");
    return it->second;
  };
  for (const Named& b : hier) r.bones.push_back({find(b.a, b.line), find(b.b, b.line)});
  PUP_CHECK(root.line > 0, kW, "'", source, "': no 'root' line");
  r.root = find(root.a, root.line);
  return r;
}

SkinRig skin_rig_from_skeleton(const Skeleton& s) {
  validate(s, "skin_rig_from_skeleton");
  SkinRig r;
  r.names = s.names;
  for (const Vec3& p : s.joints) r.joints.push_back({p[0], p[1], p[2]});
  for (int32_t j = 0; j < s.num_joints(); ++j)
    if (s.parents[size_t(j)] >= 0) r.bones.push_back({s.parents[size_t(j)], j});
  r.root = s.root();
  return r;
}

std::vector<float> bone_graph_distances(int32_t J, const std::vector<std::array<int32_t, 2>>& bones) {
  std::vector<std::vector<int32_t>> adj(size_t(std::max(J, 0)));
  for (const auto& b : bones) {
    PUP_CHECK(b[0] >= 0 && b[0] < J && b[1] >= 0 && b[1] < J, "bone_graph_distances", "bone (", b[0], ", ", b[1],
              "): expected joint indices in [0, ", J, ")");
    adj[size_t(b[0])].push_back(b[1]);
    adj[size_t(b[1])].push_back(b[0]);
  }
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> d(size_t(J) * size_t(J), inf);
  for (int32_t s = 0; s < J; ++s) {
    float* row = d.data() + size_t(s) * size_t(J);
    row[s] = 0;
    std::deque<int32_t> q{s};
    while (!q.empty()) {
      int32_t c = q.front();
      q.pop_front();
      for (int32_t nb : adj[size_t(c)])
        if (row[nb] == inf) {
          row[nb] = row[c] + 1;
          q.push_back(nb);
        }
    }
  }
  return d;
}

// ---------------------------------------------------------------- normalisation

Affine skin_vertex_cube(const std::vector<Vec3d>& vertices) { return unit_cube(vertices, 0.9995); }

Tensor reference_cloud_fp16(const std::vector<Vec3d>& points, const std::vector<Vec3d>& normals) {
  PUP_CHECK(points.size() == normals.size(), "reference_cloud_fp16", "normals: got ", normals.size(),
            ", expected one per point (", points.size(), ")");
  Affine a = unit_cube(points, 0.9995);
  std::vector<float> out(points.size() * 6);
  for (size_t i = 0; i < points.size(); ++i) {
    Vec3d p = a.apply(points[i]);
    // numpy casts float64 straight to float16; through float32 first differs only when a value
    // sits within float32 rounding of a float16 tie.
    for (size_t c = 0; c < 3; ++c) {
      out[i * 6 + c] = h(float(p[c]));
      out[i * 6 + 3 + c] = h(float(normals[i][c]));
    }
  }
  return from_vector<float>(out, {int64_t(points.size()), 6});
}

SkinInputs process_skin_data(const SkinStageData& d, const Tensor& query_index, int64_t max_joints) {
  const char* kW = "process_skin_data";
  PUP_CHECK(d.cloud.defined() && d.cloud.dim() == 2 && d.cloud.size(1) == 6 && d.cloud.size(0) > 0, kW,
            "cloud: got ", d.cloud.defined() ? d.cloud.str() : std::string("undefined"), ", expected [N, 6]");
  PUP_CHECK(query_index.defined() && query_index.dim() == 1 && query_index.dtype() == DType::I64, kW,
            "query_index: got ", query_index.defined() ? query_index.str() : std::string("undefined"),
            ", expected i64 [Q]");
  const int64_t N = d.cloud.size(0), Q = query_index.size(0);
  const int32_t J = int32_t(d.joints.size());
  PUP_CHECK(J >= 1, kW, "joints: got 0, expected at least one");
  PUP_CHECK(J <= max_joints, kW, "joints: got ", J, ", expected at most max_joints = ", max_joints,
            " (the reference skips such skeletons)");
  PUP_CHECK(d.root >= 0 && d.root < J, kW, "root: got ", d.root, ", expected a joint index in [0, ", J, ")");

  // The cloud as float16 values (rounding is the identity for values already in float16).
  std::vector<float> cl = d.cloud.to(DType::F32).to_vector<float>();
  for (float& v : cl) v = h(v);
  auto P = [&](int64_t i, int a) { return cl[size_t(i * 6 + a)]; };

  // Bounds, centre and extent in float16; numpy 1.x turns `extent + 1e-5` into a float64
  // scalar, which the float16 array division casts back (1e-5 vanishes there) while the float64
  // joints and vertices divide by it exactly.
  float lo[3], hi[3], c[3];
  float ext = 0;
  for (int a = 0; a < 3; ++a) {
    lo[a] = hi[a] = P(0, a);
    for (int64_t i = 1; i < N; ++i) {
      lo[a] = std::min(lo[a], P(i, a));
      hi[a] = std::max(hi[a], P(i, a));
    }
    c[a] = h(h(lo[a] + hi[a]) / 2.0f);
    ext = std::max(ext, h(hi[a] - lo[a]));
  }
  const double scale_d = double(ext) + 1e-5;
  const float scale_h = h(float(scale_d));

  std::vector<float> sp(size_t(N) * 3);  // cloud points in the skinning frame
  for (int64_t i = 0; i < N; ++i)
    for (int a = 0; a < 3; ++a) sp[size_t(i * 3 + a)] = h(h(P(i, a) - c[a]) / scale_h);

  SkinInputs out;
  out.num_joints = J;
  out.to_skin.center = {double(c[0]), double(c[1]), double(c[2])};
  out.to_skin.scale = 1.0 / scale_d;

  // Query rows: clipped xyz | the raw float16 normals (not renormalised).
  std::vector<int64_t> qi = query_index.to_vector<int64_t>();
  std::vector<float> q(size_t(Q) * 6);
  for (int64_t r = 0; r < Q; ++r) {
    int64_t i = qi[size_t(r)];
    PUP_CHECK(i >= 0 && i < N, kW, "query_index[", r, "]: got ", i, ", expected in [0, ", N, ")");
    for (int a = 0; a < 3; ++a) {
      q[size_t(r * 6 + a)] = std::clamp(sp[size_t(i * 3 + a)], -0.5f, 0.5f);
      q[size_t(r * 6 + 3 + a)] = P(i, 3 + a);
    }
  }
  out.query_points_normal = from_vector<float>(q, {Q, 6});

  // Michelangelo's input: points / max|.| * 0.9995 and renormalised normals, all float16.
  float m = 0;
  for (float v : sp) m = std::max(m, std::fabs(v));
  PUP_CHECK(m > 0, kW, "cloud: every point at the centre, expected a spread");
  const float k9995 = h(0.9995f);
  std::vector<float> pc(size_t(N) * 6);
  for (int64_t i = 0; i < N; ++i) {
    float ss = 0;  // the float16 add-reduce accumulates in float and rounds once
    for (int a = 0; a < 3; ++a) ss += h(P(i, 3 + a) * P(i, 3 + a));
    const float len = h(std::sqrt(h(ss)));  // + 1e-8 is +0 in float16
    for (int a = 0; a < 3; ++a) {
      pc[size_t(i * 6 + a)] = h(h(sp[size_t(i * 3 + a)] / m) * k9995);
      pc[size_t(i * 6 + 3 + a)] = h(P(i, 3 + a) / len);
    }
  }
  out.pc_w_norm = from_vector<float>(pc, {N, 6});

  auto to_skin = [&](const Vec3d& p, bool clip) {
    Vec3d r{};
    for (int a = 0; a < 3; ++a) {
      r[size_t(a)] = (p[size_t(a)] - double(c[a])) / scale_d;
      if (clip) r[size_t(a)] = std::clamp(r[size_t(a)], -0.5, 0.5);
    }
    return r;
  };

  // Bone coordinates: the first 'hier' parent of each joint, the root its own parent, a joint
  // without any parent keeps zeros.
  std::vector<int32_t> parent(size_t(J), -1);
  for (const auto& b : d.bones) {
    PUP_CHECK(b[0] >= 0 && b[0] < J && b[1] >= 0 && b[1] < J, kW, "bone (", b[0], ", ", b[1],
              "): expected joint indices in [0, ", J, ")");
    if (parent[size_t(b[1])] == -1) parent[size_t(b[1])] = b[0];
  }
  parent[size_t(d.root)] = d.root;
  std::vector<Vec3d> js(static_cast<size_t>(J));
  for (int32_t j = 0; j < J; ++j) js[size_t(j)] = to_skin(d.joints[size_t(j)], true);
  std::vector<float> bc(size_t(max_joints) * 6, 0.0f);
  for (int32_t j = 0; j < J; ++j)
    for (int a = 0; a < 3; ++a) {
      if (parent[size_t(j)] >= 0) bc[size_t(j * 6 + a)] = float(js[size_t(parent[size_t(j)])][size_t(a)]);
      bc[size_t(j * 6 + 3 + a)] = float(js[size_t(j)][size_t(a)]);
    }
  out.bone_coor = from_vector<float>(bc, {max_joints, 6});

  std::vector<uint8_t> valid(size_t(max_joints), 0);
  std::fill(valid.begin(), valid.begin() + J, 1);
  out.valid_mask = from_vector<uint8_t>(valid, {max_joints}, DType::Bool);

  std::vector<float> gd = bone_graph_distances(J, d.bones);
  std::vector<float> gp(size_t(max_joints * max_joints), 999.0f);
  for (int32_t i = 0; i < J; ++i)
    for (int32_t j = 0; j < J; ++j) gp[size_t(i * max_joints + j)] = gd[size_t(i * J + j)];
  out.graph_dist = from_vector<float>(gp, {max_joints, max_joints});

  std::vector<float> vs(d.vertices.size() * 3);
  for (size_t v = 0; v < d.vertices.size(); ++v) {
    Vec3d r = to_skin(d.vertices[v], false);
    for (size_t a = 0; a < 3; ++a) vs[v * 3 + a] = float(r[a]);
  }
  out.vertices = from_vector<float>(vs, {int64_t(d.vertices.size()), 3});

  std::vector<int64_t> ev;
  for (const auto& e : d.edges) {
    PUP_CHECK(e[0] >= 0 && e[1] >= 0 && e[0] < int64_t(d.vertices.size()) && e[1] < int64_t(d.vertices.size()), kW,
              "edge (", e[0], ", ", e[1], "): expected vertex indices in [0, ", d.vertices.size(), ")");
    ev.push_back(e[0]);
    ev.push_back(e[1]);
  }
  out.edges = from_vector<int64_t>(ev, {int64_t(d.edges.size()), 2});
  return out;
}

SkinInputs prepare_skin_inputs(const ReferenceObj& mesh, const SkinRig& rig, const Tensor& cloud_fp16,
                               const Tensor& query_index, int64_t max_joints) {
  PUP_CHECK(!mesh.vertices.empty(), "prepare_skin_inputs", "mesh: got no vertices");
  PUP_CHECK(rig.num_joints() <= max_joints, "prepare_skin_inputs", "joints: got ", rig.num_joints(),
            ", expected at most max_joints = ", max_joints, " (the reference skips such skeletons)");
  Affine cube = skin_vertex_cube(mesh.vertices);
  SkinStageData d;
  d.cloud = cloud_fp16;
  for (const Vec3d& v : mesh.vertices) d.vertices.push_back(cube.apply(v));
  for (const Vec3d& j : rig.joints) d.joints.push_back(cube.apply(j));
  d.bones = rig.bones;
  d.root = rig.root;
  d.edges = polygon_edges(mesh.faces);
  return process_skin_data(d, query_index, max_joints);
}

}  // namespace pup::rig
