#include "io/animate_job.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numeric>
#include <random>

#include "anim/track.h"
#include "anim/visibility.h"
#include "core/error.h"
#include "core/ops/index.h"
#include "core/ops/view.h"

namespace pup::io {

namespace {

namespace fs = std::filesystem;

// Rows without weight follow their nearest joint (LBS would collapse them to the origin).
void bind_unweighted(std::vector<float>& w, int64_t V, int32_t J, const std::vector<double>& verts,
                     const std::vector<double>& joints) {
  for (int64_t v = 0; v < V; ++v) {
    double s = 0;
    for (int32_t j = 0; j < J; ++j) s += w[size_t(v * J + j)];
    if (s > 1e-8) {
      for (int32_t j = 0; j < J; ++j) w[size_t(v * J + j)] = float(w[size_t(v * J + j)] / s);
      continue;
    }
    int32_t best = 0;
    double bd = 1e300;
    for (int32_t j = 0; j < J; ++j) {
      double d = 0;
      for (int k = 0; k < 3; ++k) d += std::pow(verts[size_t(v * 3 + k)] - joints[size_t(j * 3 + k)], 2);
      if (d < bd) bd = d, best = j;
    }
    w[size_t(v * J + best)] = 1;
  }
}

}  // namespace

Tensor vertex_albedo(const rig::Mesh& m) {
  const int64_t V = m.num_vertices();
  std::vector<float> c(size_t(V * 3), 0.8f);
  std::vector<int32_t> mat(static_cast<size_t>(V), -1);
  for (const rig::Part& p : m.parts)
    for (int32_t f = p.first_triangle; f < p.first_triangle + p.triangle_count && f < int32_t(m.triangles.size()); ++f)
      for (int32_t v : m.triangles[size_t(f)]) mat[size_t(v)] = p.material;
  std::vector<Image> tex(m.images.size());
  std::vector<char> tex_ok(m.images.size(), 0);
  for (int64_t v = 0; v < V; ++v) {
    const int32_t mi = mat[size_t(v)];
    if (mi < 0 || mi >= int32_t(m.materials.size())) continue;
    const rig::Material& mt = m.materials[size_t(mi)];
    float rgb[3] = {mt.base_color[0], mt.base_color[1], mt.base_color[2]};
    const int32_t ti = mt.base_color_texture;
    if (ti >= 0 && ti < int32_t(m.images.size()) && !m.uvs.empty()) {
      if (!tex_ok[size_t(ti)]) {
        tex_ok[size_t(ti)] = 2;
        try {
          const auto& b = m.images[size_t(ti)].bytes;
          tex[size_t(ti)] = convert_channels(decode_image(b.data(), b.size(), "texture"), 3);
          tex_ok[size_t(ti)] = 1;
        } catch (const Error&) {
        }
      }
      if (tex_ok[size_t(ti)] == 1) {
        const Image& im = tex[size_t(ti)];
        float u = m.uvs[size_t(v)][0], w = m.uvs[size_t(v)][1];
        u -= std::floor(u);
        w -= std::floor(w);
        int x = std::clamp(int(u * float(im.width)), 0, im.width - 1);
        int y = std::clamp(int(w * float(im.height)), 0, im.height - 1);
        for (int k = 0; k < 3; ++k) rgb[k] *= float(im.at(y, x, k)) / 255.0f;
      }
    }
    for (int k = 0; k < 3; ++k) c[size_t(v * 3 + k)] = rgb[k];
  }
  if (!m.colors.empty())
    for (int64_t v = 0; v < V; ++v)
      for (int k = 0; k < 3; ++k) c[size_t(v * 3 + k)] *= m.colors[size_t(v)][size_t(k)];
  return from_vector<float>(c, {V, 3});
}

AnimationRig animation_rig(const rig::Mesh& mesh, const rig::Skeleton& skeleton, const rig::SkinWeights& weights) {
  AnimationRig r;
  r.mesh = mesh;
  r.skeleton = skeleton;
  r.weights = weights;
  r.norm = anim::bbox_normalization(mesh.positions);
  const int64_t V = mesh.num_vertices();
  const int32_t J = skeleton.num_joints();
  std::vector<double> v(size_t(V * 3)), j(size_t(J * 3));
  for (int64_t i = 0; i < V; ++i)
    for (int k = 0; k < 3; ++k)
      v[size_t(i * 3 + k)] = (double(mesh.positions[size_t(i)][size_t(k)]) - r.norm.center[size_t(k)]) * r.norm.scale;
  for (int32_t i = 0; i < J; ++i)
    for (int k = 0; k < 3; ++k)
      j[size_t(i * 3 + k)] = (double(skeleton.joints[size_t(i)][size_t(k)]) - r.norm.center[size_t(k)]) * r.norm.scale;
  std::vector<float> w = weights.w;
  bind_unweighted(w, V, J, v, j);
  r.rm.vertices = from_vector<double>(v, {V, 3}, DType::F32);
  std::vector<int64_t> f;
  for (const rig::Tri& t : mesh.triangles) f.insert(f.end(), t.begin(), t.end());
  r.rm.faces = from_vector<int64_t>(f, {mesh.num_triangles(), 3});
  r.rm.weights = from_vector<float>(w, {V, J});
  r.rm.colors = vertex_albedo(mesh);
  r.rm.kin = anim::make_kinematics(skeleton.parents, from_vector<double>(j, {J, 3}, DType::F32));
  r.order.resize(size_t(J));
  std::iota(r.order.begin(), r.order.end(), 0);
  return r;
}

AnimationRig animation_rig_from_case(const ClipCase& c, const rig::Mesh* glb_mesh) {
  AnimationRig r;
  r.norm.center = c.norm_center;
  r.norm.scale = c.norm_scale;
  const int64_t V = c.num_vertices;
  const int32_t J = int32_t(c.num_joints);
  Tensor v0 = select(c.vertices, 0, 0).contiguous(), j0 = select(c.joint_positions, 0, 0).contiguous();
  std::vector<int32_t> parents = c.parents;
  int32_t root = c.root_joint >= 0 && c.root_joint < J ? c.root_joint : 0;
  for (int32_t j = 0; j < J; ++j)
    if (parents[size_t(j)] < 0 && j != root) {
      parents[size_t(j)] = root;
      r.warnings.push_back(str("joint '", c.joint_names[size_t(j)], "' is a second root: attached to '",
                               c.joint_names[size_t(root)], "'"));
    }
  r.rm.kin = anim::make_kinematics(parents, j0);
  r.rm.vertices = v0;
  r.rm.faces = c.faces;
  std::vector<float> w = clip_case_dense_weights(c).to_vector<float>();
  bind_unweighted(w, V, J, v0.to_vector<double>(), j0.to_vector<double>());
  r.rm.weights = from_vector<float>(w, {V, J});

  rig::Skeleton unsorted = anim::kinematics_skeleton(r.rm.kin, r.norm, {}, c.joint_names);
  r.skeleton = rig::sort_parents_first(unsorted, &r.order);
  r.weights.num_vertices = V;
  r.weights.num_joints = J;
  r.weights.w.resize(size_t(V * J));
  for (int64_t i = 0; i < V; ++i)
    for (int32_t k = 0; k < J; ++k) r.weights.at(i, k) = w[size_t(i * J + r.order[size_t(k)])];

  std::vector<float> pv = v0.to_vector<float>();
  std::vector<int64_t> fv = c.faces.to_vector<int64_t>();
  const rig::Mesh* g = glb_mesh;
  bool same = g && g->num_vertices() == V && g->num_triangles() == c.num_faces;
  for (int64_t f = 0; same && f < c.num_faces; ++f)
    for (int k = 0; k < 3; ++k) same = same && g->triangles[size_t(f)][size_t(k)] == fv[size_t(f * 3 + k)];
  if (same) {
    r.mesh = *g;
  } else {
    r.mesh = rig::Mesh();
    for (int64_t f = 0; f < c.num_faces; ++f)
      r.mesh.triangles.push_back({int32_t(fv[size_t(f * 3)]), int32_t(fv[size_t(f * 3 + 1)]), int32_t(fv[size_t(f * 3 + 2)])});
    if (g) r.warnings.push_back("the GLB's vertex order differs from the case's: the output has no materials");
  }
  r.mesh.positions.resize(size_t(V));
  for (int64_t i = 0; i < V; ++i)
    for (int k = 0; k < 3; ++k)
      r.mesh.positions[size_t(i)][size_t(k)] = float(pv[size_t(i * 3 + k)] / r.norm.scale + r.norm.center[size_t(k)]);
  if (same) {
    // The GLB's normals belong to its own bind mesh: drop them (viewers then shade flat) when the
    // case's rest mesh is somewhere else (clipstart pose, another bind-to-world choice).
    double dev = 0;
    for (int64_t i = 0; i < V; ++i)
      for (int k = 0; k < 3; ++k)
        dev = std::max(dev, std::abs((double(g->positions[size_t(i)][size_t(k)]) - r.norm.center[size_t(k)]) *
                                         r.norm.scale - double(pv[size_t(i * 3 + k)])));
    if (dev > 1e-3) {
      r.mesh.normals.clear();
      r.warnings.push_back(str("the case's rest mesh is not the GLB's bind mesh (", dev,
                               " normalised units apart): normals dropped"));
    }
  }
  r.rm.colors = vertex_albedo(r.mesh);
  return r;
}

Tensor to_working_size(const Tensor& field, const VideoFrames& vf, int64_t S, double value_scale) {
  const int64_t H = field.size(0), W = field.size(1), C = field.size(2);
  std::vector<float> src = field.to(DType::F32).contiguous().to_vector<float>(), out(size_t(S * S * C), 0.f);
  auto at = [&](int64_t y, int64_t x, int64_t c) -> double {
    return (y < 0 || x < 0 || y >= H || x >= W) ? 0.0 : double(src[size_t((y * W + x) * C + c)]);
  };
  for (int64_t i = 0; i < S; ++i)
    for (int64_t j = 0; j < S; ++j) {
      const double y = (i + 0.5) * vf.scale - vf.pad_y - 0.5, x = (j + 0.5) * vf.scale - vf.pad_x - 0.5;
      const int64_t y0 = int64_t(std::floor(y)), x0 = int64_t(std::floor(x));
      const double fy = y - y0, fx = x - x0;
      for (int64_t c = 0; c < C; ++c) {
        const double v = (1 - fy) * ((1 - fx) * at(y0, x0, c) + fx * at(y0, x0 + 1, c)) +
                         fy * ((1 - fx) * at(y0 + 1, x0, c) + fx * at(y0 + 1, x0 + 1, c));
        out[size_t((i * S + j) * C + c)] = float(v * value_scale);
      }
    }
  return from_vector<float>(out, {S, S, C});
}

Tensor load_joint_tracks(const std::string& path, int64_t T, int32_t J, const VideoFrames& vf) {
  Tensor t = read_npy(path).to(DType::F32);
  if (t.dim() == 4 && t.size(0) == 1) t = select(t, 0, 0);
  PUP_CHECK(t.dim() == 3 && t.size(0) >= T && t.size(1) == J && t.size(2) == 2, "animate",
            "'", path, "': tracks: got ", t.str(), ", expected [T >= ", T, ", ", J, ", 2]");
  t = narrow(t, 0, 0, T).contiguous();
  std::vector<float> p = t.to_vector<float>();
  for (size_t i = 0; i < p.size(); i += 2) {
    p[i] = float((p[i] + vf.pad_x) / vf.scale);
    p[i + 1] = float((p[i + 1] + vf.pad_y) / vf.scale);
  }
  return from_vector<float>(p, {T, J, 2});
}

void keep_frames(VideoFrames& vf, int64_t T) {
  PUP_CHECK(T >= 1 && T <= vf.rgb.size(0), "keep_frames", "frames: got ", T, ", expected 1..", vf.rgb.size(0));
  if (T == vf.rgb.size(0)) return;
  vf.rgb = narrow(vf.rgb, 0, 0, T).contiguous();
  vf.mask = narrow(vf.mask, 0, 0, T).contiguous();
}

AnimateTargets animate_targets(const AnimationRig& r, const VideoFrames& vf, const anim::Camera& cam,
                               const AnimateTargetOptions& o, const FramesAtSize& frames_at) {
  const int64_t T = vf.rgb.size(0), size = o.size;
  AnimateTargets out;
  anim::VideoTargets& vt = out.targets;
  vt.camera = cam;
  vt.fps = o.fps;
  vt.mask = vf.mask;
  if (!o.flow_dir.empty()) {
    std::vector<std::string> files;
    for (const auto& e : fs::directory_iterator(o.flow_dir))
      if (e.path().extension() == ".flo") files.push_back(e.path().string());
    std::sort(files.begin(), files.end());
    PUP_CHECK(int64_t(files.size()) >= T - 1, "animate", "--flow '", o.flow_dir, "': .flo files: got ", files.size(),
              ", expected ", T - 1, " (one per consecutive frame pair)");
    std::vector<Tensor> f;
    for (int64_t t = 0; t + 1 < T; ++t) {
      Tensor fl = read_flo(files[size_t(t)]);
      PUP_CHECK(fl.size(0) == vf.source_height && fl.size(1) == vf.source_width, "animate", "'", files[size_t(t)],
                "': flow of ", fl.size(1), "x", fl.size(0), ", expected the frames' ", vf.source_width, "x",
                vf.source_height);
      f.push_back(unsqueeze(to_working_size(fl, vf, size, 1.0 / vf.scale), 0));
      out.inputs.push_back(files[size_t(t)]);
    }
    vt.flow = concat(f, 0);
  }
  if (!o.depth_file.empty()) {
    Tensor d = read_npy(o.depth_file).to(DType::F32);
    PUP_CHECK(d.dim() == 3 && d.size(0) >= T && d.size(1) == vf.source_height && d.size(2) == vf.source_width,
              "animate", "--depth '", o.depth_file, "': shape ", d.str(), ", expected [", T, ", ", vf.source_height,
              ", ", vf.source_width, "] (frames, height, width)");
    std::vector<Tensor> f;
    for (int64_t t = 0; t < T; ++t) f.push_back(unsqueeze(select(to_working_size(unsqueeze(select(d, 0, t), 2), vf, size, 1.0), 2, 0), 0));
    vt.depth = concat(f, 0);
    out.inputs.push_back(o.depth_file);
  }
  if (o.use_rgb) vt.rgb = vf.rgb;
  const int32_t J = r.rm.kin.num_joints();
  Tensor joints0 = from_vector<double>(r.rm.kin.rest_joints, {J, 3}, DType::F32);
  vt.joint_visible = anim::joint_visibility(r.rm.vertices, r.rm.faces, cam, joints0);
  if (!o.tracks_file.empty()) {
    vt.joint_tracks = load_joint_tracks(o.tracks_file, T, J, vf);
    return out;
  }
  Tensor vis = anim::vertex_visibility(r.rm.vertices, r.rm.faces, cam);
  std::vector<float> vv = vis.to_vector<float>();
  std::vector<int64_t> ids;
  for (size_t i = 0; i < vv.size(); ++i)
    if (vv[i] > 0) ids.push_back(int64_t(i));
  std::mt19937_64 rng(o.seed);
  std::shuffle(ids.begin(), ids.end(), rng);
  if (int64_t(ids.size()) > o.vertex_tracks) ids.resize(size_t(o.vertex_tracks));
  std::sort(ids.begin(), ids.end());
  const int64_t n_vert_tracks = int64_t(ids.size());
  out.vertex_tracks = n_vert_tracks;
  const int64_t track_size = std::clamp<int64_t>(std::max(vf.source_width, vf.source_height), size, 1024);
  anim::Camera tcam = cam;
  tcam.width = tcam.height = track_size;
  std::vector<float> seeds = anim::project_points(tcam, joints0).to_vector<float>();
  std::vector<float> rv = r.rm.vertices.to_vector<float>();
  Tensor idt = from_vector<int64_t>(ids, {n_vert_tracks});
  if (n_vert_tracks > 0) {
    std::vector<float> sel;
    for (int64_t i : ids) sel.insert(sel.end(), rv.begin() + i * 3, rv.begin() + i * 3 + 3);
    Tensor pv = anim::project_points(tcam, from_vector<float>(sel, {n_vert_tracks, 3}));
    std::vector<float> p = pv.to_vector<float>();
    seeds.insert(seeds.end(), p.begin(), p.end());
  }
  const int64_t N = int64_t(seeds.size() / 2);
  Tensor track_rgb = vf.rgb;
  if (track_size != size) {
    PUP_CHECK(bool(frames_at), "animate", "the tracker needs the frames at ", track_size, " px and got no source");
    track_rgb = narrow(frames_at(track_size), 0, 0, T).contiguous();
  }
  anim::Tracks tr = anim::track_points(anim::to_gray(track_rgb), from_vector<float>(seeds, {N, 2}));
  if (track_size != size) {
    std::vector<float> p = tr.points.to_vector<float>();
    for (float& x : p) x = float(double(x) * double(size) / double(track_size));
    tr.points = from_vector<float>(p, tr.points.shape());
  }
  vt.joint_tracks = narrow(tr.points, 1, 0, J).contiguous();
  vt.track_valid = narrow(tr.valid, 1, 0, J).contiguous();
  if (n_vert_tracks > 0) {
    vt.vert_tracks = narrow(tr.points, 1, J, n_vert_tracks).contiguous();
    vt.vert_track_ids = idt;
    vt.vert_visible = ones({n_vert_tracks});
    vt.vert_track_valid = narrow(tr.valid, 1, J, n_vert_tracks).contiguous();
  }
  return out;
}

}  // namespace pup::io
