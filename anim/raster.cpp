#include "anim/raster.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <vector>

#include "anim/raster_pixel.h"
#include "anim/raster_setup.h"
#include "core/autograd.h"
#include "core/dispatch.h"

namespace pup::anim {

namespace {

using detail::RenderSetup;

struct Acc {
  std::vector<double> ndc, world, normal, color;
};

// Everything the backward needs, shared by the output nodes of one render.
struct Ctx {
  RenderSetup s;
  std::vector<int32_t> p2f;  // [T*H*W]
  // Scratch of render_backward, kept so that a reused Ctx keeps its capacity. The output nodes'
  // backwards run one after another (the engine is sequential), never at the same time.
  mutable std::vector<Acc> acc;
  mutable std::vector<double> gverts;
};

// The z-buffer pass of one frame: faces binned into tiles, tiles in parallel.
void rasterize_frame(const RenderSetup& s, int64_t t, int tile, int32_t* p2f) {
  const int64_t H = s.H, W = s.W, F = s.F;
  std::vector<px::Face> faces(static_cast<size_t>(F));
  std::vector<uint8_t> usable(static_cast<size_t>(F));
  const double* ndc = s.ndc.data() + t * s.V * 3;
#pragma omp parallel for schedule(static) if (F > 4096)
  for (int64_t f = 0; f < F; ++f) {
    const auto& tri = s.faces[size_t(f)];
    faces[size_t(f)] = px::make_face(ndc + 3 * tri[0], ndc + 3 * tri[1], ndc + 3 * tri[2]);
    usable[size_t(f)] = px::face_usable(faces[size_t(f)], s.opt);
  }
  const int64_t TW = (W + tile - 1) / tile, TH = (H + tile - 1) / tile;
  // Face lists per tile, in face order (the z-test keeps the first of equal depths).
  std::vector<std::vector<int32_t>> bins(static_cast<size_t>(TW * TH));
  std::vector<std::array<int64_t, 4>> range(static_cast<size_t>(F));  // col0, col1, row0, row1
  for (int64_t f = 0; f < F; ++f) {
    if (!usable[size_t(f)]) continue;
    const px::Face& fc = faces[size_t(f)];
    const double m = s.opt.blur_sqrt;
    // Pixel centres inside the (blurred) box; eval repeats the exact test.
    int64_t c0, c1, r0, r1;
    s.col_range(fc.xmin - m, fc.xmax + m, c0, c1);
    s.row_range(fc.ymin - m, fc.ymax + m, r0, r1);
    if (c0 > c1 || r0 > r1) continue;
    range[size_t(f)] = {c0, c1, r0, r1};
    for (int64_t ty = r0 / tile; ty <= r1 / tile; ++ty)
      for (int64_t tx = c0 / tile; tx <= c1 / tile; ++tx) bins[size_t(ty * TW + tx)].push_back(int32_t(f));
  }
  int32_t* out = p2f + t * H * W;
#pragma omp parallel for schedule(dynamic, 4) if (H * W * 4 + F > (1 << 15))
  for (int64_t b = 0; b < TW * TH; ++b) {
    const int64_t ty = b / TW, tx = b % TW;
    const int64_t x0 = tx * tile, y0 = ty * tile;
    const int64_t x1 = std::min<int64_t>(x0 + tile, W), y1 = std::min<int64_t>(y0 + tile, H);
    const int64_t tw = x1 - x0;
    std::vector<double> zbest(static_cast<size_t>(tile * tile), std::numeric_limits<double>::infinity());
    std::vector<int32_t> fbest(static_cast<size_t>(tile * tile), -1);
    px::Hit h;
    for (int32_t f : bins[size_t(b)]) {
      const auto& rg = range[size_t(f)];
      const px::Face& fc = faces[size_t(f)];
      for (int64_t y = std::max(y0, rg[2]); y <= std::min(y1 - 1, rg[3]); ++y) {
        const double py = s.ys[size_t(y)];
        for (int64_t x = std::max(x0, rg[0]); x <= std::min(x1 - 1, rg[1]); ++x) {
          if (!px::eval(s.xs[size_t(x)], py, fc, s.opt, h, false)) continue;
          const size_t i = size_t((y - y0) * tw + (x - x0));
          if (h.pz < zbest[i]) {
            zbest[i] = h.pz;
            fbest[i] = f;
          }
        }
      }
    }
    for (int64_t y = y0; y < y1; ++y)
      for (int64_t x = x0; x < x1; ++x) out[y * W + x] = fbest[size_t((y - y0) * tw + (x - x0))];
  }
}

// Upstream gradients read in their own dtype (no converted copies of whole images).
struct Upstream {
  const void* p = nullptr;
  bool f64 = false;
  Tensor keep;
  explicit Upstream(const Tensor& g) {
    if (!g.defined()) return;
    keep = g.contiguous();
    p = keep.raw_data();
    f64 = keep.dtype() == DType::F64;
  }
  explicit operator bool() const { return p != nullptr; }
  double operator[](int64_t i) const {
    return f64 ? static_cast<const double*>(p)[i] : double(static_cast<const float*>(p)[i]);
  }
};

// Gradients of one render for the cotangents given (undefined ones are zero).
std::vector<Tensor> render_backward(const Ctx& c, const Tensor& g_rgb, const Tensor& g_sil, const Tensor& g_z,
                                    const Tensor& g_bary, const Tensor& g_dist, bool want_colors) {
  const RenderSetup& s = c.s;
  const int64_t T = s.T, V = s.V, H = s.H, W = s.W;
  const Upstream prgb(g_rgb), psil(g_sil), pz(g_z), pbary(g_bary), pdist(g_dist);
  // Work items are (frame, band of rows); the band count depends on T only, so the summation
  // order, and with it every bit of the result, is the same for any number of threads. A single
  // frame is split in two (each band costs a vertex-sized accumulator), several are not split.
  const int64_t bands = T == 1 ? std::min<int64_t>(H, 2) : 1;
  const int64_t items = T * bands;
  const bool need_normals = bool(prgb);
  std::vector<Acc>& acc = c.acc;
  if (acc.size() < size_t(items)) acc.resize(size_t(items));
#pragma omp parallel for schedule(dynamic, 1) if (T * H * W > (1 << 14))
  for (int64_t it = 0; it < items; ++it) {
    const int64_t t = it / bands, band = it % bands;
    const int64_t r0 = H * band / bands, r1 = H * (band + 1) / bands;
    Acc& a = acc[size_t(it)];
    a.ndc.assign(size_t(V * 3), 0.0);
    a.world.assign(size_t(V * 3), 0.0);
    if (need_normals) a.normal.assign(size_t(V * 3), 0.0);
    if (need_normals && want_colors) a.color.assign(size_t(V * 3), 0.0);
    else a.color.clear();
    const double* ndc = s.ndc.data() + t * V * 3;
    const double* world = s.world.data() + t * V * 3;
    const double* normals = need_normals ? s.normals.data() + t * V * 3 : nullptr;
    px::Hit h;
    px::ShadeState st;
    for (int64_t y = r0; y < r1; ++y)
      for (int64_t x = 0; x < W; ++x) {
        const int64_t p = (t * H + y) * W + x;
        const int32_t f = c.p2f[size_t(p)];
        if (f < 0) continue;
        const auto& tri = s.faces[size_t(f)];
        const px::Face fc = px::make_face(ndc + 3 * tri[0], ndc + 3 * tri[1], ndc + 3 * tri[2]);
        px::eval(s.xs[size_t(x)], s.ys[size_t(y)], fc, s.opt, h);
        double g_pz = pz ? pz[p] : 0.0, g_sd = pdist ? pdist[p] : 0.0;
        double grgb[3] = {0, 0, 0};
        if (prgb)
          for (int i = 0; i < 3; ++i) grgb[i] = prgb[3 * p + i];
        double gc[3] = {0, 0, 0};
        if (pbary)
          for (int k = 0; k < 3; ++k) gc[k] = pbary[3 * p + k];
        const double gs = psil ? psil[p] : 0.0;
        if (gs != 0) {
          const double prob = px::sigmoid_neg(h.sdist, s.shade.sigma);
          g_sd += -gs * prob * (1 - prob) / s.shade.sigma;
        }
        double gP[3][3] = {}, gn[3][3] = {}, gcol[3][3] = {};
        if (grgb[0] != 0 || grgb[1] != 0 || grgb[2] != 0) {
          px::ShadeIn in;
          for (int k = 0; k < 3; ++k) {
            in.P[k] = world + 3 * tri[size_t(k)];
            in.n[k] = normals + 3 * tri[size_t(k)];
            in.col[k] = s.colors.data() + 3 * tri[size_t(k)];
          }
          in.c = h.c;
          in.sdist = h.sdist;
          in.pz = h.pz;
          px::shade(s.shade, in, st);
          double gsd2 = 0, gpz2 = 0;
          px::shade_backward(s.shade, in, st, grgb, gP, gn, want_colors ? gcol : nullptr, gc, gsd2, gpz2);
          g_sd += gsd2;
          g_pz += gpz2;
        }
        double gv[3][3] = {};
        px::eval_backward(s.xs[size_t(x)], s.ys[size_t(y)], fc, s.opt, h, g_pz, gc, g_sd, gv);
        for (int k = 0; k < 3; ++k) {
          const size_t v = size_t(3 * tri[size_t(k)]);
          for (int i = 0; i < 3; ++i) {
            a.ndc[v + i] += gv[k][i];
            a.world[v + i] += gP[k][i];
            if (need_normals) a.normal[v + i] += gn[k][i];
            if (!a.color.empty()) a.color[v + i] += gcol[k][i];
          }
        }
      }
  }
  std::vector<double>& gverts = c.gverts;
  gverts.assign(size_t(T * V * 3), 0.0);
#pragma omp parallel for schedule(static) if (T > 1 && T * V > (1 << 13))
  for (int64_t t = 0; t < T; ++t) {
    std::vector<double> gndc(size_t(V * 3), 0.0), gnorm(need_normals ? size_t(V * 3) : 0, 0.0);
    double* gw = gverts.data() + t * V * 3;
    for (int64_t b = 0; b < bands; ++b) {
      const Acc& a = acc[size_t(t * bands + b)];
      for (int64_t i = 0; i < V * 3; ++i) gndc[size_t(i)] += a.ndc[size_t(i)];
      for (int64_t i = 0; i < V * 3; ++i) gw[i] += a.world[size_t(i)];
      if (need_normals)
        for (int64_t i = 0; i < V * 3; ++i) gnorm[size_t(i)] += a.normal[size_t(i)];
    }
    if (need_normals) detail::vertex_normals_backward(s, t, gnorm.data(), gw);
    detail::ndc_backward(s, t, gndc.data(), gw);
  }
  std::vector<Tensor> grads;
  grads.push_back(from_vector<double>(gverts, {T, V, 3}, s.dtype));
  if (want_colors) {
    std::vector<double> gcol(size_t(V * 3), 0.0);
    for (int64_t it = 0; it < items; ++it)
      for (int64_t i = 0; i < V * 3; ++i) gcol[size_t(i)] += acc[size_t(it)].color[size_t(i)];
    grads.push_back(from_vector<double>(gcol, {V, 3}, s.dtype));
  }
  return grads;
}

}  // namespace

struct RenderWorkspace {
  std::shared_ptr<Ctx> ctx;  // reused while no graph of an earlier render still holds it
  detail::OutputSlots slots;
};

std::shared_ptr<RenderWorkspace> make_render_workspace() { return std::make_shared<RenderWorkspace>(); }

Render render(const Tensor& verts, const Tensor& faces, const Tensor& colors, const Camera& cam,
              const RenderOptions& opt) {
  const char* where = "anim.render";
  RenderWorkspace* ws = opt.workspace.get();
  std::shared_ptr<Ctx> ctx;
  if (ws && ws->ctx && ws->ctx.use_count() == 1) ctx = ws->ctx;
  else ctx = std::make_shared<Ctx>();
  if (ws) ws->ctx = ctx;
  RenderSetup& s = ctx->s;
  detail::make_setup_into(s, verts, faces, colors, cam, opt, where);
  const int64_t T = s.T, H = s.H, W = s.W;
  PUP_CHECK(opt.raster.tile_size > 0, where, "tile_size: got ", opt.raster.tile_size, ", expected > 0");
  ctx->p2f.assign(size_t(T * H * W), -1);
  for (int64_t t = 0; t < T; ++t) rasterize_frame(s, t, opt.raster.tile_size, ctx->p2f.data());

  Render out = detail::fragments_and_shading(s, ctx->p2f, opt, ws ? &ws->slots : nullptr);
  const bool grad_rgb = opt.rgb && needs_grad({verts, colors});
  const bool grad_geo = needs_grad({verts});
  std::shared_ptr<const Ctx> cc = ctx;
  auto hook = [&](Tensor& t, const char* name, int which, bool with_colors) {
    std::vector<Tensor> inputs{verts};
    if (with_colors) inputs.push_back(colors);
    attach(t, name, inputs, [cc, which, with_colors](const Tensor& g) {
      Tensor none;
      return render_backward(*cc, which == 0 ? g : none, which == 1 ? g : none, which == 2 ? g : none,
                             which == 3 ? g : none, which == 4 ? g : none, with_colors);
    });
  };
  if (grad_rgb) hook(out.rgb, "anim.render.rgb", 0, colors.defined() && colors.requires_grad());
  if (grad_geo) {
    if (out.silhouette.defined()) hook(out.silhouette, "anim.render.silhouette", 1, false);
    if (out.zbuf.defined()) hook(out.zbuf, "anim.render.zbuf", 2, false);
    if (out.bary.defined()) hook(out.bary, "anim.render.bary", 3, false);
    if (out.dists.defined()) hook(out.dists, "anim.render.dists", 4, false);
  }
  return out;
}

}  // namespace pup::anim
