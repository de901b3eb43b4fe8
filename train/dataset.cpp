#include "train/dataset.h"

#include <algorithm>
#include <filesystem>
#include <map>

#include "core/error.h"
#include "io/gltf.h"
#include "io/mesh_io.h"
#include "io/rig_txt.h"
#include "io/safetensors.h"
#include "rig/metrics.h"
#include "rig/preprocess.h"

namespace fs = std::filesystem;

namespace pup::train {

namespace {

const char* kW = "train.dataset";

bool has_ext(const std::string& p, const char* e) {
  std::string x = fs::path(p).extension().string();
  std::transform(x.begin(), x.end(), x.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return x == e;
}

uint64_t fnv1a(const std::string& s, uint64_t h = 1469598103934665603ull) {
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

}  // namespace

void keep_weighted_joints(rig::Skeleton& s, rig::SkinWeights& w) {
  PUP_CHECK(w.num_joints == s.num_joints(), kW, "weight columns: got ", w.num_joints, ", expected ", s.num_joints());
  std::vector<char> keep = rig::joints_with_weight(w);
  const int32_t J = s.num_joints();
  std::vector<int32_t> new_index(size_t(J), -1);
  rig::Skeleton r;
  for (int32_t j = 0; j < J; ++j) {
    if (!keep[size_t(j)]) continue;
    new_index[size_t(j)] = r.num_joints();
    int32_t p = s.parents[size_t(j)];
    while (p >= 0 && !keep[size_t(p)]) p = s.parents[size_t(p)];
    r.names.push_back(s.names[size_t(j)]);
    r.joints.push_back(s.joints[size_t(j)]);
    // Parents come first in s, so a kept ancestor already has its new index.
    r.parents.push_back(p >= 0 ? new_index[size_t(p)] : -1);
  }
  PUP_CHECK(r.num_joints() > 0, kW, "weighted joints: got 0, expected at least 1");
  int32_t first_root = -1;
  for (int32_t j = 0; j < r.num_joints(); ++j) {
    if (r.parents[size_t(j)] >= 0) continue;
    if (first_root < 0) first_root = j;
    else r.parents[size_t(j)] = first_root;
  }
  rig::SkinWeights nw = rig::select_joints(w, keep);
  rig::normalize_rows(nw);
  std::vector<int32_t> order;
  r = rig::sort_parents_first(r, &order);
  rig::SkinWeights ow = nw;
  for (int64_t v = 0; v < nw.num_vertices; ++v)
    for (int32_t j = 0; j < nw.num_joints; ++j) ow.at(v, j) = nw.at(v, order[size_t(j)]);
  s = std::move(r);
  w = std::move(ow);
}

RiggedAsset load_rigged_asset(const std::string& path) {
  RiggedAsset a;
  a.source = path;
  a.name = fs::path(path).stem().string();
  if (has_ext(path, ".glb") || has_ext(path, ".gltf")) {
    io::GltfReadOptions ro;
    ro.animations = false;
    io::GltfModel g = io::read_gltf(path, ro);
    PUP_CHECK(g.has_skin(), kW, path, ": the file has no skin");
    a.mesh = std::move(g.mesh);
    a.skeleton = std::move(g.skeleton);
    a.weights = std::move(g.weights);
  } else if (has_ext(path, ".txt")) {
    fs::path obj = fs::path(path).replace_extension(".obj");
    PUP_CHECK(fs::exists(obj), kW, path, ": no mesh '", obj.string(), "' next to the rig");
    a.mesh = io::read_obj(obj.string());
    // Skin lines index the OBJ's 'v' lines; map them onto the mesh's vertices.
    int64_t file_vertices = a.mesh.num_vertices();
    for (int32_t f : a.mesh.file_vertex) file_vertices = std::max<int64_t>(file_vertices, int64_t(f) + 1);
    io::RigTxt rt = io::read_rig_txt(path, file_vertices);
    PUP_CHECK(rt.has_skin(), kW, path, ": the rig has no skin lines");
    a.skeleton = rt.skeleton;
    a.weights.num_vertices = a.mesh.num_vertices();
    a.weights.num_joints = rt.weights.num_joints;
    a.weights.w.assign(size_t(a.weights.num_vertices * a.weights.num_joints), 0.f);
    for (int64_t v = 0; v < a.mesh.num_vertices(); ++v) {
      int64_t fv = a.mesh.file_vertex.empty() ? v : a.mesh.file_vertex[size_t(v)];
      for (int32_t j = 0; j < a.weights.num_joints; ++j) a.weights.at(v, j) = rt.weights.at(fv, j);
    }
  } else {
    PUP_CHECK(false, kW, path, ": unsupported file, expected .glb, .gltf or a RigNet .txt with an .obj");
  }
  keep_weighted_joints(a.skeleton, a.weights);
  return a;
}

std::vector<std::string> list_assets(const std::string& dir) {
  PUP_CHECK(fs::is_directory(dir), kW, "data folder '", dir, "' does not exist");
  std::vector<std::string> r;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    std::string p = e.path().string();
    if (has_ext(p, ".glb") || has_ext(p, ".gltf")) r.push_back(p);
    else if (has_ext(p, ".txt") && fs::exists(fs::path(p).replace_extension(".obj"))) r.push_back(p);
  }
  std::sort(r.begin(), r.end());
  return r;
}

std::vector<int32_t> nearest_indices(const std::vector<rig::Vec3>& from, const std::vector<rig::Vec3>& to) {
  PUP_CHECK(!to.empty(), kW, "nearest vertex: empty target set");
  std::vector<int32_t> r(from.size());
  const int64_t n = int64_t(from.size());
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) {
    const rig::Vec3& p = from[size_t(i)];
    double best = 1e300;
    int32_t bi = 0;
    for (size_t k = 0; k < to.size(); ++k) {
      double dx = double(p[0]) - to[k][0], dy = double(p[1]) - to[k][1], dz = double(p[2]) - to[k][2];
      double d = dx * dx + dy * dy + dz * dz;
      if (d < best) {
        best = d;
        bi = int32_t(k);
      }
    }
    r[size_t(i)] = bi;
  }
  return r;
}

rig::Skeleton PreparedSample::skeleton() const {
  rig::Skeleton s;
  const int64_t J = num_joints();
  const float* j = joints.data<float>();
  const int64_t* p = parents.data<int64_t>();
  for (int64_t i = 0; i < J; ++i) {
    s.names.push_back("joint" + std::to_string(i));
    s.joints.push_back({j[3 * i], j[3 * i + 1], j[3 * i + 2]});
    s.parents.push_back(int32_t(p[i]));
  }
  return s;
}

PreparedSample prepare_sample(const RiggedAsset& a, const DataOptions& o) {
  rig::PreprocessOptions pre;
  pre.num_points = o.num_points;
  pre.seed = o.seed ^ fnv1a(a.name);
  pre.watertight = o.watertight;
  pre.resolution = o.resolution;
  // Points stay in double until the trainer's own float16 step: the pose and the transforms come first.
  pre.round_f16 = false;
  rig::PointCloud pc = rig::prepare_skinning_input(a.mesh, pre);
  const int64_t K = pc.points.size(0);
  Tensor mesh_pts = pc.normalization.map(pc.points.contiguous(), rig::Space::Cloud, rig::Space::Mesh).contiguous();
  std::vector<float> pf = mesh_pts.to_vector<float>();

  PreparedSample s;
  s.name = a.name;
  std::vector<float> xyz(size_t(K * 3)), nrm(size_t(K * 3));
  std::vector<rig::Vec3> from(static_cast<size_t>(K));
  for (int64_t i = 0; i < K; ++i) {
    for (int k = 0; k < 3; ++k) {
      xyz[size_t(3 * i + k)] = pf[size_t(6 * i + k)];
      nrm[size_t(3 * i + k)] = pf[size_t(6 * i + 3 + k)];
    }
    from[size_t(i)] = {xyz[size_t(3 * i)], xyz[size_t(3 * i + 1)], xyz[size_t(3 * i + 2)]};
  }
  s.points = from_vector<float>(xyz, {K, 3});
  s.normals = from_vector<float>(nrm, {K, 3});
  const int32_t J = a.skeleton.num_joints();
  std::vector<int32_t> nn = nearest_indices(from, a.mesh.positions);
  std::vector<float> pw(size_t(K * J));
  for (int64_t i = 0; i < K; ++i)
    for (int32_t j = 0; j < J; ++j) pw[size_t(i * J + j)] = a.weights.at(nn[size_t(i)], j);
  s.point_weights = from_vector<float>(pw, {K, J});
  const int64_t V = a.mesh.num_vertices();
  std::vector<float> vv(size_t(V * 3));
  for (int64_t v = 0; v < V; ++v)
    for (int k = 0; k < 3; ++k) vv[size_t(3 * v + k)] = a.mesh.positions[size_t(v)][size_t(k)];
  s.vertices = from_vector<float>(vv, {V, 3});
  std::vector<int64_t> tri;
  for (const rig::Tri& t : a.mesh.triangles) tri.insert(tri.end(), {t[0], t[1], t[2]});
  s.triangles = from_vector<int64_t>(tri, {a.mesh.num_triangles(), 3});
  s.vertex_weights = from_vector<float>(a.weights.w, {V, J});
  std::vector<float> jj;
  std::vector<int64_t> pp;
  for (int32_t j = 0; j < J; ++j) {
    jj.insert(jj.end(), a.skeleton.joints[size_t(j)].begin(), a.skeleton.joints[size_t(j)].end());
    pp.push_back(a.skeleton.parents[size_t(j)]);
  }
  s.joints = from_vector<float>(jj, {J, 3});
  s.parents = from_vector<int64_t>(pp, {J});
  return s;
}

void write_prepared(const std::string& path, const PreparedSample& s) {
  io::write_safetensors(path,
                        {{"points", s.points}, {"normals", s.normals}, {"point_weights", s.point_weights},
                         {"vertices", s.vertices}, {"triangles", s.triangles}, {"vertex_weights", s.vertex_weights},
                         {"joints", s.joints}, {"parents", s.parents}},
                        {{"name", s.name}, {"format", "puppeteer-train-sample-1"}});
}

PreparedSample read_prepared(const std::string& path) {
  io::SafetensorsFile f = io::read_safetensors(path, false);
  auto get = [&](const char* n) {
    auto it = f.tensors.find(n);
    PUP_CHECK(it != f.tensors.end(), kW, path, ": cache entry without '", n, "'");
    return it->second.contiguous();
  };
  PreparedSample s;
  s.name = f.metadata.count("name") ? f.metadata.at("name") : fs::path(path).stem().string();
  s.points = get("points");
  s.normals = get("normals");
  s.point_weights = get("point_weights");
  s.vertices = get("vertices");
  s.triangles = get("triangles");
  s.vertex_weights = get("vertex_weights");
  s.joints = get("joints");
  s.parents = get("parents");
  return s;
}

Dataset::Dataset(const std::string& dir, const DataOptions& o) { load(list_assets(dir), o); }
Dataset::Dataset(const std::vector<std::string>& files, const DataOptions& o) { load(files, o); }

void Dataset::load(const std::vector<std::string>& files, const DataOptions& o) {
  if (!o.cache_dir.empty()) fs::create_directories(o.cache_dir);
  for (const std::string& f : files) {
    std::string cache;
    if (!o.cache_dir.empty()) {
      std::error_code ec;
      uint64_t h = fnv1a(fs::absolute(f).string());
      h = fnv1a(std::to_string(fs::file_size(f, ec)), h);
      h = fnv1a(std::to_string(o.num_points) + "/" + std::to_string(o.watertight) + "/" +
                    std::to_string(o.resolution) + "/" + std::to_string(o.seed),
                h);
      char hex[17];
      std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
      cache = (fs::path(o.cache_dir) / (fs::path(f).stem().string() + "_" + hex + ".safetensors")).string();
      if (fs::exists(cache)) {
        PreparedSample s = read_prepared(cache);
        if (o.max_joints > 0 && s.num_joints() > o.max_joints) {
          skipped_.push_back(f + ": " + std::to_string(s.num_joints()) + " weighted joints");
          continue;
        }
        samples_.push_back(std::move(s));
        ++cache_hits_;
        continue;
      }
    }
    RiggedAsset a = load_rigged_asset(f);
    if (o.max_joints > 0 && a.skeleton.num_joints() > o.max_joints) {
      skipped_.push_back(f + ": " + std::to_string(a.skeleton.num_joints()) + " weighted joints, more than " +
                         std::to_string(o.max_joints));
      continue;
    }
    PreparedSample s = prepare_sample(a, o);
    if (!cache.empty()) write_prepared(cache, s);
    samples_.push_back(std::move(s));
  }
}

}  // namespace pup::train
