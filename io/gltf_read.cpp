// glTF 2.0 reading: tinygltf parses the JSON and resolves buffers (GLB chunk, external files,
// data URIs); everything it leaves unchecked (indices, accessor bounds, strides, counts) is
// checked here and in gltf_accessor.cpp before any data is touched, so a hostile file gives a
// message, not a crash. Scene, meshes, materials and skins here; animations in gltf_animation.cpp.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <set>

#include "core/error.h"
#include "io/file_bytes.h"
#include "io/gltf.h"
#include "io/gltf_internal.h"

namespace pup::io {

namespace {

using namespace gltf;

// Keeps encoded image bytes instead of decoding them: the writer embeds them as they came.
// Images inside buffer views are copied later, after their ranges are checked.
bool keep_encoded(tinygltf::Image* image, const int, std::string*, std::string*, int, int,
                  const unsigned char* bytes, int size, void*) {
  if (image->bufferView >= 0) return true;
  image->image.assign(bytes, bytes + std::max(size, 0));
  image->as_is = true;
  return true;
}

class Reader {
 public:
  Reader(const tinygltf::Model& g, std::string file, size_t file_size, const GltfReadOptions& opts)
      : g_(g), acc_(g, file, file_size), file_(std::move(file)), opts_(opts) {}

  GltfModel read();

 private:
  template <class... A>
  [[noreturn]] void bad(const A&... parts) const {
    acc_.bad(parts...);
  }
  void warn(const std::string& w) { out_.warnings.push_back(w); }
  Accessor accessor(int index, const std::string& what, std::initializer_list<int> types) const {
    return acc_.accessor(index, what, types);
  }
  void check_view(int view, const std::string& what) const { acc_.check_view(view, what); }

  void nodes_and_transforms();
  void joints_from_skins(const std::vector<int>& skins);
  void read_materials();
  int32_t image_for_texture(int texture);
  void add_instance(int node, const Md& world);

  const tinygltf::Model& g_;
  Access acc_;
  std::string file_;
  GltfReadOptions opts_;
  GltfModel out_;

  NodeTree tree_;
  std::vector<int>& parent_ = tree_.parent;     // [nodes] -1 for roots
  std::vector<int>& node_order_ = tree_.order;  // parents before children
  std::vector<Md> world_;                       // [nodes] rest world transforms
  std::vector<int> joint_of_node_;  // [nodes] -> joint index (file order), -1 if not a joint
  std::vector<Md> ibm_;             // [joints] file order, re-based onto bind_world_
  Md bind_world_ = md_identity();   // the bind pose's placement in the scene (see joints_from_skins)
  std::vector<std::vector<int32_t>> skin_map_;  // [skin][k] -> joint index (file order)
  std::vector<int32_t> new_of_old_;             // file-order joint -> skeleton order
  std::map<int, int32_t> image_of_gltf_;
  std::vector<std::vector<float>> rows_;  // [V] dense weight rows in file joint order (lazily sized)
  bool any_normals_ = false, any_uvs_ = false, any_colors_ = false;
  // The vertex range each primitive added, and which optional attributes it had: the others are
  // filled in at the end so every attribute covers the whole mesh.
  struct VertexBlock {
    int64_t first_vertex, count;
    bool normals, uvs, colors;
  };
  std::vector<VertexBlock> blocks_;
};

void Reader::nodes_and_transforms() {
  size_t n = g_.nodes.size();
  parent_.assign(n, -1);
  for (size_t i = 0; i < n; ++i)
    for (int c : g_.nodes[i].children) {
      if (c < 0 || size_t(c) >= n) bad("node ", i, " child index: got ", c, ", expected < ", n);
      if (parent_[size_t(c)] >= 0)
        bad("node ", c, " is a child of nodes ", parent_[size_t(c)], " and ", i, ", expected one parent");
      parent_[size_t(c)] = int(i);
    }
  world_.assign(n, md_identity());
  std::vector<char> seen(n, 0);
  for (size_t r = 0; r < n; ++r) {
    if (parent_[r] >= 0) continue;
    std::vector<int> stack{int(r)};
    while (!stack.empty()) {
      int i = stack.back();
      stack.pop_back();
      seen[size_t(i)] = 1;
      node_order_.push_back(i);
      const tinygltf::Node& nd = g_.nodes[size_t(i)];
      Md local;
      if (nd.matrix.size() == 16) {
        for (int k = 0; k < 16; ++k) local[size_t(k)] = nd.matrix[size_t(k)];
      } else {
        std::array<double, 3> t{0, 0, 0}, s{1, 1, 1};
        std::array<double, 4> q{0, 0, 0, 1};
        if (nd.translation.size() == 3) t = {nd.translation[0], nd.translation[1], nd.translation[2]};
        if (nd.rotation.size() == 4) q = {nd.rotation[0], nd.rotation[1], nd.rotation[2], nd.rotation[3]};
        if (nd.scale.size() == 3) s = {nd.scale[0], nd.scale[1], nd.scale[2]};
        local = md_trs(t, q, s);
      }
      for (double x : local)
        if (!std::isfinite(x)) bad("node ", i, " has a non-finite transform");
      world_[size_t(i)] = parent_[size_t(i)] < 0 ? local : md_mul(world_[size_t(parent_[size_t(i)])], local);
      for (int c : nd.children) stack.push_back(c);
    }
  }
  for (size_t i = 0; i < n; ++i)
    if (!seen[i]) bad("node ", i, " is part of a cycle in the node hierarchy");
}

void Reader::joints_from_skins(const std::vector<int>& skins) {
  joint_of_node_.assign(g_.nodes.size(), -1);
  std::vector<int> joint_nodes;
  skin_map_.assign(g_.skins.size(), {});
  for (int si : skins) {
    const tinygltf::Skin& sk = g_.skins[size_t(si)];
    std::string w = str("skin ", si);
    if (sk.joints.empty()) bad(w, " has no joints");
    std::vector<Md> ibm(sk.joints.size(), md_identity());
    if (sk.inverseBindMatrices >= 0) {
      Accessor a = accessor(sk.inverseBindMatrices, w + " inverseBindMatrices", {TINYGLTF_TYPE_MAT4});
      if (a.count < int64_t(sk.joints.size()))
        bad(w, " inverseBindMatrices count: got ", a.count, ", expected ", sk.joints.size());
      for (size_t k = 0; k < sk.joints.size(); ++k)
        for (int e = 0; e < 16; ++e) {
          ibm[k][size_t(e)] = a.at(int64_t(k), e);
          if (!std::isfinite(ibm[k][size_t(e)])) bad(w, " inverse bind matrix ", k, " is not finite");
        }
    }
    for (size_t k = 0; k < sk.joints.size(); ++k) {
      int nd = sk.joints[k];
      if (nd < 0 || size_t(nd) >= g_.nodes.size())
        bad(w, " joint ", k, " node index: got ", nd, ", expected < ", g_.nodes.size());
      int32_t& j = joint_of_node_[size_t(nd)];
      if (j < 0) {
        j = int32_t(joint_nodes.size());
        joint_nodes.push_back(nd);
        ibm_.push_back(ibm[k]);
      } else {
        double diff = 0;
        for (int e = 0; e < 16; ++e) diff = std::max(diff, std::fabs(ibm_[size_t(j)][size_t(e)] - ibm[k][size_t(e)]));
        if (diff > 1e-4)
          warn(str("skin ", si, " binds joint node ", nd, " with another inverse bind matrix than an earlier "
                   "skin (max difference ", diff, "); the first one is used"));
      }
      skin_map_[size_t(si)].push_back(j);
    }
  }
  int32_t nj = int32_t(joint_nodes.size());
  rig::Skeleton s;
  s.joints.resize(size_t(nj));
  s.parents.assign(size_t(nj), -1);
  std::set<std::string> used;
  for (int32_t j = 0; j < nj; ++j) {
    int nd = joint_nodes[size_t(j)];
    for (int a = parent_[size_t(nd)]; a >= 0; a = parent_[size_t(a)])
      if (joint_of_node_[size_t(a)] >= 0) {
        s.parents[size_t(j)] = joint_of_node_[size_t(a)];
        break;
      }
    std::string name = g_.nodes[size_t(nd)].name;
    if (name.empty()) name = "joint_" + std::to_string(j);
    std::string base = name;
    for (int k = 1; used.count(name); ++k) name = base + "_" + std::to_string(k);
    used.insert(name);
    s.names.push_back(name);
  }
  // Several roots (a skin listing sibling chains without their common parent): keep the largest
  // tree's root and hang the others from it, as every consumer here wants one tree.
  std::vector<int32_t> roots;
  for (int32_t j = 0; j < nj; ++j)
    if (s.parents[size_t(j)] < 0) roots.push_back(j);
  if (roots.size() > 1) {
    std::vector<int32_t> size(size_t(nj), 0);
    for (int32_t j = 0; j < nj; ++j) {
      int32_t r = j;
      while (s.parents[size_t(r)] >= 0) r = s.parents[size_t(r)];
      ++size[size_t(r)];
    }
    int32_t main = roots[0];
    for (int32_t r : roots)
      if (size[size_t(r)] > size[size_t(main)]) main = r;
    std::string others;
    for (int32_t r : roots)
      if (r != main) {
        s.parents[size_t(r)] = main;
        others += (others.empty() ? "'" : ", '") + s.names[size_t(r)] + "'";
      }
    warn(str("skin joints form ", roots.size(), " trees; ", others, " attached to root '", s.names[size_t(main)], "'"));
  }
  // Where the file puts the bind pose in the world: the root's rest skinning matrix (the mesh
  // node's own transform, which the glTF spec ignores for skinned meshes, is often folded in
  // there by exporters, and some files offset the whole rig this way). Expressing vertices and
  // joints through it gives what viewers show; the stored IBMs absorb its inverse.
  int32_t root = 0;
  for (int32_t j = 0; j < nj; ++j)
    if (s.parents[size_t(j)] < 0) root = j;
  bind_world_ = md_mul(world_[size_t(joint_nodes[size_t(root)])], ibm_[size_t(root)]);
  Md inv_g;
  if (!md_try_inverse(bind_world_, &inv_g))
    bad("the root joint's rest skinning matrix (node ", joint_nodes[size_t(root)], " world x its inverse bind matrix) is singular");
  for (int32_t j = 0; j < nj; ++j) {
    ibm_[size_t(j)] = md_mul(ibm_[size_t(j)], inv_g);
    Md bind;
    if (!md_try_inverse(ibm_[size_t(j)], &bind))
      bad("inverse bind matrix of joint node ", joint_nodes[size_t(j)], " is singular");
    s.joints[size_t(j)] = {float(bind[12]), float(bind[13]), float(bind[14])};
  }
  std::vector<int32_t> order;
  out_.skeleton = rig::sort_parents_first(s, &order);
  new_of_old_.assign(size_t(nj), 0);
  for (int32_t i = 0; i < nj; ++i) {
    new_of_old_[size_t(order[size_t(i)])] = i;
    out_.inverse_bind.push_back(mf_from(ibm_[size_t(order[size_t(i)])]));
    out_.joint_node.push_back(joint_nodes[size_t(order[size_t(i)])]);
  }
}

int32_t Reader::image_for_texture(int texture) {
  if (texture < 0) return -1;
  if (size_t(texture) >= g_.textures.size()) bad("texture index: got ", texture, ", expected < ", g_.textures.size());
  int src = g_.textures[size_t(texture)].source;
  if (src < 0) {
    warn(str("texture ", texture, " has no core image source (an extension format?); dropped"));
    return -1;
  }
  if (size_t(src) >= g_.images.size()) bad("texture ", texture, " source: got ", src, ", expected < ", g_.images.size());
  auto it = image_of_gltf_.find(src);
  if (it != image_of_gltf_.end()) return it->second;
  const tinygltf::Image& gi = g_.images[size_t(src)];
  rig::Image img;
  img.name = gi.name.empty() ? gi.uri : gi.name;
  if (gi.bufferView >= 0) {
    check_view(gi.bufferView, str("image ", src));
    const auto& bv = g_.bufferViews[size_t(gi.bufferView)];
    const uint8_t* p = g_.buffers[size_t(bv.buffer)].data.data() + bv.byteOffset;
    img.bytes.assign(p, p + bv.byteLength);
  } else {
    img.bytes = gi.image;
  }
  if (img.bytes.empty()) {
    warn(str("image ", src, " ('", gi.uri, "') could not be loaded; its texture is dropped"));
    image_of_gltf_[src] = -1;
    return -1;
  }
  std::string sniffed = sniff_image_mime(img.bytes.data(), img.bytes.size());
  img.mime_type = !sniffed.empty() ? sniffed : gi.mimeType;
  out_.mesh.images.push_back(std::move(img));
  int32_t idx = int32_t(out_.mesh.images.size() - 1);
  image_of_gltf_[src] = idx;
  return idx;
}

void Reader::read_materials() {
  for (size_t i = 0; i < g_.materials.size(); ++i) {
    const tinygltf::Material& gm = g_.materials[i];
    rig::Material m;
    m.name = gm.name;
    const auto& pbr = gm.pbrMetallicRoughness;
    if (pbr.baseColorFactor.size() == 4)
      for (int c = 0; c < 4; ++c) m.base_color[size_t(c)] = float(std::clamp(pbr.baseColorFactor[size_t(c)], 0.0, 1.0));
    m.metallic = float(std::clamp(pbr.metallicFactor, 0.0, 1.0));
    m.roughness = float(std::clamp(pbr.roughnessFactor, 0.0, 1.0));
    if (gm.emissiveFactor.size() == 3)
      for (int c = 0; c < 3; ++c) m.emissive[size_t(c)] = float(std::clamp(gm.emissiveFactor[size_t(c)], 0.0, 1.0));
    m.double_sided = gm.doubleSided;
    m.alpha_mode = gm.alphaMode.empty() ? "OPAQUE" : gm.alphaMode;
    m.alpha_cutoff = float(gm.alphaCutoff);
    if (pbr.baseColorTexture.index >= 0) {
      if (pbr.baseColorTexture.texCoord != 0)
        warn(str("material ", i, " samples its base colour with TEXCOORD_", pbr.baseColorTexture.texCoord,
                 "; only TEXCOORD_0 is kept"));
      m.base_color_texture = image_for_texture(pbr.baseColorTexture.index);
    }
    out_.mesh.materials.push_back(m);
  }
}

void Reader::add_instance(int node, const Md& node_world) {
  const tinygltf::Node& nd = g_.nodes[size_t(node)];
  if (nd.mesh < 0) return;
  if (size_t(nd.mesh) >= g_.meshes.size()) bad("node ", node, " mesh index: got ", nd.mesh, ", expected < ", g_.meshes.size());
  const tinygltf::Mesh& gm = g_.meshes[size_t(nd.mesh)];
  bool skinned = nd.skin >= 0;
  if (skinned && size_t(nd.skin) >= g_.skins.size())
    bad("node ", node, " skin index: got ", nd.skin, ", expected < ", g_.skins.size());
  // Unskinned meshes below a joint move with it: bake them in the joint's bind pose.
  int32_t rigid_joint = -1;
  Md world = node_world;
  if (!skinned && !joint_of_node_.empty()) {
    for (int a = node; a >= 0; a = parent_[size_t(a)])
      if (joint_of_node_[size_t(a)] >= 0) {
        rigid_joint = joint_of_node_[size_t(a)];
        Md bind, inv_rest;
        if (!md_try_inverse(ibm_[size_t(rigid_joint)], &bind) || !md_try_inverse(world_[size_t(a)], &inv_rest))
          bad("node ", node, ": its joint ", a, " has a singular rest or bind transform");
        world = md_mul(md_mul(bind, inv_rest), node_world);
        break;
      }
  }
  Md xf = skinned ? bind_world_ : world;
  auto nmat = normal_matrix(xf);
  bool flip = md_det3(xf) < 0;  // mirroring transforms turn the winding inside out
  rig::Mesh& m = out_.mesh;
  std::map<std::map<std::string, int>, int64_t> base_of;  // primitives sharing vertex data share vertices
  for (size_t pi = 0; pi < gm.primitives.size(); ++pi) {
    const tinygltf::Primitive& p = gm.primitives[pi];
    std::string w = str("mesh ", nd.mesh, " primitive ", pi);
    int mode = p.mode < 0 ? TINYGLTF_MODE_TRIANGLES : p.mode;
    if (mode != TINYGLTF_MODE_TRIANGLES && mode != TINYGLTF_MODE_TRIANGLE_STRIP && mode != TINYGLTF_MODE_TRIANGLE_FAN) {
      warn(w + ": points or lines, skipped");
      continue;
    }
    auto pos_it = p.attributes.find("POSITION");
    if (pos_it == p.attributes.end()) {
      warn(w + ": no POSITION attribute, skipped");
      continue;
    }
    if (!p.targets.empty()) warn(w + ": morph targets are not kept");
    std::map<std::string, int> key;
    for (const auto& [name, acc] : p.attributes)
      if (name == "POSITION" || name == "NORMAL" || name == "TEXCOORD_0" || name == "COLOR_0" ||
          name.rfind("JOINTS_", 0) == 0 || name.rfind("WEIGHTS_", 0) == 0)
        key[name] = acc;
    int64_t base;
    int64_t nv;
    auto found = base_of.find(key);
    if (found != base_of.end()) {
      base = found->second;
      nv = int64_t(g_.accessors[size_t(pos_it->second)].count);
    } else {
      Accessor pos = accessor(pos_it->second, w + " POSITION", {TINYGLTF_TYPE_VEC3});
      nv = pos.count;
      base = m.num_vertices();
      if (base + nv > int64_t(INT32_MAX)) bad(w, ": more than 2^31 vertices in total");
      base_of[key] = base;
      VertexBlock blk{base, nv, false, false, false};
      for (int64_t v = 0; v < nv; ++v) {
        rig::Vec3 q{float(pos.at(v, 0)), float(pos.at(v, 1)), float(pos.at(v, 2))};
        auto r = md_point(xf, q);
        rig::Vec3 f{float(r[0]), float(r[1]), float(r[2])};
        for (int a = 0; a < 3; ++a)
          if (!std::isfinite(f[size_t(a)]))
            bad(w, ": vertex ", v, " (mesh vertex ", base + v, ") has a non-finite coordinate: got ", f[size_t(a)]);
        m.positions.push_back(f);
      }
      auto attr = [&](const char* name) { auto it = p.attributes.find(name); return it == p.attributes.end() ? -1 : it->second; };
      auto same_count = [&](const Accessor& a, const char* name) {
        if (a.count != nv) bad(w, " ", name, " count: got ", a.count, ", expected ", nv, " (the POSITION count)");
      };
      if (int ia = attr("NORMAL"); ia >= 0) {
        Accessor a = accessor(ia, w + " NORMAL", {TINYGLTF_TYPE_VEC3});
        same_count(a, "NORMAL");
        m.normals.resize(size_t(base));
        for (int64_t v = 0; v < nv; ++v) {
          double x = a.at(v, 0), y = a.at(v, 1), z = a.at(v, 2);
          double n[3] = {nmat[0] * x + nmat[1] * y + nmat[2] * z, nmat[3] * x + nmat[4] * y + nmat[5] * z,
                         nmat[6] * x + nmat[7] * y + nmat[8] * z};
          double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
          if (!(l > 0) || !std::isfinite(l)) l = 1, n[0] = n[1] = n[2] = 0;
          m.normals.push_back({float(n[0] / l), float(n[1] / l), float(n[2] / l)});
        }
        blk.normals = any_normals_ = true;
      }
      if (int ia = attr("TEXCOORD_0"); ia >= 0) {
        Accessor a = accessor(ia, w + " TEXCOORD_0", {TINYGLTF_TYPE_VEC2});
        same_count(a, "TEXCOORD_0");
        m.uvs.resize(size_t(base));
        for (int64_t v = 0; v < nv; ++v) m.uvs.push_back({float(a.at(v, 0)), float(a.at(v, 1))});
        blk.uvs = any_uvs_ = true;
      }
      if (int ia = attr("COLOR_0"); ia >= 0) {
        Accessor a = accessor(ia, w + " COLOR_0", {TINYGLTF_TYPE_VEC3, TINYGLTF_TYPE_VEC4});
        same_count(a, "COLOR_0");
        m.colors.resize(size_t(base), {1, 1, 1, 1});
        for (int64_t v = 0; v < nv; ++v) {
          std::array<float, 4> c{1, 1, 1, 1};
          for (int k = 0; k < a.ncomp; ++k) c[size_t(k)] = float(std::clamp(a.at(v, k), 0.0, 1.0));
          m.colors.push_back(c);
        }
        blk.colors = any_colors_ = true;
      }
      // Weights: every JOINTS_n/WEIGHTS_n set adds up (a joint listed twice adds, as in LBS).
      rows_.resize(size_t(base + nv));
      if (skinned) {
        const std::vector<int32_t>& map = skin_map_[size_t(nd.skin)];
        for (int set = 0;; ++set) {
          int ij = attr(("JOINTS_" + std::to_string(set)).c_str());
          int iw = attr(("WEIGHTS_" + std::to_string(set)).c_str());
          if (ij < 0 && iw < 0) break;
          if (ij < 0 || iw < 0) bad(w, ": JOINTS_", set, " and WEIGHTS_", set, " must come together");
          Accessor aj = accessor(ij, w + " JOINTS_" + std::to_string(set), {TINYGLTF_TYPE_VEC4});
          Accessor aw = accessor(iw, w + " WEIGHTS_" + std::to_string(set), {TINYGLTF_TYPE_VEC4});
          same_count(aj, "JOINTS");
          same_count(aw, "WEIGHTS");
          for (int64_t v = 0; v < nv; ++v) {
            auto& row = rows_[size_t(base + v)];
            for (int k = 0; k < 4; ++k) {
              double wt = aw.at(v, k);
              if (!std::isfinite(wt)) bad(w, " WEIGHTS_", set, " vertex ", v, " is not finite");
              if (wt <= 0) continue;  // zero-weight slots may hold any index
              double jj = aj.at(v, k);
              if (jj < 0 || jj >= double(map.size()))
                bad(w, " JOINTS_", set, " vertex ", v, ": got joint ", jj, ", expected < ", map.size(),
                    " (the skin's joint count)");
              if (row.empty()) row.assign(size_t(ibm_.size()), 0.0f);
              row[size_t(map[size_t(jj)])] += float(wt);
            }
          }
        }
      } else if (rigid_joint >= 0) {
        for (int64_t v = 0; v < nv; ++v) {
          auto& row = rows_[size_t(base + v)];
          row.assign(size_t(ibm_.size()), 0.0f);
          row[size_t(rigid_joint)] = 1.0f;
        }
      }
      blocks_.push_back(blk);
    }
    // Triangles.
    std::vector<int64_t> idx;
    if (p.indices >= 0) {
      Accessor ia = accessor(p.indices, w + " indices", {TINYGLTF_TYPE_SCALAR});
      const auto ct = g_.accessors[size_t(p.indices)].componentType;
      if (ct != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE && ct != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT &&
          ct != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)
        bad(w, " indices componentType: got ", ct, ", expected an unsigned integer type");
      idx.resize(size_t(ia.count));
      for (int64_t i = 0; i < ia.count; ++i) {
        idx[size_t(i)] = int64_t(ia.v[size_t(i)]);
        if (idx[size_t(i)] >= nv) bad(w, " index ", i, ": got ", idx[size_t(i)], ", expected < ", nv, " (vertex count)");
      }
    } else {
      idx.resize(size_t(nv));
      for (int64_t i = 0; i < nv; ++i) idx[size_t(i)] = i;
    }
    int32_t first = int32_t(m.triangles.size());
    auto emit = [&](int64_t a, int64_t b, int64_t c, bool drop_degenerate) {
      if (drop_degenerate && (a == b || b == c || a == c)) return;
      if (flip) std::swap(b, c);
      m.triangles.push_back({int32_t(base + a), int32_t(base + b), int32_t(base + c)});
    };
    if (mode == TINYGLTF_MODE_TRIANGLES) {
      if (idx.size() % 3 != 0) warn(w + str(": ", idx.size(), " indices is not a multiple of 3; the rest is ignored"));
      for (size_t i = 0; i + 2 < idx.size(); i += 3) emit(idx[i], idx[i + 1], idx[i + 2], false);
    } else if (mode == TINYGLTF_MODE_TRIANGLE_STRIP) {
      // Odd triangles swap two corners to keep one winding (glTF spec); degenerate joins dropped.
      for (size_t i = 0; i + 2 < idx.size(); ++i)
        if (i % 2 == 0) emit(idx[i], idx[i + 1], idx[i + 2], true);
        else emit(idx[i], idx[i + 2], idx[i + 1], true);
    } else {
      for (size_t i = 1; i + 1 < idx.size(); ++i) emit(idx[0], idx[i], idx[i + 1], true);
    }
    int32_t mat = p.material;
    if (mat >= int32_t(g_.materials.size())) bad(w, " material index: got ", mat, ", expected < ", g_.materials.size());
    std::string pname = nd.name.empty() ? gm.name : nd.name;
    if (gm.primitives.size() > 1) pname += (pname.empty() ? "" : ".") + std::to_string(pi);
    m.parts.push_back({first, int32_t(m.triangles.size()) - first, mat < 0 ? -1 : mat, pname});
  }
}

GltfModel Reader::read() {
  for (const std::string& e : g_.extensionsRequired)
    if (e == "KHR_draco_mesh_compression" || e == "EXT_meshopt_compression")
      bad("requires extension ", e, ", which this reader does not decode");
  nodes_and_transforms();
  // Scene roots: the default scene, else scene 0, else every parentless node.
  std::vector<int> roots;
  if (!g_.scenes.empty()) {
    int sc = g_.defaultScene >= 0 ? g_.defaultScene : 0;
    if (size_t(sc) >= g_.scenes.size()) bad("default scene: got ", sc, ", expected < ", g_.scenes.size());
    for (int r : g_.scenes[size_t(sc)].nodes) {
      if (r < 0 || size_t(r) >= g_.nodes.size()) bad("scene ", sc, " node index: got ", r, ", expected < ", g_.nodes.size());
      roots.push_back(r);
    }
  } else {
    for (size_t i = 0; i < g_.nodes.size(); ++i)
      if (parent_[i] < 0) roots.push_back(int(i));
  }
  std::vector<int> instances;  // mesh nodes in scene traversal order
  std::vector<char> in_scene(g_.nodes.size(), 0);
  for (int r : roots) {
    std::vector<int> stack{r};
    while (!stack.empty()) {
      int i = stack.back();
      stack.pop_back();
      if (in_scene[size_t(i)]) continue;
      in_scene[size_t(i)] = 1;
      if (g_.nodes[size_t(i)].mesh >= 0) instances.push_back(i);
      const auto& ch = g_.nodes[size_t(i)].children;
      for (auto it = ch.rbegin(); it != ch.rend(); ++it) stack.push_back(*it);
    }
  }
  std::vector<int> skins;
  for (int i : instances) {
    int s = g_.nodes[size_t(i)].skin;
    if (s >= 0 && size_t(s) >= g_.skins.size()) bad("node ", i, " skin index: got ", s, ", expected < ", g_.skins.size());
    if (s >= 0 && std::find(skins.begin(), skins.end(), s) == skins.end()) skins.push_back(s);
  }
  std::sort(skins.begin(), skins.end());
  if (!skins.empty()) joints_from_skins(skins);
  read_materials();
  for (int i : instances) add_instance(i, world_[size_t(i)]);
  rig::Mesh& m = out_.mesh;
  if (m.positions.empty()) bad("no triangle meshes in the scene");
  size_t V = m.positions.size();
  // Attributes present on some primitives only: fill the others so the mesh stays rectangular.
  if (any_normals_) {
    m.normals.resize(V, {0, 0, 0});
    for (const VertexBlock& b : blocks_) {
      if (b.normals) continue;
      for (const rig::Tri& t : m.triangles) {
        if (t[0] < b.first_vertex || t[0] >= b.first_vertex + b.count) continue;
        const rig::Vec3 &a = m.positions[size_t(t[0])], &bb = m.positions[size_t(t[1])], &c = m.positions[size_t(t[2])];
        double u[3], v[3];
        for (int k = 0; k < 3; ++k) u[k] = double(bb[size_t(k)]) - a[size_t(k)], v[k] = double(c[size_t(k)]) - a[size_t(k)];
        rig::Vec3 n{float(u[1] * v[2] - u[2] * v[1]), float(u[2] * v[0] - u[0] * v[2]), float(u[0] * v[1] - u[1] * v[0])};
        for (int32_t vi : t)
          for (int k = 0; k < 3; ++k) m.normals[size_t(vi)][size_t(k)] += n[size_t(k)];
      }
      for (int64_t v = b.first_vertex; v < b.first_vertex + b.count; ++v) {
        rig::Vec3& n = m.normals[size_t(v)];
        double l = std::sqrt(double(n[0]) * n[0] + double(n[1]) * n[1] + double(n[2]) * n[2]);
        if (l > 0) n = {float(n[0] / l), float(n[1] / l), float(n[2] / l)};
      }
    }
  }
  if (any_uvs_) m.uvs.resize(V, {0, 0});
  if (any_colors_) m.colors.resize(V, {1, 1, 1, 1});
  if (m.triangles.empty()) bad("no triangles in the scene's meshes");
  if (out_.has_skin()) {
    int32_t nj = out_.skeleton.num_joints();
    out_.weights.num_vertices = int64_t(V);
    out_.weights.num_joints = nj;
    out_.weights.w.assign(V * size_t(nj), 0.0f);
    rows_.resize(V);
    for (size_t v = 0; v < V; ++v)
      for (size_t j = 0; j < rows_[v].size(); ++j)
        if (rows_[v][j] != 0) out_.weights.at(int64_t(v), new_of_old_[j]) = rows_[v][j];
    rig::normalize_rows(out_.weights);
    if (opts_.animations)
      for (size_t a = 0; a < g_.animations.size(); ++a) {
        rig::AnimationClip clip;
        if (sample_animation(acc_, tree_, out_.skeleton, out_.joint_node, out_.inverse_bind, int(a),
                             opts_.animation_fps, &clip, &out_.warnings))
          out_.animations.push_back(std::move(clip));
      }
  } else if (!g_.animations.empty() && opts_.animations) {
    warn("animations without a skin are not kept");
  }
  m.source = file_;
  for (const std::string& w : out_.warnings) m.warnings.push_back(w);
  rig::validate(m);
  return std::move(out_);
}

}  // namespace

GltfModel read_gltf(const std::string& path, const GltfReadOptions& opts) {
  std::vector<uint8_t> bytes = read_file_bytes(path, kRead);
  std::string dir = std::filesystem::path(path).parent_path().string();
  if (dir.empty()) dir = ".";
  tinygltf::TinyGLTF loader;
  loader.SetImageLoader(&keep_encoded, nullptr);
  tinygltf::Model g;
  std::string err, warn;
  bool ok;
  PUP_CHECK(bytes.size() < (uint64_t(1) << 32), kRead, "'", path, "': ", bytes.size(), " bytes, expected < 4 GiB");
  if (bytes.size() >= 4 && std::memcmp(bytes.data(), "glTF", 4) == 0) {
    PUP_CHECK(bytes.size() >= 20, kRead, "'", path, "': GLB of ", bytes.size(), " bytes is shorter than its 20-byte header (truncated)");
    uint32_t version, length, json_len;
    std::memcpy(&version, bytes.data() + 4, 4);
    std::memcpy(&length, bytes.data() + 8, 4);
    std::memcpy(&json_len, bytes.data() + 12, 4);
    PUP_CHECK(version == 2, kRead, "'", path, "': GLB version: got ", version, ", expected 2");
    PUP_CHECK(length <= bytes.size(), kRead, "'", path, "': GLB header says ", length, " bytes, the file has ",
              bytes.size(), " (truncated)");
    PUP_CHECK(uint64_t(json_len) + 20 <= length, kRead, "'", path, "': GLB JSON chunk of ", json_len,
              " bytes runs past the ", length, "-byte file (truncated or corrupt)");
    ok = loader.LoadBinaryFromMemory(&g, &err, &warn, bytes.data(), unsigned(length), dir);
  } else {
    ok = loader.LoadASCIIFromString(&g, &err, &warn, reinterpret_cast<const char*>(bytes.data()),
                                    unsigned(bytes.size()), dir);
  }
  auto trim = [](std::string s) {
    while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
    for (char& c : s)
      if (c == '\n') c = ';';
    return s;
  };
  PUP_CHECK(ok, kRead, "'", path, "': not a valid glTF file: ", trim(err.empty() ? "unknown parse error" : err));
  Reader r(g, path, bytes.size(), opts);
  GltfModel out = r.read();
  if (!warn.empty()) {
    out.warnings.push_back("tinygltf: " + trim(warn));
    out.mesh.warnings.push_back(out.warnings.back());
  }
  return out;
}

}  // namespace pup::io
