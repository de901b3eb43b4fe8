#include "io/rig_txt.h"

#include <cmath>
#include <cstdio>
#include <map>
#include <set>

#include "core/error.h"
#include "io/atomic_file.h"
#include "io/file_bytes.h"

namespace pup::io {

namespace {

constexpr const char* kRead = "read_rig_txt";

std::string safe_name(const std::string& n) {
  std::string s = n.empty() ? "joint" : n;
  for (char& c : s)
    if (std::isspace(static_cast<unsigned char>(c))) c = '_';
  return s;
}

}  // namespace

RigTxt read_rig_txt(const std::string& path, int64_t num_vertices) {
  std::vector<uint8_t> bytes = read_file_bytes(path, kRead);
  std::string_view all(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  struct Joint {
    std::string name;
    rig::Vec3 p;
    int64_t line;
    int32_t parent = -1;
    int64_t parent_line = 0;
  };
  std::vector<Joint> joints;
  std::map<std::string, int32_t> index;
  std::string root_name;
  int64_t root_line = 0;
  struct Skin {
    int64_t v, line;
    std::vector<std::pair<std::string, float>> w;
  };
  std::vector<Skin> skins;
  std::vector<std::pair<std::string, std::string>> hier;  // resolved after all joints are known
  std::vector<int64_t> hier_lines;
  int64_t line = 0;
  size_t pos = 0;
  auto where = [&](int64_t l) { return str("'", path, "' line ", l); };
  while (pos <= all.size()) {
    size_t e = all.find('\n', pos);
    if (e == std::string_view::npos) e = all.size();
    std::string_view text = all.substr(pos, e - pos);
    pos = e + 1;
    ++line;
    auto tok = split_tokens(text);
    if (tok.empty() || tok[0][0] == '#') continue;
    std::string_view k = tok[0];
    if (k == "joints") {
      PUP_CHECK(tok.size() == 5, kRead, where(line), ": got ", tok.size() - 1,
                " fields after 'joints', expected <name> <x> <y> <z>");
      Joint j;
      j.name = std::string(tok[1]);
      j.line = line;
      for (int a = 0; a < 3; ++a) {
        PUP_CHECK(parse_float(tok[size_t(2 + a)], &j.p[size_t(a)]) && std::isfinite(j.p[size_t(a)]), kRead,
                  where(line), ": joint '", j.name, "' coordinate: got '", tok[size_t(2 + a)],
                  "', expected a finite number");
      }
      auto [it, fresh] = index.emplace(j.name, int32_t(joints.size()));
      PUP_CHECK(fresh, kRead, where(line), ": joint '", j.name, "' already defined on line ",
                joints[size_t(it->second)].line);
      joints.push_back(j);
    } else if (k == "root") {
      PUP_CHECK(tok.size() == 2, kRead, where(line), ": got ", tok.size() - 1,
                " fields after 'root', expected <name>");
      PUP_CHECK(root_line == 0, kRead, where(line), ": second root '", tok[1], "' (root '", root_name,
                "' already set on line ", root_line, ")");
      root_name = std::string(tok[1]);
      root_line = line;
    } else if (k == "hier") {
      PUP_CHECK(tok.size() == 3, kRead, where(line), ": got ", tok.size() - 1,
                " fields after 'hier', expected <parent> <child>");
      hier.push_back({std::string(tok[1]), std::string(tok[2])});
      hier_lines.push_back(line);
    } else if (k == "skin") {
      PUP_CHECK(tok.size() >= 4 && tok.size() % 2 == 0, kRead, where(line), ": got ", tok.size() - 1,
                " fields after 'skin', expected <vertex> followed by <joint> <weight> pairs");
      int64_t v;
      PUP_CHECK(parse_int64(tok[1], &v) && v >= 0, kRead, where(line), ": vertex index: got '", tok[1],
                "', expected an integer >= 0");
      PUP_CHECK(num_vertices < 0 || v < num_vertices, kRead, where(line), ": vertex index: got ", v,
                ", expected < ", num_vertices, " (the mesh's vertex count)");
      Skin s{v, line, {}};
      for (size_t i = 2; i + 1 < tok.size(); i += 2) {
        float w;
        PUP_CHECK(parse_float(tok[i + 1], &w) && std::isfinite(w) && w >= 0, kRead, where(line), ": weight of '",
                  tok[i], "': got '", tok[i + 1], "', expected a finite number >= 0");
        s.w.push_back({std::string(tok[i]), w});
      }
      skins.push_back(std::move(s));
    } else {
      fail(kRead, str(where(line), ": unknown keyword '", k, "', expected joints, root, hier or skin"));
    }
  }
  PUP_CHECK(!joints.empty(), kRead, "'", path, "': no 'joints' lines");
  auto find = [&](const std::string& n, int64_t l) {
    auto it = index.find(n);
    PUP_CHECK(it != index.end(), kRead, where(l), ": unknown joint '", n, "'");
    return it->second;
  };
  int32_t root = -1;
  if (root_line > 0) root = find(root_name, root_line);
  for (size_t h = 0; h < hier.size(); ++h) {
    int64_t l = hier_lines[h];
    int32_t p = find(hier[h].first, l), c = find(hier[h].second, l);
    PUP_CHECK(p != c, kRead, where(l), ": joint '", hier[h].second, "' is its own parent");
    PUP_CHECK(c != root, kRead, where(l), ": root '", root_name, "' (line ", root_line, ") given a parent");
    Joint& jc = joints[size_t(c)];
    PUP_CHECK(jc.parent < 0, kRead, where(l), ": joint '", jc.name, "' gets a second parent (first on line ",
              jc.parent_line, ")");
    for (int32_t a = p; a >= 0; a = joints[size_t(a)].parent)
      PUP_CHECK(a != c, kRead, where(l), ": 'hier ", hier[h].first, " ", hier[h].second, "' closes a cycle");
    jc.parent = p;
    jc.parent_line = l;
  }
  for (size_t j = 0; j < joints.size(); ++j) {
    if (joints[j].parent >= 0 || int32_t(j) == root) continue;
    if (root < 0) {
      root = int32_t(j);  // no root line: the one parentless joint is the root
      continue;
    }
    fail(kRead, str(where(joints[j].line), ": joint '", joints[j].name,
                    "' has no parent, a second root besides '", joints[size_t(root)].name, "' (line ",
                    root_line ? root_line : joints[size_t(root)].line, ")"));
  }
  PUP_CHECK(root >= 0, kRead, "'", path, "': no root joint (every joint has a parent)");
  rig::Skeleton s;
  for (const Joint& j : joints) {
    s.names.push_back(j.name);
    s.joints.push_back(j.p);
    s.parents.push_back(j.parent);
  }
  RigTxt out;
  out.skeleton = rig::sort_parents_first(s, &out.file_joint);
  if (!skins.empty()) {
    std::vector<int32_t> new_of(joints.size());
    for (size_t i = 0; i < out.file_joint.size(); ++i) new_of[size_t(out.file_joint[i])] = int32_t(i);
    int64_t V = num_vertices;
    if (V < 0) {
      V = 0;
      for (const Skin& sk : skins) V = std::max(V, sk.v + 1);
    }
    // A vertex index far beyond what the file could list means corruption: refuse before allocating.
    uint64_t cells = uint64_t(V) * joints.size();
    PUP_CHECK(uint64_t(V) <= 64 * uint64_t(bytes.size()) + 1024 && cells < (uint64_t(1) << 31), kRead, "'", path,
              "': ", V, " vertices x ", joints.size(), " joints is implausible for a ", bytes.size(), "-byte file");
    out.weights.num_vertices = V;
    out.weights.num_joints = out.skeleton.num_joints();
    out.weights.w.assign(size_t(cells), 0.0f);
    std::vector<int64_t> seen(size_t(V), 0);
    for (const Skin& sk : skins) {
      PUP_CHECK(seen[size_t(sk.v)] == 0, kRead, where(sk.line), ": vertex ", sk.v,
                " already has a skin line (line ", seen[size_t(sk.v)], ")");
      seen[size_t(sk.v)] = sk.line;
      for (const auto& [name, w] : sk.w) out.weights.at(sk.v, new_of[size_t(find(name, sk.line))]) += w;
    }
  }
  return out;
}

std::string format_rig_txt(const rig::Skeleton& s, const rig::SkinWeights* weights) {
  rig::validate(s, "write_rig_txt");
  PUP_CHECK(weights == nullptr || weights->num_joints == s.num_joints(), "write_rig_txt",
            "weights joint count: got ", weights ? weights->num_joints : 0, ", expected ", s.num_joints());
  // Names are whitespace-separated fields in this format: make them single tokens, still unique.
  std::vector<std::string> names;
  std::set<std::string> used;
  for (const std::string& n : s.names) {
    std::string b = safe_name(n), x = b;
    for (int k = 1; used.count(x); ++k) x = b + "_" + std::to_string(k);
    used.insert(x);
    names.push_back(x);
  }
  std::string out;
  char buf[512];
  for (int32_t j = 0; j < s.num_joints(); ++j) {
    const rig::Vec3& p = s.joints[size_t(j)];
    std::snprintf(buf, sizeof buf, " %.8f %.8f %.8f\n", double(p[0]), double(p[1]), double(p[2]));
    out += "joints " + names[size_t(j)] + buf;
  }
  out += "root " + names[size_t(s.root())] + "\n";
  for (int32_t j = 0; j < s.num_joints(); ++j)
    if (s.parents[size_t(j)] >= 0) out += "hier " + names[size_t(s.parents[size_t(j)])] + " " + names[size_t(j)] + "\n";
  if (weights) {
    for (int64_t v = 0; v < weights->num_vertices; ++v) {
      std::string line;
      for (int32_t j = 0; j < weights->num_joints; ++j) {
        float w = weights->at(v, j);
        if (!(w >= 5e-7f)) continue;  // prints as 0.000000
        std::snprintf(buf, sizeof buf, " %.6f", double(w));
        line += " " + names[size_t(j)] + buf;
      }
      if (!line.empty()) out += "skin " + std::to_string(v) + line + "\n";
    }
  }
  return out;
}

void write_rig_txt(const std::string& path, const rig::Skeleton& s, const rig::SkinWeights* weights,
                   const RigTxtWriteOptions& opts) {
  std::string text = format_rig_txt(s, weights);
  AtomicWriteOptions ao;
  ao.inputs = opts.inputs;
  write_file_atomic(path, text, ao);
}

rig::SkinWeights weights_by_file_vertex(const rig::Mesh& mesh, const rig::SkinWeights& w) {
  PUP_CHECK(w.num_vertices == mesh.num_vertices(), "weights_by_file_vertex", "weights rows: got ",
            w.num_vertices, ", expected ", mesh.num_vertices());
  if (mesh.file_vertex.empty()) return w;
  int64_t n = 0;
  for (int32_t f : mesh.file_vertex) n = std::max<int64_t>(n, int64_t(f) + 1);
  rig::SkinWeights out;
  out.num_vertices = n;
  out.num_joints = w.num_joints;
  out.w.assign(size_t(n) * size_t(w.num_joints), 0.0f);
  std::vector<char> done(size_t(n), 0);
  for (int64_t v = 0; v < mesh.num_vertices(); ++v) {
    int32_t f = mesh.file_vertex[size_t(v)];
    if (done[size_t(f)]) continue;
    done[size_t(f)] = 1;
    for (int32_t j = 0; j < w.num_joints; ++j) out.at(f, j) = w.at(v, j);
  }
  return out;
}

}  // namespace pup::io
