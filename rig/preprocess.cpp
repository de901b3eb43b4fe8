#include "rig/preprocess.h"

#include <algorithm>
#include <cmath>

#include "core/dtype.h"
#include "core/error.h"
#include "core/rng.h"
#include "rig/sampling.h"
#include "rig/watertight.h"

namespace pup::rig {

namespace {

struct Sampled {
  Mesh surface;
  Affine to_shell;
  SurfaceSamples samples;
};

Sampled sample_stage(const Mesh& mesh, const PreprocessOptions& o, double default_scale, const char* where) {
  validate(mesh);
  PUP_CHECK(o.num_points > 0, where, "num_points: got ", o.num_points, ", expected > 0");
  auto report = [&](float f) {
    if (o.progress) o.progress(f);
  };
  Sampled r;
  double scale = o.shell_scale > 0 ? o.shell_scale : default_scale;
  if (o.watertight) {
    WatertightOptions wo;
    wo.resolution = o.resolution;
    wo.scale_factor = scale;
    wo.progress = [&](float f) { report(0.9f * f); };
    WatertightShell sh = watertight_shell(mesh, wo);
    r.surface = std::move(sh.mesh);
    r.to_shell = sh.to_grid;
    PUP_CHECK(!r.surface.triangles.empty(), where, "watertight shell has no triangles (resolution ", o.resolution,
              " too coarse for this mesh?)");
  } else {
    r.surface.positions = mesh.positions;
    r.surface.triangles = mesh.triangles;
    r.surface.source = mesh.source;
    r.to_shell = shell_normalization(mesh.positions, mesh.triangles, scale);
  }
  Generator gen(o.seed);
  r.samples = sample_surface(r.surface.positions, r.surface.triangles, o.num_points, gen);
  report(0.95f);
  return r;
}

inline float h(float v) { return f16_to_f32(f32_to_f16(v)); }

Tensor pack(const std::vector<Vec3d>& p, const std::vector<Vec3d>& n) {
  Tensor t = empty({int64_t(p.size()), 6}, DType::F32);
  float* d = t.data<float>();
  for (size_t i = 0; i < p.size(); ++i)
    for (int a = 0; a < 3; ++a) {
      d[6 * i + size_t(a)] = float(p[i][size_t(a)]);
      d[6 * i + 3 + size_t(a)] = float(n[i][size_t(a)]);
    }
  return t;
}

void bbox(const std::vector<Vec3d>& p, Vec3d& lo, Vec3d& hi) {
  lo = hi = p[0];
  for (const Vec3d& q : p)
    for (int a = 0; a < 3; ++a) {
      lo[size_t(a)] = std::min(lo[size_t(a)], q[size_t(a)]);
      hi[size_t(a)] = std::max(hi[size_t(a)], q[size_t(a)]);
    }
}

void round_all_f16(std::vector<Vec3d>& v) {
  for (Vec3d& p : v)
    for (double& c : p) c = round_to_f16(c);
}

}  // namespace

PointCloud prepare_skeleton_input(const Mesh& mesh, const PreprocessOptions& options) {
  const char* where = "prepare_skeleton_input";
  Sampled s = sample_stage(mesh, options, 0.95, where);
  std::vector<Vec3d> pts = std::move(s.samples.points), nrm = std::move(s.samples.normals);
  PointCloud out;
  Normalization& nz = out.normalization;
  nz.to_shell = s.to_shell;
  if (options.round_f16) {
    // The reference casts in the mesh's own frame, before normalising.
    double m = 0;
    for (const Vec3d& p : pts)
      for (double c : p) m = std::max(m, std::fabs(c));
    PUP_CHECK(m < 65504.0, where, "mesh coordinates up to ", m,
              " overflow float16 (the reference's point cast); rescale the mesh or set round_f16 = false");
    round_all_f16(pts);
    round_all_f16(nrm);
    nz.to_cloud = unit_cube_f16(pts, 0.9995);
  } else {
    nz.to_cloud = unit_cube(pts, 0.9995);
    for (Vec3d& p : pts) p = nz.to_cloud.apply(p);
  }
  // transform_params of skeleton/demo.py: float32 values, pc bbox taken from the float32 points.
  for (double& c : nz.to_cloud.center) c = double(float(c));
  nz.to_cloud.scale = double(float(nz.to_cloud.scale));
  Vec3d lo, hi;
  bbox(pts, lo, hi);
  float ext = 0;
  for (int a = 0; a < 3; ++a) {
    float l = float(lo[size_t(a)]), u = float(hi[size_t(a)]);
    nz.cloud_to_joint.center[size_t(a)] = double((l + u) / 2.0f);
    ext = std::max(ext, u - l);
  }
  nz.cloud_to_joint.scale = 1.0 / double(float(double(ext) + 1e-5));
  out.points = pack(pts, nrm);
  out.surface = std::move(s.surface);
  out.faces = std::move(s.samples.faces);
  if (options.progress) options.progress(1.0f);
  return out;
}

PointCloud prepare_skinning_input(const Mesh& mesh, const PreprocessOptions& options) {
  const char* where = "prepare_skinning_input";
  Sampled s = sample_stage(mesh, options, 0.9, where);
  std::vector<Vec3d> pts = std::move(s.samples.points), nrm = std::move(s.samples.normals);
  PointCloud out;
  Normalization& nz = out.normalization;
  nz.to_shell = s.to_shell;
  // process_mesh_to_pc: normalised in double, then the float16 cast of points and normals.
  nz.to_cloud = unit_cube(pts, 0.9995);
  for (Vec3d& p : pts) p = nz.to_cloud.apply(p);
  if (options.round_f16) {
    round_all_f16(pts);
    round_all_f16(nrm);
  }
  // SkinData._process_data: (x - c) / (longest side + 1e-5) by the sample points' bbox, the points
  // being a float16 array (so centre and side are float16 results) when round_f16 is on.
  Vec3d lo, hi;
  bbox(pts, lo, hi);
  double ext = 0;
  for (int a = 0; a < 3; ++a) {
    if (options.round_f16) {
      float l = float(lo[size_t(a)]), u = float(hi[size_t(a)]);
      nz.cloud_to_joint.center[size_t(a)] = h(h(u + l) / 2.0f);
      ext = std::max(ext, double(h(u - l)));
    } else {
      nz.cloud_to_joint.center[size_t(a)] = (hi[size_t(a)] + lo[size_t(a)]) / 2;
      ext = std::max(ext, hi[size_t(a)] - lo[size_t(a)]);
    }
  }
  nz.cloud_to_joint.scale = 1.0 / (ext + 1e-5);
  // Mesh vertices and rig joints: normalize_to_unit_cube of the raw vertex list (all of them).
  std::vector<Vec3d> verts(mesh.positions.size());
  for (size_t v = 0; v < verts.size(); ++v) verts[v] = {mesh.positions[v][0], mesh.positions[v][1], mesh.positions[v][2]};
  nz.to_vertex_cube = unit_cube(verts, 0.9995);
  nz.has_vertex_cube = true;
  out.points = pack(pts, nrm);
  out.surface = std::move(s.surface);
  out.faces = std::move(s.samples.faces);
  if (options.progress) options.progress(1.0f);
  return out;
}

}  // namespace pup::rig
