#include "rig/watertight.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "rig/marching_cubes.h"
#include "rig/sdf.h"

namespace pup::rig {

Affine shell_normalization(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles,
                           double scale_factor) {
  PUP_CHECK(!triangles.empty(), "watertight_shell", "triangle count: got 0, expected > 0");
  Vec3d lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
  for (const Tri& t : triangles)
    for (int c = 0; c < 3; ++c) {
      PUP_CHECK(t[size_t(c)] >= 0 && size_t(t[size_t(c)]) < positions.size(), "watertight_shell",
                "vertex index: got ", t[size_t(c)], ", expected in [0, ", positions.size(), ")");
      const Vec3& p = positions[size_t(t[size_t(c)])];
      for (int a = 0; a < 3; ++a) {
        lo[size_t(a)] = std::min(lo[size_t(a)], double(p[size_t(a)]));
        hi[size_t(a)] = std::max(hi[size_t(a)], double(p[size_t(a)]));
      }
    }
  double extent = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
  PUP_CHECK(extent > 0 && std::isfinite(extent), "watertight_shell", "mesh extent: got ", extent,
            ", expected a positive finite size (all vertices coincide?)");
  PUP_CHECK(scale_factor > 0 && scale_factor < 1, "watertight_shell", "scale factor: got ", scale_factor,
            ", expected in (0, 1) so the mesh stays inside the grid");
  Affine t;
  for (int a = 0; a < 3; ++a) t.center[size_t(a)] = (lo[size_t(a)] + hi[size_t(a)]) * 0.5;
  t.scale = 2.0 * scale_factor / extent;
  return t;
}

WatertightShell watertight_shell(const Mesh& mesh, const WatertightOptions& options) {
  validate(mesh);
  const int64_t n = options.resolution;
  PUP_CHECK(n >= 4 && n <= 1024, "watertight_shell", "resolution: got ", n, ", expected in [4, 1024]");
  auto report = [&](float f) {
    if (options.progress) options.progress(f);
  };
  WatertightShell out;
  out.to_grid = shell_normalization(mesh.positions, mesh.triangles, options.scale_factor);
  // The distance field sees f32 vertices, as mesh2sdf's binding converts them.
  std::vector<Vec3> normalized(mesh.positions.size());
  for (size_t v = 0; v < normalized.size(); ++v) {
    const Vec3& p = mesh.positions[v];
    Vec3d q = out.to_grid.apply({p[0], p[1], p[2]});
    normalized[v] = {float(q[0]), float(q[1]), float(q[2])};
  }
  SdfOptions so;
  so.progress = [&](float f) { report(0.85f * f); };
  Tensor sdf = mesh_sdf(normalized, mesh.triangles, n, so);
  float* d = sdf.data<float>();
  const int64_t cells = sdf.numel();
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < cells; ++i) d[i] = std::fabs(d[i]);

  double level = options.level > 0 ? options.level : 2.0 / double(n);
  IsoSurface iso = marching_cubes(sdf, float(level));
  out.mesh.positions.resize(iso.vertices.size());
  for (size_t v = 0; v < iso.vertices.size(); ++v) {
    Vec3d g;
    for (int a = 0; a < 3; ++a) g[size_t(a)] = double(iso.vertices[v][size_t(a)]) / double(n) * 2.0 - 1.0;
    Vec3d p = out.to_grid.invert(g);
    out.mesh.positions[v] = {float(p[0]), float(p[1]), float(p[2])};
  }
  out.mesh.triangles = std::move(iso.faces);
  out.mesh.source = mesh.source.empty() ? std::string("watertight shell") : mesh.source + " (watertight shell)";
  report(1.0f);
  return out;
}

}  // namespace pup::rig
