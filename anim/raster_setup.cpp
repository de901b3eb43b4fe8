#include "anim/raster_setup.h"

#include <algorithm>
#include <cmath>

#include "core/dispatch.h"

namespace pup::anim::detail {

namespace {

// PyTorch3D's PixToNonSquareNdc: centre of pixel i along an axis of S1 pixels (S2 the other).
double pix_to_ndc(int64_t i, int64_t S1, int64_t S2) {
  const double range = S1 > S2 ? 2.0 * double(S1) / double(S2) : 2.0;
  return -range / 2 + (range * double(i) + range / 2) / double(S1);
}

// Pixel indices i (counted from the far end, as pix_to_ndc's) with centre in [lo, hi].
void index_range(double lo, double hi, double range, int64_t S, int64_t& i0, int64_t& i1) {
  auto idx = [&](double v) { return ((v + range / 2) * double(S) - range / 2) / range; };
  const double a = std::ceil(idx(lo) - 1e-7), b = std::floor(idx(hi) + 1e-7);
  // NaN or far outside the image collapse to an empty or clamped range.
  i0 = a > -1 ? (a < double(S) ? int64_t(a) : S) : 0;
  i1 = b < double(S) ? (b > -1 ? int64_t(b) : -1) : S - 1;
  if (!(a == a) || !(b == b)) i0 = 1, i1 = 0;
}

}  // namespace

void RenderSetup::col_range(double lo, double hi, int64_t& c0, int64_t& c1) const {
  int64_t i0, i1;  // counted from the right: +X is left
  index_range(lo, hi, range_x, W, i0, i1);
  c0 = W - 1 - i1;
  c1 = W - 1 - i0;
}

void RenderSetup::row_range(double lo, double hi, int64_t& r0, int64_t& r1) const {
  int64_t i0, i1;  // counted from the bottom
  index_range(lo, hi, range_y, H, i0, i1);
  r0 = H - 1 - i1;
  r1 = H - 1 - i0;
}

RenderSetup make_setup(const Tensor& verts, const Tensor& faces, const Tensor& colors, const Camera& cam,
                       const RenderOptions& opt, const char* where) {
  RenderSetup s;
  make_setup_into(s, verts, faces, colors, cam, opt, where);
  return s;
}

void make_setup_into(RenderSetup& s, const Tensor& verts, const Tensor& faces, const Tensor& colors,
                     const Camera& cam, const RenderOptions& opt, const char* where) {
  PUP_CHECK(verts.defined() && is_compute_float(verts.dtype()), where, "verts: expected f32 or f64");
  PUP_CHECK((verts.dim() == 3 || verts.dim() == 2) && verts.size(-1) == 3, where, "verts shape: got ",
            shape_str(verts.shape()), ", expected [T, V, 3] or [V, 3]");
  s.dtype = verts.dtype();
  s.T = verts.dim() == 3 ? verts.size(0) : 1;
  s.V = verts.size(-2);
  PUP_CHECK(faces.defined() && (faces.dtype() == DType::I64 || faces.dtype() == DType::I32) &&
                faces.dim() == 2 && faces.size(1) == 3,
            where, "faces: got ", faces.defined() ? faces.str() : "undefined", ", expected i64/i32 [F, 3]");
  s.F = faces.size(0);
  {
    const Tensor fc = faces.to(DType::I64).contiguous();
    const int64_t* fi = fc.data<int64_t>();
    s.faces.resize(size_t(s.F));
    for (int64_t f = 0; f < s.F; ++f)
      for (int k = 0; k < 3; ++k) {
        int64_t v = fi[3 * f + k];
        PUP_CHECK(v >= 0 && v < s.V, where, "face ", f, " vertex index: got ", v, ", expected in [0, ", s.V, ")");
        s.faces[size_t(f)][size_t(k)] = int32_t(v);
      }
  }
  PUP_CHECK(cam.width > 0 && cam.height > 0, where, "image size: got ", cam.width, " x ", cam.height);
  s.H = cam.height;
  s.W = cam.width;
  if (opt.rgb) {
    PUP_CHECK(colors.defined(), where, "colors: undefined, expected [V, 3] vertex colours for the RGB image");
    PUP_CHECK(colors.dtype() == s.dtype && colors.dim() == 2 && colors.size(0) == s.V && colors.size(1) == 3,
              where, "colors: got ", colors.str(), ", expected ", dtype_name(s.dtype), "[", s.V, ", 3]");
    s.colors = colors.to_vector<double>();
  }
  {
    // Copied in place: the vector keeps its capacity from a previous render.
    const Tensor vc = verts.detach().contiguous();
    s.world.resize(size_t(vc.numel()));
    dispatch_float(vc.dtype(), where, [&](auto tag) {
      const auto* p = vc.data<decltype(tag)>();
      for (size_t i = 0; i < s.world.size(); ++i) s.world[i] = double(p[i]);
      return 0;
    });
  }
  for (int i = 0; i < 9; ++i) s.R[i] = cam.R[size_t(i)];
  for (int i = 0; i < 3; ++i) s.Tc[i] = cam.T[size_t(i)];
  s.sy = cam.focal();
  s.sx = s.sy / cam.aspect;
  s.ndc.resize(s.world.size());
  const int64_t n = s.T * s.V;
#pragma omp parallel for schedule(static) if (n > 8192)
  for (int64_t i = 0; i < n; ++i) {
    double X[3];
    vm::mat3_vec(s.R, s.world.data() + 3 * i, X);
    for (int k = 0; k < 3; ++k) X[k] += s.Tc[k];
    s.ndc[size_t(3 * i)] = s.sx * X[0] / X[2];
    s.ndc[size_t(3 * i + 1)] = s.sy * X[1] / X[2];
    s.ndc[size_t(3 * i + 2)] = X[2];
  }
  s.range_x = s.W > s.H ? 2.0 * double(s.W) / double(s.H) : 2.0;
  s.range_y = s.H > s.W ? 2.0 * double(s.H) / double(s.W) : 2.0;
  s.xs.resize(size_t(s.W));
  s.ys.resize(size_t(s.H));
  for (int64_t x = 0; x < s.W; ++x) s.xs[size_t(x)] = pix_to_ndc(s.W - 1 - x, s.W, s.H);
  for (int64_t y = 0; y < s.H; ++y) s.ys[size_t(y)] = pix_to_ndc(s.H - 1 - y, s.H, s.W);

  const RasterSettings& r = opt.raster;
  PUP_CHECK(r.blur_radius >= 0, where, "blur_radius: got ", r.blur_radius, ", expected >= 0");
  s.opt.blur = r.blur_radius;
  s.opt.blur_sqrt = std::sqrt(r.blur_radius);
  s.opt.perspective = r.perspective_correct;
  s.opt.clip = r.clip_barycentric < 0 ? r.blur_radius > 0 : r.clip_barycentric != 0;
  s.opt.cull = r.cull_backfaces;
  s.opt.z_clip = r.perspective_correct ? cam.znear / 2 : 0.0;

  const Shading& sh = opt.shading;
  px::ShadeConst& k = s.shade;
  auto c = cam.center();
  for (int i = 0; i < 3; ++i) {
    k.light[i] = sh.light_location[size_t(i)];
    k.cam[i] = c[size_t(i)];
    k.amb[i] = sh.ambient[size_t(i)] * sh.material_ambient[size_t(i)];
    k.dif[i] = sh.diffuse[size_t(i)] * sh.material_diffuse[size_t(i)];
    k.spc[i] = sh.specular[size_t(i)] * sh.material_specular[size_t(i)];
    k.bg[i] = sh.background[size_t(i)];
  }
  PUP_CHECK(sh.sigma > 0 && sh.gamma > 0, where, "sigma, gamma: got ", sh.sigma, ", ", sh.gamma, ", expected > 0");
  k.shininess = sh.shininess;
  k.sigma = sh.sigma;
  k.gamma = sh.gamma;
  k.znear = cam.znear;
  k.zfar = cam.zfar;

  if (opt.rgb) {
    s.nsum.assign(s.world.size(), 0.0);
    s.normals.assign(s.world.size(), 0.0);
#pragma omp parallel for schedule(static) if (s.T > 1 && s.T * s.F > (1 << 13))
    for (int64_t t = 0; t < s.T; ++t) {
      const double* P = s.world.data() + t * s.V * 3;
      double* m = s.nsum.data() + t * s.V * 3;
      for (const auto& tri : s.faces) {
        const double *p0 = P + 3 * tri[0], *p1 = P + 3 * tri[1], *p2 = P + 3 * tri[2];
        double u[3], w[3], fn[3];
        for (int i = 0; i < 3; ++i) u[i] = p2[i] - p1[i], w[i] = p0[i] - p1[i];
        vm::cross(u, w, fn);
        for (int k2 = 0; k2 < 3; ++k2)
          for (int i = 0; i < 3; ++i) m[3 * tri[size_t(k2)] + i] += fn[i];
      }
      double* nn = s.normals.data() + t * s.V * 3;
      for (int64_t v = 0; v < s.V; ++v) {
        double len;
        px::normalize_eps(m + 3 * v, nn + 3 * v, len);
      }
    }
  }
}

Tensor reuse_or_empty(Tensor* slot, const Shape& shape, DType dtype) {
  if (!slot) return empty(shape, dtype);
  if (!slot->defined() || slot->shape() != shape || slot->dtype() != dtype || slot->storage().use_count() > 1)
    *slot = empty(shape, dtype);
  return make_view(*slot, shape, slot->strides(), 0);
}

namespace {

template <class T>
void fragments_typed(const RenderSetup& s, const std::vector<int32_t>& p2f, const RenderOptions& opt, Render& out) {
  const int64_t T_ = s.T, H = s.H, W = s.W, N = T_ * H * W;
  int64_t* faces_out = opt.pix_to_face ? out.pix_to_face.data<int64_t>() : nullptr;
  T* zbuf = opt.depth ? out.zbuf.data<T>() : nullptr;
  T* bary = opt.bary ? out.bary.data<T>() : nullptr;
  T* dists = opt.dists ? out.dists.data<T>() : nullptr;
  T* sil = opt.silhouette ? out.silhouette.data<T>() : nullptr;
  T* rgb = opt.rgb ? out.rgb.data<T>() : nullptr;
#pragma omp parallel for schedule(static) if (N > (1 << 14))
  for (int64_t row = 0; row < T_ * H; ++row) {
    const int64_t t = row / H, y = row % H;
    const double* ndc = s.ndc.data() + t * s.V * 3;
    px::Hit h;
    px::ShadeState st;
    for (int64_t x = 0; x < W; ++x) {
      const int64_t p = row * W + x;
      const int32_t f = p2f[size_t(p)];
      if (faces_out) faces_out[p] = f;
      if (f < 0) {
        if (zbuf) zbuf[p] = T(-1);
        if (bary) bary[3 * p] = bary[3 * p + 1] = bary[3 * p + 2] = T(-1);
        if (dists) dists[p] = T(-1);
        if (sil) sil[p] = T(0);
        if (rgb)
          for (int i = 0; i < 3; ++i) rgb[3 * p + i] = T(s.shade.bg[i]);
        continue;
      }
      const auto& tri = s.faces[size_t(f)];
      const px::Face fc = px::make_face(ndc + 3 * tri[0], ndc + 3 * tri[1], ndc + 3 * tri[2]);
      px::eval(s.xs[size_t(x)], s.ys[size_t(y)], fc, s.opt, h);
      if (zbuf) zbuf[p] = T(h.pz);
      if (bary)
        for (int k = 0; k < 3; ++k) bary[3 * p + k] = T(h.c[k]);
      if (dists) dists[p] = T(h.sdist);
      if (sil) sil[p] = T(px::sigmoid_neg(h.sdist, s.shade.sigma));
      if (rgb) {
        px::ShadeIn in;
        const double* world = s.world.data() + t * s.V * 3;
        const double* normals = s.normals.data() + t * s.V * 3;
        for (int k = 0; k < 3; ++k) {
          in.P[k] = world + 3 * tri[size_t(k)];
          in.n[k] = normals + 3 * tri[size_t(k)];
          in.col[k] = s.colors.data() + 3 * tri[size_t(k)];
        }
        in.c = h.c;
        in.sdist = h.sdist;
        in.pz = h.pz;
        px::shade(s.shade, in, st);
        for (int i = 0; i < 3; ++i) rgb[3 * p + i] = T(st.rgb[i]);
      }
    }
  }
}

}  // namespace

Render fragments_and_shading(const RenderSetup& s, const std::vector<int32_t>& p2f, const RenderOptions& opt,
                             OutputSlots* slots) {
  const int64_t T = s.T, H = s.H, W = s.W;
  Render out;
  auto slot = [&](Tensor OutputSlots::*m) { return slots ? &(slots->*m) : nullptr; };
  if (opt.pix_to_face) out.pix_to_face = reuse_or_empty(slot(&OutputSlots::pix_to_face), {T, H, W}, DType::I64);
  if (opt.depth) out.zbuf = reuse_or_empty(slot(&OutputSlots::zbuf), {T, H, W}, s.dtype);
  if (opt.bary) out.bary = reuse_or_empty(slot(&OutputSlots::bary), {T, H, W, 3}, s.dtype);
  if (opt.dists) out.dists = reuse_or_empty(slot(&OutputSlots::dists), {T, H, W}, s.dtype);
  if (opt.silhouette) out.silhouette = reuse_or_empty(slot(&OutputSlots::silhouette), {T, H, W}, s.dtype);
  if (opt.rgb) out.rgb = reuse_or_empty(slot(&OutputSlots::rgb), {T, H, W, 3}, s.dtype);
  dispatch_float(s.dtype, "anim.render", [&](auto tag) {
    fragments_typed<decltype(tag)>(s, p2f, opt, out);
    return 0;
  });
  return out;
}

void vertex_normals_backward(const RenderSetup& s, int64_t t, const double* gnormal, double* gworld) {
  const double* m = s.nsum.data() + t * s.V * 3;
  const double* n = s.normals.data() + t * s.V * 3;
  const double* P = s.world.data() + t * s.V * 3;
  std::vector<double> gm(size_t(s.V * 3));
  for (int64_t v = 0; v < s.V; ++v) {
    const double len = std::sqrt(vm::dot3(m + 3 * v, m + 3 * v));
    px::normalize_eps_backward(n + 3 * v, len, gnormal + 3 * v, gm.data() + 3 * v);
  }
  for (const auto& tri : s.faces) {
    double gfn[3], u[3], w[3], gu[3], gw[3];
    for (int i = 0; i < 3; ++i) {
      gfn[i] = gm[size_t(3 * tri[0] + i)] + gm[size_t(3 * tri[1] + i)] + gm[size_t(3 * tri[2] + i)];
      u[i] = P[3 * tri[2] + i] - P[3 * tri[1] + i];
      w[i] = P[3 * tri[0] + i] - P[3 * tri[1] + i];
    }
    // fn = u x w: g_u = w x g, g_w = g x u.
    vm::cross(w, gfn, gu);
    vm::cross(gfn, u, gw);
    for (int i = 0; i < 3; ++i) {
      gworld[3 * tri[2] + i] += gu[i];
      gworld[3 * tri[0] + i] += gw[i];
      gworld[3 * tri[1] + i] -= gu[i] + gw[i];
    }
  }
}

void ndc_backward(const RenderSetup& s, int64_t t, const double* gndc, double* gworld) {
  const double* ndc = s.ndc.data() + t * s.V * 3;
  for (int64_t v = 0; v < s.V; ++v) {
    const double* g = gndc + 3 * v;
    if (g[0] == 0 && g[1] == 0 && g[2] == 0) continue;
    const double Z = ndc[3 * v + 2], xn = ndc[3 * v], yn = ndc[3 * v + 1];
    const double dX[3] = {g[0] * s.sx / Z, g[1] * s.sy / Z, g[2] - (g[0] * xn + g[1] * yn) / Z};
    double gp[3];
    vm::mat3_tvec(s.R, dX, gp);
    for (int i = 0; i < 3; ++i) gworld[3 * v + i] += gp[i];
  }
}

}  // namespace pup::anim::detail
