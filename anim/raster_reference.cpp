// The slow twin of render(): every pixel tests every face in index order (PyTorch3D's naive
// kernel), and the Phong shading is composed from small tensor ops instead of the fused per-pixel
// kernel, so the two renderers share only the per-(pixel, face) definitions of raster_pixel.h.
#include <algorithm>
#include <limits>

#include "anim/raster.h"
#include "anim/raster_setup.h"
#include "core/autograd.h"
#include "core/ops/elementwise.h"
#include "core/ops/index.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"

namespace pup::anim {

namespace {

Tensor cross_last(const Tensor& a, const Tensor& b) {
  auto c = [](const Tensor& x, int64_t i) { return select(x, -1, i); };
  return stack({sub(mul(c(a, 1), c(b, 2)), mul(c(a, 2), c(b, 1))),
                sub(mul(c(a, 2), c(b, 0)), mul(c(a, 0), c(b, 2))),
                sub(mul(c(a, 0), c(b, 1)), mul(c(a, 1), c(b, 0)))},
               -1);
}

Tensor normalize_last(const Tensor& x, double eps) {
  return div(x, clamp_min(norm(x, 2, {-1}, true), eps));
}

Tensor vec3(const double* v, DType t) { return from_vector<double>({v[0], v[1], v[2]}, {3}, t); }

}  // namespace

Tensor vertex_normals(const Tensor& verts, const Tensor& faces) {
  PUP_CHECK(verts.dim() >= 2 && verts.size(-1) == 3 && faces.dim() == 2 && faces.size(1) == 3,
            "anim.vertex_normals", "shapes: got ", shape_str(verts.shape()), " and ",
            shape_str(faces.shape()), ", expected [..., V, 3] and [F, 3]");
  const int64_t vdim = verts.dim() - 2;
  Tensor f = faces.to(DType::I64);
  Tensor v0 = index_select(verts, vdim, select(f, 1, 0)), v1 = index_select(verts, vdim, select(f, 1, 1)),
         v2 = index_select(verts, vdim, select(f, 1, 2));
  Tensor fn = cross_last(sub(v2, v1), sub(v0, v1));
  Tensor acc = zeros_like(verts);
  for (int k = 0; k < 3; ++k) acc = index_add(acc, vdim, select(f, 1, k), fn);
  return normalize_last(acc, 1e-6);
}

Render render_reference(const Tensor& verts, const Tensor& faces, const Tensor& colors, const Camera& cam,
                        const RenderOptions& opt) {
  detail::RenderSetup s = detail::make_setup(verts, faces, colors, cam, opt, "anim.render_reference");
  const int64_t T = s.T, H = s.H, W = s.W, F = s.F;
  std::vector<int32_t> p2f(size_t(T * H * W), -1);
  px::Hit h;
  for (int64_t t = 0; t < T; ++t) {
    const double* ndc = s.ndc.data() + t * s.V * 3;
    std::vector<px::Face> fc;
    for (const auto& tri : s.faces) fc.push_back(px::make_face(ndc + 3 * tri[0], ndc + 3 * tri[1], ndc + 3 * tri[2]));
    for (int64_t y = 0; y < H; ++y)
      for (int64_t x = 0; x < W; ++x) {
        double best = std::numeric_limits<double>::infinity();
        int32_t bf = -1;
        for (int64_t f = 0; f < F; ++f) {
          if (!px::face_usable(fc[size_t(f)], s.opt)) continue;
          if (!px::eval(s.xs[size_t(x)], s.ys[size_t(y)], fc[size_t(f)], s.opt, h)) continue;
          if (h.pz < best) {
            best = h.pz;
            bf = int32_t(f);
          }
        }
        p2f[size_t((t * H + y) * W + x)] = bf;
      }
  }
  // Fragments (every field the shading needs), then the shading from tensor ops.
  RenderOptions geo = opt;
  geo.rgb = false;
  geo.depth = geo.bary = geo.dists = geo.pix_to_face = true;
  Render frag = detail::fragments_and_shading(s, p2f, geo);
  Render out;
  if (opt.pix_to_face) out.pix_to_face = frag.pix_to_face;
  if (opt.depth) out.zbuf = frag.zbuf;
  if (opt.bary) out.bary = frag.bary;
  if (opt.dists) out.dists = frag.dists;
  const DType dt = s.dtype;
  Tensor covered = gt(frag.pix_to_face.to(dt), -0.5);  // [T, H, W]
  Tensor prob = sigmoid(div(neg(frag.dists), s.shade.sigma));
  if (opt.silhouette) out.silhouette = where(covered, prob, zeros({}, dt));
  if (!opt.rgb) return out;

  NoGrad ng;
  Tensor V3 = verts.dim() == 3 ? verts : unsqueeze(verts, 0);
  Tensor normals = vertex_normals(V3, faces);
  const int64_t N = T * H * W;
  // Per pixel: the three vertices of its face, as rows of the frames' stacked vertices.
  std::vector<int64_t> face_v(static_cast<size_t>(N)), base_v(static_cast<size_t>(N));
  for (int64_t p = 0; p < N; ++p) {
    face_v[size_t(p)] = std::max<int32_t>(p2f[size_t(p)], 0);
    base_v[size_t(p)] = (p / (H * W)) * s.V;
  }
  Tensor face_of = from_vector<int64_t>(face_v, {N}), frame_base = from_vector<int64_t>(base_v, {N});
  Tensor fv = index_select(faces.to(DType::I64), 0, face_of);  // [N, 3]
  Tensor bary = reshape(frag.bary, {N, 3});
  Tensor Pflat = reshape(V3, {T * s.V, 3}), Nflat = reshape(normals, {T * s.V, 3});
  Tensor P = zeros({N, 3}, dt), Nrm = zeros({N, 3}, dt), tex = zeros({N, 3}, dt);
  for (int k = 0; k < 3; ++k) {
    Tensor idx = select(fv, 1, k);
    Tensor b = unsqueeze(select(bary, 1, k), 1);
    P = add(P, mul(b, index_select(Pflat, 0, add(idx, frame_base))));
    Nrm = add(Nrm, mul(b, index_select(Nflat, 0, add(idx, frame_base))));
    tex = add(tex, mul(b, index_select(colors, 0, idx)));
  }
  const auto& k = s.shade;
  Tensor ln = normalize_last(sub(vec3(k.light, dt), P), 1e-6);
  Tensor nn = normalize_last(Nrm, 1e-6);
  Tensor vn = normalize_last(sub(vec3(k.cam, dt), P), 1e-6);
  Tensor cosA = sum(mul(nn, ln), {-1}, true);
  Tensor lit = gt(cosA, 0.0).to(dt);
  Tensor refl = add(neg(ln), mul(mul(cosA, 2.0), nn));
  Tensor alpha = mul(relu(sum(mul(vn, refl), {-1}, true)), lit);
  Tensor color = add(mul(add(vec3(k.amb, dt), mul(vec3(k.dif, dt), relu(cosA))), tex),
                     mul(vec3(k.spc, dt), pow(alpha, k.shininess)));
  // softmax_rgb_blend with one face per pixel.
  const double eps = 1e-10;
  Tensor zinv = div(rsub(k.zfar, reshape(frag.zbuf, {N, 1})), k.zfar - k.znear);
  Tensor zmax = clamp_min(zinv, eps);
  Tensor wn = mul(reshape(prob, {N, 1}), exp(div(sub(zinv, zmax), k.gamma)));
  Tensor delta = clamp_min(exp(div(rsub(eps, zmax), k.gamma)), eps);
  Tensor bg = vec3(k.bg, dt);
  Tensor rgb = div(add(mul(wn, color), mul(delta, bg)), add(wn, delta));
  out.rgb = where(reshape(covered, {T, H, W, 1}), reshape(rgb, {T, H, W, 3}), bg);
  return out;
}

}  // namespace pup::anim
