// `puppeteer inspect <file>`: what a mesh, glTF, rig txt, safetensors or .pth file holds.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <numeric>
#include <string>
#include <unordered_map>

#include "cli/commands.h"
#include "cli/json_writer.h"
#include "cli/options.h"
#include "core/dtype.h"
#include "core/error.h"
#include "io/gltf.h"
#include "io/mesh_io.h"
#include "io/pth.h"
#include "io/rig_txt.h"
#include "io/safetensors.h"
#include "io/weights.h"
#include "rig/metrics.h"

namespace pup::cli {

namespace {

const char* kUsage =
    "usage: puppeteer inspect <file> [--json] [--names N]\n"
    "\n"
    "Describes a file without changing anything:\n"
    "  mesh (glTF/GLB, OBJ, PLY, STL)  vertices, faces, connected components, bounding box,\n"
    "                                  boundary and non-manifold edges, degenerate faces, materials,\n"
    "                                  and for glTF the skin (joints, weighted joints) and clips\n"
    "  rig txt                         joints, root, depth, skin lines\n"
    "  safetensors / .pth              tensor count, dtypes, total bytes, metadata, the first\n"
    "                                  names with shapes, and the model variant they bind\n"
    "\n"
    "options:\n"
    "  --names N              tensor names to list (default 20)\n"
    "  --json                 print the description as one JSON object on stdout\n"
    "\n"
    "examples:\n"
    "  puppeteer inspect samples/0AD_crow/0AD_crow.glb\n"
    "  puppeteer inspect skeleton.safetensors --json\n"
    "\n"
    "exit codes: 0 ok, 1 usage, 2 bad input, 3 internal error\n";

std::string lower_ext(const std::string& path) {
  std::string e = std::filesystem::path(path).extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return e;
}

std::string head_bytes(const std::string& path, size_t n) {
  std::ifstream f(path, std::ios::binary);
  std::string s(n, '\0');
  f.read(s.data(), std::streamsize(n));
  s.resize(size_t(f.gcount()));
  return s;
}

struct Topology {
  int64_t welded_vertices = 0, components = 0, boundary_edges = 0, nonmanifold_edges = 0, degenerate = 0;
};

int32_t find_root(std::vector<int32_t>& p, int32_t x) {
  while (p[size_t(x)] != x) x = p[size_t(x)] = p[size_t(p[size_t(x)])];
  return x;
}

Topology topology(const rig::Mesh& m) {
  Topology t;
  rig::WeldedMesh w = rig::weld(m, 0.0f);
  t.welded_vertices = int64_t(w.positions.size());
  // Degenerate faces are counted on the file's triangles: weld() drops the collapsed ones.
  rig::Bounds b = rig::bounds(m.positions);
  double ext = std::max(1e-30, double(b.max_extent()));
  for (const rig::Tri& f : m.triangles) {
    const rig::Vec3 &a = m.positions[size_t(f[0])], &p = m.positions[size_t(f[1])], &q = m.positions[size_t(f[2])];
    double u[3], v[3];
    for (int k = 0; k < 3; ++k) u[k] = double(p[size_t(k)]) - a[size_t(k)], v[k] = double(q[size_t(k)]) - a[size_t(k)];
    double cx = u[1] * v[2] - u[2] * v[1], cy = u[2] * v[0] - u[0] * v[2], cz = u[0] * v[1] - u[1] * v[0];
    double area2 = std::sqrt(cx * cx + cy * cy + cz * cz);
    if (f[0] == f[1] || f[1] == f[2] || f[0] == f[2] || area2 <= 1e-12 * ext * ext) ++t.degenerate;
  }
  std::unordered_map<uint64_t, int32_t> edges;
  std::vector<int32_t> parent(w.positions.size());
  std::iota(parent.begin(), parent.end(), 0);
  std::vector<char> used(w.positions.size(), 0);
  for (const rig::Tri& f : w.triangles) {
    for (int k = 0; k < 3; ++k) {
      uint32_t a = uint32_t(f[size_t(k)]), c = uint32_t(f[size_t((k + 1) % 3)]);
      if (a > c) std::swap(a, c);
      ++edges[(uint64_t(a) << 32) | c];
      used[a] = used[c] = 1;
      int32_t ra = find_root(parent, int32_t(a)), rc = find_root(parent, int32_t(c));
      if (ra != rc) parent[size_t(std::max(ra, rc))] = std::min(ra, rc);
    }
  }
  for (const auto& [e, n] : edges) {
    if (n == 1) ++t.boundary_edges;
    if (n > 2) ++t.nonmanifold_edges;
  }
  for (size_t v = 0; v < parent.size(); ++v)
    if (used[v] && find_root(parent, int32_t(v)) == int32_t(v)) ++t.components;
  return t;
}

std::string vec_json(const rig::Vec3& v) {
  char b[128];
  std::snprintf(b, sizeof b, "[%.6g,%.6g,%.6g]", v[0], v[1], v[2]);
  return b;
}

int inspect_mesh(const std::string& path, bool json) {
  io::MeshFormat fmt = io::detect_mesh_format(path);
  io::GltfModel g;
  bool gltf = fmt == io::MeshFormat::Gltf || fmt == io::MeshFormat::Glb;
  if (gltf) g = io::read_gltf(path);
  else g.mesh = io::read_mesh(path);
  const rig::Mesh& m = g.mesh;
  Topology t = topology(m);
  rig::Bounds b = rig::bounds(m.positions);
  int weighted = 0;
  if (g.has_skin())
    for (char c : rig::joints_with_weight(g.weights)) weighted += c;
  if (json) {
    JsonObject o;
    o.str("file", path).str("kind", "mesh").str("format", io::format_name(fmt));
    o.integer("vertices", m.num_vertices()).integer("faces", m.num_triangles());
    o.integer("welded_vertices", t.welded_vertices).integer("components", t.components);
    o.integer("boundary_edges", t.boundary_edges).integer("nonmanifold_edges", t.nonmanifold_edges);
    o.integer("degenerate_faces", t.degenerate);
    o.raw("bbox", JsonObject().raw("min", vec_json(b.min)).raw("max", vec_json(b.max)).dump());
    o.boolean("normals", !m.normals.empty()).boolean("uvs", !m.uvs.empty()).boolean("colors", !m.colors.empty());
    std::vector<std::string> mats;
    for (const rig::Material& mt : m.materials) mats.push_back(json_quoted(mt.name));
    o.raw("materials", json_array(mats)).integer("images", int64_t(m.images.size()));
    o.integer("parts", int64_t(m.parts.size()));
    o.integer("skins", g.has_skin() ? 1 : 0).integer("joints", g.skeleton.num_joints()).integer("weighted_joints", weighted);
    std::vector<std::string> names;
    for (const std::string& n : g.skeleton.names) names.push_back(json_quoted(n));
    o.raw("joint_names", json_array(names));
    std::vector<std::string> clips;
    for (const rig::AnimationClip& c : g.animations)
      clips.push_back(JsonObject().str("name", c.name).integer("frames", c.num_frames()).num("seconds", c.duration()).dump());
    o.raw("clips", json_array(clips));
    std::vector<std::string> warns;
    for (const std::string& w : m.warnings) warns.push_back(json_quoted(w));
    o.raw("warnings", json_array(warns));
    std::printf("%s\n", o.dump().c_str());
    return 0;
  }
  std::printf("%s: %s mesh\n", path.c_str(), io::format_name(fmt));
  std::printf("  vertices          %lld (%lld welded by position)\n", (long long)m.num_vertices(),
              (long long)t.welded_vertices);
  std::printf("  faces             %lld triangles, %lld degenerate\n", (long long)m.num_triangles(),
              (long long)t.degenerate);
  std::printf("  components        %lld\n", (long long)t.components);
  std::printf("  edges             %lld boundary, %lld non-manifold\n", (long long)t.boundary_edges,
              (long long)t.nonmanifold_edges);
  std::printf("  bbox              [%.4g %.4g %.4g] .. [%.4g %.4g %.4g]\n", b.min[0], b.min[1], b.min[2], b.max[0],
              b.max[1], b.max[2]);
  std::printf("  attributes        normals %s, uvs %s, colours %s\n", m.normals.empty() ? "no" : "yes",
              m.uvs.empty() ? "no" : "yes", m.colors.empty() ? "no" : "yes");
  std::printf("  materials         %zu", m.materials.size());
  for (size_t i = 0; i < m.materials.size() && i < 8; ++i) std::printf("%s'%s'", i ? ", " : " (", m.materials[i].name.c_str());
  std::printf("%s, %zu images, %zu parts\n", m.materials.empty() ? "" : m.materials.size() > 8 ? ", ...)" : ")",
              m.images.size(), m.parts.size());
  if (gltf) {
    std::printf("  skin              %s", g.has_skin() ? "yes" : "none");
    if (g.has_skin())
      std::printf(": %d joints (%d carry weight), root '%s'", g.skeleton.num_joints(), weighted,
                  g.skeleton.names[size_t(g.skeleton.root())].c_str());
    std::printf("\n  clips             %zu\n", g.animations.size());
    for (const rig::AnimationClip& c : g.animations)
      std::printf("    %-24s %d frames, %.3f s\n", c.name.c_str(), c.num_frames(), c.duration());
  }
  for (const std::string& w : m.warnings) std::printf("  warning: %s\n", w.c_str());
  return 0;
}

int inspect_rig_txt(const std::string& path, bool json) {
  io::RigTxt r = io::read_rig_txt(path);
  const rig::Skeleton& s = r.skeleton;
  int depth = 0;
  std::vector<int> d(size_t(s.num_joints()), 0);
  int leaves = 0;
  auto kids = s.children();
  for (int32_t j = 0; j < s.num_joints(); ++j) {
    if (s.parents[size_t(j)] >= 0) d[size_t(j)] = d[size_t(s.parents[size_t(j)])] + 1;
    depth = std::max(depth, d[size_t(j)]);
    if (kids[size_t(j)].empty()) ++leaves;
  }
  std::string root = s.num_joints() ? s.names[size_t(s.root())] : "";
  if (json) {
    JsonObject o;
    o.str("file", path).str("kind", "rig_txt").integer("joints", s.num_joints()).str("root", root);
    o.integer("depth", depth).integer("leaves", leaves).integer("skin_vertices", r.weights.num_vertices);
    std::vector<std::string> names;
    for (const std::string& n : s.names) names.push_back(json_quoted(n));
    o.raw("joint_names", json_array(names));
    std::printf("%s\n", o.dump().c_str());
    return 0;
  }
  std::printf("%s: RigNet rig txt\n", path.c_str());
  std::printf("  joints            %d (root '%s', depth %d, %d leaves)\n", s.num_joints(), root.c_str(), depth, leaves);
  std::printf("  skin              %s\n",
              r.has_skin() ? str(r.weights.num_vertices, " vertices (largest index + 1)").c_str() : "none");
  return 0;
}

int inspect_tensors(const std::string& path, bool json, int64_t names_shown) {
  TensorMap tensors;
  std::vector<std::string> order;
  std::map<std::string, std::string> metadata;
  std::string format;
  // A safetensors header length may begin with any byte, so only the name says safetensors.
  if (lower_ext(path) != ".safetensors") {
    io::PthCheckpoint c = io::load_pth(path);
    tensors = std::move(c.tensors);
    order = std::move(c.order);
    format = "pth (" + c.format + ")";
  } else {
    io::SafetensorsFile f = io::read_safetensors(path);
    tensors = std::move(f.tensors);
    order = std::move(f.order);
    metadata = std::move(f.metadata);
    format = "safetensors";
  }
  std::map<std::string, int64_t> dtypes;
  int64_t bytes = 0, elements = 0;
  for (const auto& [n, t] : tensors) {
    ++dtypes[dtype_name(t.dtype())];
    bytes += t.numel() * int64_t(dtype_size(t.dtype()));
    elements += t.numel();
  }
  std::string variant = "unknown", variant_error;
  try {
    variant = io::check_model_weights(tensors, "auto", path).variant;
  } catch (const Error& e) {
    variant_error = e.what();
  }
  if (order.empty())
    for (const auto& kv : tensors) order.push_back(kv.first);
  const size_t shown = std::min(order.size(), size_t(std::max<int64_t>(0, names_shown)));
  if (json) {
    JsonObject o;
    o.str("file", path).str("kind", "tensors").str("format", format).integer("tensors", int64_t(tensors.size()));
    JsonObject dt;
    for (const auto& [k, n] : dtypes) dt.integer(k, n);
    o.raw("dtypes", dt.dump()).integer("bytes", bytes).integer("elements", elements);
    JsonObject md;
    for (const auto& [k, v] : metadata) md.str(k, v);
    o.raw("metadata", md.dump()).str("variant", variant);
    std::vector<std::string> first;
    for (size_t i = 0; i < shown; ++i) {
      const Tensor& t = tensors.at(order[i]);
      std::vector<std::string> dims;
      for (int64_t d : t.shape()) dims.push_back(std::to_string(d));
      first.push_back(JsonObject().str("name", order[i]).str("dtype", dtype_name(t.dtype())).raw("shape", json_array(dims)).dump());
    }
    o.raw("first", json_array(first));
    std::printf("%s\n", o.dump().c_str());
    return 0;
  }
  std::printf("%s: %s\n", path.c_str(), format.c_str());
  std::printf("  tensors           %zu (%lld elements, %.2f MB)\n", tensors.size(), (long long)elements, bytes / 1e6);
  std::printf("  dtypes           ");
  for (const auto& [k, n] : dtypes) std::printf(" %s x%lld", k.c_str(), (long long)n);
  std::printf("\n  variant           %s\n", variant.c_str());
  if (!metadata.empty()) {
    std::printf("  metadata\n");
    for (const auto& [k, v] : metadata) std::printf("    %s = %s\n", k.c_str(), v.size() > 120 ? (v.substr(0, 117) + "...").c_str() : v.c_str());
  }
  std::printf("  first %zu of %zu\n", shown, order.size());
  for (size_t i = 0; i < shown; ++i) {
    const Tensor& t = tensors.at(order[i]);
    std::printf("    %-60s %s\n", order[i].c_str(), t.str().c_str());
  }
  return 0;
}

}  // namespace

int run_inspect(int argc, char** argv) {
  std::string path;
  bool json = false;
  int64_t names = 20;
  int rc = parse_or_usage(kUsage, [&] {
    OptionParser p("inspect", argc, argv);
    while (p.next()) {
      if (p.is("--names")) names = p.int_value(0);
      else p.unknown();
    }
    if (p.help) return false;
    p.expect_positional(1, 1, "one file");
    path = p.positional[0];
    json = p.json;
    return true;
  });
  if (rc >= 0) return rc;
  PUP_CHECK(std::filesystem::is_regular_file(path), "inspect", "cannot open '", path, "': no such file");
  std::string ext = lower_ext(path);
  if (ext == ".txt") return inspect_rig_txt(path, json);
  if (ext == ".safetensors" || ext == ".pth" || ext == ".pt" || ext == ".bin" || ext == ".ckpt")
    return inspect_tensors(path, json, names);
  if (io::detect_mesh_format(path) != io::MeshFormat::Unknown) return inspect_mesh(path, json);
  std::string head = head_bytes(path, 8);
  if (head.size() >= 2 && head[0] == 'P' && head[1] == 'K') return inspect_tensors(path, json, names);
  throw Error(str("[inspect] '", path, "': not a mesh (glTF/GLB, OBJ, PLY, STL), rig txt, safetensors or .pth file"));
}

}  // namespace pup::cli
