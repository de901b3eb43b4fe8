#pragma once
// Internal to the renderer: the per-render data shared by render(), render_reference() and the
// backward pass (vertices in world and NDC space, normals, pixel centres, constants), and the
// stages after the z-buffer that both renderers share.
#include <array>
#include <cstdint>
#include <vector>

#include "anim/raster.h"
#include "anim/raster_pixel.h"

namespace pup::anim::detail {

struct RenderSetup {
  int64_t T = 0, V = 0, F = 0, H = 0, W = 0;
  DType dtype = DType::F32;
  std::vector<std::array<int32_t, 3>> faces;
  std::vector<double> world;    // [T*V*3]
  std::vector<double> ndc;      // [T*V*3] x_ndc, y_ndc, view z
  std::vector<double> normals;  // [T*V*3] unit vertex normals (when shading)
  std::vector<double> nsum;     // [T*V*3] their unnormalised sums
  std::vector<double> colors;   // [V*3]
  std::vector<double> xs, ys;   // NDC of the pixel centres per column / row
  double R[9], Tc[3], sx = 1, sy = 1;
  double range_x = 2, range_y = 2;  // NDC extent of each image axis
  px::Options opt;
  px::ShadeConst shade;

  // Columns (rows) whose pixel centres lie in [lo, hi] NDC, give or take 1e-7 pixel (so no
  // centre the exact test would accept is left out), clamped to the image; empty when c0 > c1.
  void col_range(double lo, double hi, int64_t& c0, int64_t& c1) const;
  void row_range(double lo, double hi, int64_t& r0, int64_t& r1) const;
};

RenderSetup make_setup(const Tensor& verts, const Tensor& faces, const Tensor& colors, const Camera& cam,
                       const RenderOptions& opt, const char* where);
// The same into an existing setup, whose vectors keep their capacity.
void make_setup_into(RenderSetup& s, const Tensor& verts, const Tensor& faces, const Tensor& colors,
                     const Camera& cam, const RenderOptions& opt, const char* where);

// Output images kept between renders: a slot is handed out again (as a fresh tensor on the same
// storage, so no autograd state carries over) when only the slot still holds its storage.
struct OutputSlots {
  Tensor pix_to_face, zbuf, bary, dists, silhouette, rgb;
};
Tensor reuse_or_empty(Tensor* slot, const Shape& shape, DType dtype);

// Fragments, silhouette and (if opt.rgb) the shaded image from a finished z-buffer; images come
// from `slots` when given.
Render fragments_and_shading(const RenderSetup& s, const std::vector<int32_t>& p2f, const RenderOptions& opt,
                             OutputSlots* slots = nullptr);

// Adjoints of frame t's vertex normals and of its NDC projection, added into gworld [V*3].
void vertex_normals_backward(const RenderSetup& s, int64_t t, const double* gnormal, double* gworld);
void ndc_backward(const RenderSetup& s, int64_t t, const double* gndc, double* gworld);

}  // namespace pup::anim::detail
