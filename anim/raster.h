#pragma once
// Differentiable mesh rendering as the reference configures PyTorch3D (spec 5.2): the naive
// rasteriser with one face per pixel (blur 0, no culling, perspective-correct barycentrics), the
// SoftSilhouetteShader alpha, and the SoftPhongShader RGB with a point light, default materials
// and vertex colours, over a white background.
//
// Conventions (PyTorch3D's): a pixel is sampled at its centre; row 0 is the top of the image and
// column 0 its left, so with NDC +X left / +Y up the centre of pixel (row i, column j) is
// x = 1 - (2j + 1) / W, y = 1 - (2i + 1) / H (square images; the shorter side spans [-1, 1]).
// Barycentrics divide by (signed area + 1e-8) and are then perspective-corrected; zbuf is the
// view-space depth interpolated with them; dists is the squared NDC distance from the pixel centre
// to the nearest edge of the face, negative inside. Background pixels hold -1 in pix_to_face,
// zbuf, bary and dists. A face is drawn at a pixel when the centre lies strictly inside it; among
// several the smallest depth wins, ties going to the lower face index.
//
// render() bins faces into square tiles and runs tiles and frames in parallel (OpenMP); every
// pixel is decided by one tile, so results do not depend on the thread count. Its outputs are
// differentiable with respect to the vertex positions (and the vertex colours): each output is one
// node whose backward is closed-form per pixel, accumulated into the vertices per frame in pixel
// order. render_reference() is the slow twin it is tested against: every pixel against every face,
// shading composed from small tensor ops, no gradients through the rasterisation.
//
// Faces with a vertex closer than znear / 2 are dropped (PyTorch3D clips them into smaller
// triangles instead; the reference's cameras sit far from the mesh, where this never happens).
#include <array>
#include <cstdint>
#include <memory>

#include "anim/camera.h"
#include "core/tensor.h"

namespace pup::anim {

struct RasterSettings {
  double blur_radius = 0;           // squared NDC units, as PyTorch3D's blur_radius
  bool perspective_correct = true;  // PyTorch3D's choice for a perspective camera
  bool cull_backfaces = false;
  int clip_barycentric = -1;        // -1: PyTorch3D's default (on iff blur_radius > 0)
  int tile_size = 16;               // pixels per tile side (speed only)
};

// PointLights, Materials and BlendParams as the reference renderer sets them up.
struct Shading {
  std::array<double, 3> light_location{0, 0, 3};  // world
  std::array<double, 3> ambient{0.5, 0.5, 0.5}, diffuse{0.3, 0.3, 0.3}, specular{0.2, 0.2, 0.2};
  std::array<double, 3> material_ambient{1, 1, 1}, material_diffuse{1, 1, 1}, material_specular{1, 1, 1};
  double shininess = 64;
  double sigma = 1e-4, gamma = 1e-4;             // soft blending (silhouette edge width, depth)
  std::array<double, 3> background{1, 1, 1};     // RGB behind the mesh (the silhouette's is 0)
};

// Memory a caller that renders the same sizes over and over (the optimiser) lends to render():
// the previous call's internal buffers and output images are reused when nothing else holds them
// any more (otherwise fresh ones are made), so a loop stops paying page faults and zero-fills for
// several T x H x W images per call. One render at a time per workspace.
struct RenderWorkspace;
std::shared_ptr<RenderWorkspace> make_render_workspace();

struct RenderOptions {
  RasterSettings raster;
  Shading shading;
  bool rgb = true;         // needs vertex colours
  bool silhouette = true;
  bool depth = false;      // zbuf
  bool bary = false;
  bool dists = false;
  bool pix_to_face = true;  // false: Render::pix_to_face is left undefined (saves an i64 image)
  std::shared_ptr<RenderWorkspace> workspace;  // optional, see above
};

// Every tensor has a leading frame axis T; those not requested are undefined.
struct Render {
  Tensor pix_to_face;  // [T, H, W] i64, -1 for background (unless RenderOptions::pix_to_face is off)
  Tensor zbuf;         // [T, H, W]
  Tensor bary;         // [T, H, W, 3]
  Tensor dists;        // [T, H, W]
  Tensor silhouette;   // [T, H, W] alpha of the soft silhouette (equal to the Phong alpha)
  Tensor rgb;          // [T, H, W, 3]
};

// verts [T, V, 3] or [V, 3] in world space (f32/f64), faces [F, 3] (i64 or i32), colours [V, 3]
// (same dtype as verts; may be undefined when rgb is off). The image size is the camera's.
Render render(const Tensor& verts, const Tensor& faces, const Tensor& colors, const Camera& cam,
              const RenderOptions& opt = {});
Render render_reference(const Tensor& verts, const Tensor& faces, const Tensor& colors, const Camera& cam,
                        const RenderOptions& opt = {});

// PyTorch3D verts_normals_packed: sum over the faces of a vertex of the face's (area-weighted)
// normal (v2 - v1) x (v0 - v1), normalised with eps 1e-6. verts [..., V, 3] -> [..., V, 3].
Tensor vertex_normals(const Tensor& verts, const Tensor& faces);

}  // namespace pup::anim
