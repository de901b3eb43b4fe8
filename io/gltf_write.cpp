// GLB writing with our own JSON (nlohmann) rather than tinygltf's writer: every accessor, view,
// alignment and min/max is decided here, because the output has to pass the Khronos validator
// with zero errors and keep the user's vertex order exactly.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "io/atomic_file.h"
#include "io/file_bytes.h"
#include "io/gltf.h"

namespace pup::io {

namespace {

constexpr const char* kWrite = "write_glb";
using json = nlohmann::ordered_json;

constexpr int kFloat = 5126, kUByte = 5121, kUShort = 5123, kUInt = 5125;
constexpr int kArrayBuffer = 34962, kElementArrayBuffer = 34963;

class Builder {
 public:
  // Appends a buffer view holding `n` bytes (4-byte aligned, as every component type needs).
  int view(const void* data, size_t n, int target = 0, int stride = 0) {
    while (bin_.size() % 4) bin_.push_back(0);
    json v = {{"buffer", 0}, {"byteOffset", bin_.size()}, {"byteLength", n}};
    if (stride) v["byteStride"] = stride;
    if (target) v["target"] = target;
    const uint8_t* p = static_cast<const uint8_t*>(data);
    bin_.insert(bin_.end(), p, p + n);
    views_.push_back(v);
    return int(views_.size() - 1);
  }
  int accessor(int view, int ctype, size_t count, const char* type, const json& min = nullptr,
               const json& max = nullptr) {
    json a = {{"bufferView", view}, {"componentType", ctype}, {"count", count}, {"type", type}};
    if (!min.is_null()) a["min"] = min;
    if (!max.is_null()) a["max"] = max;
    accessors_.push_back(a);
    return int(accessors_.size() - 1);
  }
  // A flat vector of components; the element count follows from the type's width.
  template <class T>
  int attribute(const std::vector<T>& v, int ctype, const char* type, int target = kArrayBuffer) {
    std::string_view t(type);
    size_t ncomp = t == "SCALAR" ? 1 : t == "VEC2" ? 2 : t == "VEC3" ? 3 : 4;
    return accessor(view(v.data(), v.size() * sizeof(v[0]), target), ctype, v.size() / ncomp, type);
  }
  json& accessor_json(int i) { return accessors_[size_t(i)]; }
  const std::vector<uint8_t>& bin() const { return bin_; }
  json views() const { return views_; }
  json accessors() const { return accessors_; }

 private:
  std::vector<uint8_t> bin_;
  json views_ = json::array();
  json accessors_ = json::array();
};

json vec(const float* p, int n) {
  json a = json::array();
  for (int i = 0; i < n; ++i) a.push_back(double(p[i]));
  return a;
}

// Area-weighted vertex normals: the fallback for normals missing or zero in the mesh.
std::vector<rig::Vec3> computed_normals(const rig::Mesh& m) {
  std::vector<std::array<double, 3>> acc(m.positions.size(), {0, 0, 0});
  for (const rig::Tri& t : m.triangles) {
    const rig::Vec3 &a = m.positions[size_t(t[0])], &b = m.positions[size_t(t[1])], &c = m.positions[size_t(t[2])];
    double u[3], v[3];
    for (int k = 0; k < 3; ++k) u[k] = double(b[size_t(k)]) - a[size_t(k)], v[k] = double(c[size_t(k)]) - a[size_t(k)];
    double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    for (int32_t i : t)
      for (int k = 0; k < 3; ++k) acc[size_t(i)][size_t(k)] += n[k];
  }
  std::vector<rig::Vec3> out(acc.size());
  for (size_t i = 0; i < acc.size(); ++i) {
    double l = std::sqrt(acc[i][0] * acc[i][0] + acc[i][1] * acc[i][1] + acc[i][2] * acc[i][2]);
    out[i] = l > 0 ? rig::Vec3{float(acc[i][0] / l), float(acc[i][1] / l), float(acc[i][2] / l)} : rig::Vec3{0, 0, 0};
  }
  return out;
}

bool unit(rig::Vec3& n) {
  double l = std::sqrt(double(n[0]) * n[0] + double(n[1]) * n[1] + double(n[2]) * n[2]);
  if (!(l > 1e-12) || !std::isfinite(l)) return false;
  n = {float(n[0] / l), float(n[1] / l), float(n[2] / l)};
  return true;
}

// The k strongest influences of every vertex, renormalised so the stored floats sum to 1 within
// float rounding (the validator checks the sum). Unweighted vertices go to their nearest joint.
void top_influences(const rig::Mesh& m, const rig::Skeleton& s, const rig::SkinWeights& w, int k,
                    std::vector<uint16_t>* joints, std::vector<float>* weights) {
  size_t V = m.positions.size();
  int32_t J = s.num_joints();
  joints->assign(V * size_t(k), 0);
  weights->assign(V * size_t(k), 0.0f);
  std::vector<std::pair<float, int32_t>> row;
  for (size_t v = 0; v < V; ++v) {
    row.clear();
    for (int32_t j = 0; j < J; ++j) {
      float x = w.at(int64_t(v), j);
      if (x > 0 && std::isfinite(x)) row.push_back({x, j});
    }
    if (row.empty()) {
      int32_t best = 0;
      double bd = 1e300;
      for (int32_t j = 0; j < J; ++j) {
        double d = 0;
        for (int a = 0; a < 3; ++a) d += std::pow(double(m.positions[v][size_t(a)]) - s.joints[size_t(j)][size_t(a)], 2);
        if (d < bd) bd = d, best = j;
      }
      row.push_back({1.0f, best});
    }
    std::sort(row.begin(), row.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    size_t n = std::min(row.size(), size_t(k));
    double total = 0;
    for (size_t i = 0; i < n; ++i) total += row[i].first;
    float rest = 0;
    for (size_t i = 1; i < n; ++i) {
      float x = float(row[i].first / total);
      (*weights)[v * size_t(k) + i] = x;
      (*joints)[v * size_t(k) + i] = uint16_t(row[i].second);
      rest += x;
    }
    (*weights)[v * size_t(k)] = 1.0f - rest;
    (*joints)[v * size_t(k)] = uint16_t(row[0].second);
  }
}

}  // namespace

std::vector<uint8_t> encode_glb(const rig::Mesh& mesh, const rig::Skeleton& skel, const rig::SkinWeights& weights,
                                const GlbWriteOptions& opts) {
  rig::validate(mesh);
  const int32_t J = skel.num_joints();
  const bool skinned = J > 0;
  const size_t V = mesh.positions.size();
  if (skinned) {
    rig::validate(skel, kWrite);
    PUP_CHECK(weights.num_vertices == int64_t(V) && weights.num_joints == J && weights.w.size() == V * size_t(J),
              kWrite, "weights shape: got [", weights.num_vertices, ", ", weights.num_joints, "], expected [", V,
              ", ", J, "]");
    PUP_CHECK(J <= 65536, kWrite, "joint count: got ", J, ", expected at most 65536 (JOINTS_n are 16-bit)");
    for (const rig::Vec3& p : skel.joints)
      for (float x : p) PUP_CHECK(std::isfinite(x), kWrite, "joint position is not finite");
  } else {
    PUP_CHECK(opts.animations.empty(), kWrite, "animations given without a skeleton");
  }
  PUP_CHECK(opts.influences >= 4 && opts.influences % 4 == 0 && opts.influences <= 32, kWrite,
            "influences: got ", opts.influences, ", expected a multiple of 4 in [4, 32]");
  for (const rig::AnimationClip& c : opts.animations) rig::validate(c, skel, kWrite);

  Builder b;
  json root;
  root["asset"] = {{"version", "2.0"}, {"generator", opts.generator}};

  // Vertex attributes, shared by every primitive so the vertex order is the mesh's.
  json attrs;
  {
    std::vector<float> pos(V * 3);
    float mn[3] = {1e38f, 1e38f, 1e38f}, mx[3] = {-1e38f, -1e38f, -1e38f};
    for (size_t v = 0; v < V; ++v)
      for (int a = 0; a < 3; ++a) {
        float x = mesh.positions[v][size_t(a)];
        pos[v * 3 + size_t(a)] = x;
        mn[a] = std::min(mn[a], x);
        mx[a] = std::max(mx[a], x);
      }
    int acc = b.attribute(pos, kFloat, "VEC3");
    b.accessor_json(acc)["min"] = vec(mn, 3);
    b.accessor_json(acc)["max"] = vec(mx, 3);
    attrs["POSITION"] = acc;
  }
  if (!mesh.normals.empty()) {
    std::vector<rig::Vec3> fallback;
    std::vector<float> nrm(V * 3);
    for (size_t v = 0; v < V; ++v) {
      rig::Vec3 n = mesh.normals[v];
      if (!unit(n)) {
        if (fallback.empty()) fallback = computed_normals(mesh);
        n = fallback[v];
        if (!unit(n)) n = {0, 1, 0};  // an unused or degenerate vertex: any unit vector will do
      }
      for (int a = 0; a < 3; ++a) nrm[v * 3 + size_t(a)] = n[size_t(a)];
    }
    attrs["NORMAL"] = b.attribute(nrm, kFloat, "VEC3");
  }
  if (!mesh.uvs.empty()) {
    std::vector<float> uv(V * 2);
    for (size_t v = 0; v < V; ++v)
      for (int a = 0; a < 2; ++a) {
        float x = mesh.uvs[v][size_t(a)];
        uv[v * 2 + size_t(a)] = std::isfinite(x) ? x : 0.0f;
      }
    attrs["TEXCOORD_0"] = b.attribute(uv, kFloat, "VEC2");
  }
  if (!mesh.colors.empty()) {
    PUP_CHECK(mesh.colors.size() == V, kWrite, "colour count: got ", mesh.colors.size(), ", expected ", V);
    std::vector<float> col(V * 4);
    for (size_t v = 0; v < V; ++v)
      for (int a = 0; a < 4; ++a) {
        float x = mesh.colors[v][size_t(a)];
        col[v * 4 + size_t(a)] = std::isfinite(x) ? std::clamp(x, 0.0f, 1.0f) : 1.0f;
      }
    attrs["COLOR_0"] = b.attribute(col, kFloat, "VEC4");
  }
  if (skinned) {
    int k = opts.influences;
    std::vector<uint16_t> jnt;
    std::vector<float> wts;
    top_influences(mesh, skel, weights, k, &jnt, &wts);
    for (int set = 0; set < k / 4; ++set) {
      std::vector<float> ws(V * 4);
      std::vector<uint16_t> js16(V * 4);
      for (size_t v = 0; v < V; ++v)
        for (int c = 0; c < 4; ++c) {
          ws[v * 4 + size_t(c)] = wts[v * size_t(k) + size_t(set * 4 + c)];
          js16[v * 4 + size_t(c)] = jnt[v * size_t(k) + size_t(set * 4 + c)];
        }
      int ja;
      if (J <= 256) {
        std::vector<uint8_t> js8(js16.begin(), js16.end());
        ja = b.attribute(js8, kUByte, "VEC4");
      } else {
        ja = b.attribute(js16, kUShort, "VEC4");
      }
      attrs["JOINTS_" + std::to_string(set)] = ja;
      attrs["WEIGHTS_" + std::to_string(set)] = b.attribute(ws, kFloat, "VEC4");
    }
  }

  // Materials, textures, images. glTF embeds only PNG and JPEG, and a texture needs UVs.
  json images = json::array(), textures = json::array(), materials = json::array();
  std::vector<int> texture_of_image(mesh.images.size(), -1);
  for (size_t i = 0; i < mesh.images.size(); ++i) {
    const rig::Image& im = mesh.images[i];
    std::string mime = sniff_image_mime(im.bytes.data(), im.bytes.size());
    if (mime.empty() || mesh.uvs.empty()) continue;
    json ij = {{"bufferView", b.view(im.bytes.data(), im.bytes.size())}, {"mimeType", mime}};
    if (!im.name.empty()) ij["name"] = im.name;
    images.push_back(ij);
    textures.push_back({{"sampler", 0}, {"source", images.size() - 1}});
    texture_of_image[i] = int(textures.size() - 1);
  }
  for (const rig::Material& m : mesh.materials) {
    json pbr = {{"baseColorFactor", vec(m.base_color.data(), 4)},
                {"metallicFactor", double(m.metallic)},
                {"roughnessFactor", double(m.roughness)}};
    if (m.base_color_texture >= 0 && size_t(m.base_color_texture) < mesh.images.size() &&
        texture_of_image[size_t(m.base_color_texture)] >= 0)
      pbr["baseColorTexture"] = {{"index", texture_of_image[size_t(m.base_color_texture)]}};
    json mj;
    if (!m.name.empty()) mj["name"] = m.name;
    mj["pbrMetallicRoughness"] = pbr;
    if (m.emissive != std::array<float, 3>{0, 0, 0}) mj["emissiveFactor"] = vec(m.emissive.data(), 3);
    if (m.alpha_mode == "MASK" || m.alpha_mode == "BLEND") mj["alphaMode"] = m.alpha_mode;
    if (m.alpha_mode == "MASK") mj["alphaCutoff"] = double(m.alpha_cutoff);
    if (m.double_sided) mj["doubleSided"] = true;
    materials.push_back(mj);
  }

  // One primitive per part; triangles no part covers get a primitive of their own.
  json prims = json::array();
  int ictype = V <= 65535 ? kUShort : kUInt;  // 65535 itself is the primitive-restart value
  auto add_prim = [&](const std::vector<int32_t>& tri_ids, int32_t material) {
    if (tri_ids.empty()) return;
    int view;
    size_t count = tri_ids.size() * 3;
    if (ictype == kUShort) {
      std::vector<uint16_t> ix;
      ix.reserve(count);
      for (int32_t t : tri_ids)
        for (int32_t i : mesh.triangles[size_t(t)]) ix.push_back(uint16_t(i));
      view = b.view(ix.data(), ix.size() * 2, kElementArrayBuffer);
    } else {
      std::vector<uint32_t> ix;
      ix.reserve(count);
      for (int32_t t : tri_ids)
        for (int32_t i : mesh.triangles[size_t(t)]) ix.push_back(uint32_t(i));
      view = b.view(ix.data(), ix.size() * 4, kElementArrayBuffer);
    }
    json p = {{"attributes", attrs}, {"indices", b.accessor(view, ictype, count, "SCALAR")}, {"mode", 4}};
    if (material >= 0 && size_t(material) < mesh.materials.size()) p["material"] = material;
    prims.push_back(p);
  };
  {
    std::vector<char> covered(mesh.triangles.size(), 0);
    std::vector<int32_t> ids;
    for (const rig::Part& part : mesh.parts) {
      ids.clear();
      for (int32_t t = part.first_triangle; t < part.first_triangle + part.triangle_count; ++t)
        if (t >= 0 && size_t(t) < covered.size() && !covered[size_t(t)]) {
          covered[size_t(t)] = 1;
          ids.push_back(t);
        }
      add_prim(ids, part.material);
    }
    ids.clear();
    for (size_t t = 0; t < covered.size(); ++t)
      if (!covered[t]) ids.push_back(int32_t(t));
    add_prim(ids, -1);
  }
  std::string mesh_name = mesh.source.empty() ? "mesh" : std::filesystem::path(mesh.source).stem().string();
  root["scene"] = 0;
  json nodes = json::array();
  json mesh_node = {{"name", mesh_name}, {"mesh", 0}};
  if (skinned) mesh_node["skin"] = 0;
  nodes.push_back(mesh_node);
  json scene_nodes = json::array({0});
  if (skinned) {
    auto kids = skel.children();
    for (int32_t j = 0; j < J; ++j) {
      const std::string& given = skel.names[size_t(j)];
      json n = {{"name", given.empty() ? "joint_" + std::to_string(j) : given}};
      const rig::Vec3& p = skel.joints[size_t(j)];
      int32_t par = skel.parents[size_t(j)];
      rig::Vec3 t = par < 0 ? p : rig::Vec3{p[0] - skel.joints[size_t(par)][0], p[1] - skel.joints[size_t(par)][1],
                                            p[2] - skel.joints[size_t(par)][2]};
      if (t != rig::Vec3{0, 0, 0}) n["translation"] = vec(t.data(), 3);
      if (!kids[size_t(j)].empty()) {
        json c = json::array();
        for (int32_t k : kids[size_t(j)]) c.push_back(k + 1);
        n["children"] = c;
      }
      nodes.push_back(n);
    }
    scene_nodes.push_back(skel.root() + 1);
    std::vector<float> ibm(size_t(J) * 16);
    json joints = json::array();
    for (int32_t j = 0; j < J; ++j) {
      rig::Mat4 m = rig::mat4_identity();
      for (int a = 0; a < 3; ++a) m[size_t(12 + a)] = -skel.joints[size_t(j)][size_t(a)];
      std::copy(m.begin(), m.end(), ibm.begin() + j * 16);
      joints.push_back(j + 1);
    }
    int ibm_acc = b.accessor(b.view(ibm.data(), ibm.size() * 4), kFloat, size_t(J), "MAT4");
    root["skins"] = json::array({{{"inverseBindMatrices", ibm_acc}, {"skeleton", skel.root() + 1}, {"joints", joints}}});
  }
  root["scenes"] = json::array({{{"nodes", scene_nodes}}});
  root["nodes"] = nodes;
  root["meshes"] = json::array({{{"name", mesh_name}, {"primitives", prims}}});
  if (!materials.empty()) root["materials"] = materials;
  if (!textures.empty()) {
    root["textures"] = textures;
    root["images"] = images;
    root["samplers"] = json::array({{{"magFilter", 9729}, {"minFilter", 9987}, {"wrapS", 10497}, {"wrapT", 10497}}});
  }

  if (!opts.animations.empty()) {
    json anims = json::array();
    for (const rig::AnimationClip& c : opts.animations) {
      json samplers = json::array(), channels = json::array();
      int32_t T = c.num_frames();
      float t0 = c.times.front(), t1 = c.times.back();
      int in = b.accessor(b.view(c.times.data(), c.times.size() * 4), kFloat, size_t(T), "SCALAR",
                          json::array({double(t0)}), json::array({double(t1)}));
      auto channel = [&](int32_t j, const char* path, const std::vector<float>& data, const char* type) {
        int out = b.accessor(b.view(data.data(), data.size() * 4), kFloat, size_t(T), type);
        samplers.push_back({{"input", in}, {"interpolation", c.interpolation}, {"output", out}});
        channels.push_back({{"sampler", samplers.size() - 1}, {"target", {{"node", j + 1}, {"path", path}}}});
      };
      double extent = 1e-6;
      for (const rig::Vec3& p : skel.joints)
        for (float x : p) extent = std::max(extent, double(std::fabs(x)));
      for (int32_t j = 0; j < J; ++j) {
        std::vector<float> q(size_t(T) * 4);
        rig::Quat prev{0, 0, 0, 1};
        for (int32_t t = 0; t < T; ++t) {
          rig::Quat r = rig::quat_normalize(c.rotation(t, j));
          if (t > 0 && r[0] * prev[0] + r[1] * prev[1] + r[2] * prev[2] + r[3] * prev[3] < 0)
            for (float& x : r) x = -x;
          prev = r;
          std::copy(r.begin(), r.end(), q.begin() + t * 4);
        }
        channel(j, "rotation", q, "VEC4");
        int32_t par = skel.parents[size_t(j)];
        const rig::Vec3& p = skel.joints[size_t(j)];
        rig::Vec3 rest = par < 0 ? p : rig::Vec3{p[0] - skel.joints[size_t(par)][0], p[1] - skel.joints[size_t(par)][1],
                                                 p[2] - skel.joints[size_t(par)][2]};
        bool moves = par < 0, scales = false;
        std::vector<float> tr(size_t(T) * 3), sc(size_t(T) * 3);
        for (int32_t t = 0; t < T; ++t)
          for (int a = 0; a < 3; ++a) {
            tr[size_t(t) * 3 + size_t(a)] = c.translation(t, j)[size_t(a)];
            sc[size_t(t) * 3 + size_t(a)] = c.scale(t, j)[size_t(a)];
            moves |= std::fabs(c.translation(t, j)[size_t(a)] - rest[size_t(a)]) > 1e-6 * extent;
            scales |= std::fabs(c.scale(t, j)[size_t(a)] - 1.0f) > 1e-6f;
          }
        if (moves) channel(j, "translation", tr, "VEC3");
        if (scales) channel(j, "scale", sc, "VEC3");
      }
      json a = {{"channels", channels}, {"samplers", samplers}};
      if (!c.name.empty()) a = {{"name", c.name}, {"channels", channels}, {"samplers", samplers}};
      anims.push_back(a);
    }
    root["animations"] = anims;
  }
  root["accessors"] = b.accessors();
  root["bufferViews"] = b.views();
  std::vector<uint8_t> bin = b.bin();
  while (bin.size() % 4) bin.push_back(0);
  root["buffers"] = json::array({{{"byteLength", bin.size()}}});

  // Names come from user files in any encoding; invalid UTF-8 is replaced rather than fatal.
  std::string js = root.dump(-1, ' ', false, json::error_handler_t::replace);
  while (js.size() % 4) js.push_back(' ');
  std::vector<uint8_t> out;
  auto u32 = [&](uint32_t x) {
    uint8_t p[4];
    std::memcpy(p, &x, 4);
    out.insert(out.end(), p, p + 4);
  };
  uint64_t total = 12 + 8 + js.size() + (bin.empty() ? 0 : 8 + bin.size());
  PUP_CHECK(total < (uint64_t(1) << 32), kWrite, "GLB size: got ", total, " bytes, expected < 4 GiB");
  out.reserve(size_t(total));
  out.insert(out.end(), {'g', 'l', 'T', 'F'});
  u32(2);
  u32(uint32_t(total));
  u32(uint32_t(js.size()));
  u32(0x4E4F534A);  // "JSON"
  out.insert(out.end(), js.begin(), js.end());
  if (!bin.empty()) {
    u32(uint32_t(bin.size()));
    u32(0x004E4942);  // "BIN\0"
    out.insert(out.end(), bin.begin(), bin.end());
  }
  return out;
}

void write_glb(const std::string& path, const rig::Mesh& mesh, const rig::Skeleton& skeleton,
               const rig::SkinWeights& weights, const GlbWriteOptions& opts) {
  std::vector<uint8_t> bytes = encode_glb(mesh, skeleton, weights, opts);
  AtomicWriteOptions ao;
  ao.inputs = opts.inputs;
  if (!mesh.source.empty()) ao.inputs.push_back(mesh.source);
  write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()), ao);
}

}  // namespace pup::io
