#include "anim/track.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/error.h"

namespace pup::anim {

namespace {

constexpr const char* kWhere = "track_points";

// One pyramid level: the image and its Scharr derivatives, row-major, index (x, y) sampling the
// pixel whose centre is at corner coordinates (x + 0.5, y + 0.5).
struct Level {
  int w = 0, h = 0;
  std::vector<float> img, gx, gy;
  std::vector<float> mask;  // optional foreground weight in [0, 1] (template pixels only)
};
using Pyramid = std::vector<Level>;

inline int clampi(int v, int lo, int hi) { return v < lo ? lo : v > hi ? hi : v; }

// Bilinear with the border replicated: windows that reach past the edge still get a value, and the
// final in-image test decides whether the point itself left.
inline float sample(const std::vector<float>& a, int w, int h, float x, float y) {
  const float fx0 = std::floor(x), fy0 = std::floor(y);
  const float ax = x - fx0, ay = y - fy0;
  const int x0 = int(fx0), y0 = int(fy0);
  const int xa = clampi(x0, 0, w - 1), xb = clampi(x0 + 1, 0, w - 1);
  const int ya = clampi(y0, 0, h - 1), yb = clampi(y0 + 1, 0, h - 1);
  const float* ra = &a[size_t(ya) * size_t(w)];
  const float* rb = &a[size_t(yb) * size_t(w)];
  return (1 - ay) * ((1 - ax) * ra[xa] + ax * ra[xb]) + ay * ((1 - ax) * rb[xa] + ax * rb[xb]);
}

void scharr(Level& L) {
  const int w = L.w, h = L.h;
  L.gx.assign(size_t(w) * size_t(h), 0.f);
  L.gy.assign(size_t(w) * size_t(h), 0.f);
#pragma omp parallel for schedule(static) if (w * h > 65536)
  for (int y = 0; y < h; ++y) {
    const float* r0 = &L.img[size_t(clampi(y - 1, 0, h - 1)) * size_t(w)];
    const float* r1 = &L.img[size_t(y) * size_t(w)];
    const float* r2 = &L.img[size_t(clampi(y + 1, 0, h - 1)) * size_t(w)];
    for (int x = 0; x < w; ++x) {
      const int xl = clampi(x - 1, 0, w - 1), xr = clampi(x + 1, 0, w - 1);
      // Scharr weights 3-10-3, divided by 32 so the result is intensity per pixel.
      L.gx[size_t(y) * size_t(w) + size_t(x)] =
          (3.f * (r0[xr] - r0[xl]) + 10.f * (r1[xr] - r1[xl]) + 3.f * (r2[xr] - r2[xl])) / 32.f;
      L.gy[size_t(y) * size_t(w) + size_t(x)] =
          (3.f * (r2[xl] - r0[xl]) + 10.f * (r2[x] - r0[x]) + 3.f * (r2[xr] - r0[xr])) / 32.f;
    }
  }
}

// Halving with the binomial [1 3 3 1]/8 centred between source pixels 2i and 2i+1, so a coarse
// pixel's centre is exactly the centre of the 2x2 block under it and corner coordinates scale by
// plain halving (u_l = u / 2^l) at every level.
std::vector<float> halve(const std::vector<float>& src, int sw, int sh, int dw, int dh) {
  std::vector<float> tmp(size_t(dw) * size_t(sh));
  for (int y = 0; y < sh; ++y) {
    const float* r = &src[size_t(y) * size_t(sw)];
    for (int x = 0; x < dw; ++x) {
      const int c = 2 * x;
      tmp[size_t(y) * size_t(dw) + size_t(x)] =
          (r[clampi(c - 1, 0, sw - 1)] + 3.f * r[clampi(c, 0, sw - 1)] + 3.f * r[clampi(c + 1, 0, sw - 1)] +
           r[clampi(c + 2, 0, sw - 1)]) / 8.f;
    }
  }
  std::vector<float> out(size_t(dw) * size_t(dh));
  for (int y = 0; y < dh; ++y) {
    const int c = 2 * y;
    const float* a = &tmp[size_t(clampi(c - 1, 0, sh - 1)) * size_t(dw)];
    const float* b = &tmp[size_t(clampi(c, 0, sh - 1)) * size_t(dw)];
    const float* e = &tmp[size_t(clampi(c + 1, 0, sh - 1)) * size_t(dw)];
    const float* f = &tmp[size_t(clampi(c + 2, 0, sh - 1)) * size_t(dw)];
    for (int x = 0; x < dw; ++x) out[size_t(y) * size_t(dw) + size_t(x)] = (a[x] + 3.f * b[x] + 3.f * e[x] + f[x]) / 8.f;
  }
  return out;
}

Level downsample(const Level& s) {
  Level d;
  d.w = std::max(1, (s.w + 1) / 2);
  d.h = std::max(1, (s.h + 1) / 2);
  d.img = halve(s.img, s.w, s.h, d.w, d.h);
  if (!s.mask.empty()) d.mask = halve(s.mask, s.w, s.h, d.w, d.h);
  return d;
}

Pyramid build_pyramid(const float* img, const float* mask, int w, int h, int levels, int window) {
  Pyramid p(1);
  p[0].w = w;
  p[0].h = h;
  p[0].img.assign(img, img + size_t(w) * size_t(h));
  if (mask) p[0].mask.assign(mask, mask + size_t(w) * size_t(h));
  // No level smaller than the window: there the window is mostly replicated border and the
  // coarse estimate it hands down is noise (OpenCV stops its pyramids at the same point).
  while (int(p.size()) < levels && (p.back().w + 1) / 2 > window && (p.back().h + 1) / 2 > window)
    p.push_back(downsample(p.back()));
  for (auto& L : p) scharr(L);
  return p;
}

struct Result {
  float u = 0, v = 0;
  bool ok = false;
  float residual = 0;  // mean |I - J| over the window at the final position (level 0)
};

// Bouguet's pyramidal LK for one point, from pyramid A (template) into pyramid B.
Result track_one(const Pyramid& A, const Pyramid& B, float u, float v, const TrackOptions& o) {
  const int half = o.window / 2;
  const int npx = (2 * half + 1) * (2 * half + 1);
  std::vector<float> I(static_cast<size_t>(npx)), Ix(static_cast<size_t>(npx)), Iy(static_cast<size_t>(npx));
  std::vector<float> Wt(static_cast<size_t>(npx), 1.f);
  double wsum0 = npx;
  double gx = 0, gy = 0;  // guess carried down the levels, in current-level pixels
  Result r;
  const int top = int(std::min(A.size(), B.size())) - 1;
  bool flat0 = false;
  for (int l = top; l >= 0; --l) {
    const Level& a = A[size_t(l)];
    const Level& b = B[size_t(l)];
    const double sc = std::ldexp(1.0, -l);
    const float px = float(u * sc - 0.5), py = float(v * sc - 0.5);
    double g11 = 0, g12 = 0, g22 = 0;
    int k = 0;
    for (int dy = -half; dy <= half; ++dy)
      for (int dx = -half; dx <= half; ++dx, ++k) {
        const float x = px + float(dx), y = py + float(dy);
        I[size_t(k)] = sample(a.img, a.w, a.h, x, y);
        // Background pixels in the window (a static white backdrop next to a moving limb) would
        // pull the estimate towards zero motion: with a mask they are weighted out.
        const float wk = a.mask.empty() ? 1.f : sample(a.mask, a.w, a.h, x, y);
        const float gxk = sample(a.gx, a.w, a.h, x, y), gyk = sample(a.gy, a.w, a.h, x, y);
        Wt[size_t(k)] = wk;
        Ix[size_t(k)] = wk * gxk;  // weighted, so the update loop needs no extra multiply
        Iy[size_t(k)] = wk * gyk;
        g11 += double(Ix[size_t(k)]) * gxk;
        g12 += double(Ix[size_t(k)]) * gyk;
        g22 += double(Iy[size_t(k)]) * gyk;
      }
    if (l == 0) {
      wsum0 = 0;
      for (float wk : Wt) wsum0 += wk;
    }
    const double det = g11 * g22 - g12 * g12;
    const double min_eig = (g11 + g22) / 2 - std::sqrt((g11 - g22) * (g11 - g22) / 4 + g12 * g12);
    double nx = 0, ny = 0;
    // A flat window at a coarse level only means that level gives no information: keep the guess.
    if (min_eig / npx < o.min_eigen || det <= 1e-30) {
      if (l == 0) flat0 = true;
    } else {
      for (int it = 0; it < o.max_iters; ++it) {
        const float qx = float(px + gx + nx), qy = float(py + gy + ny);
        // Far outside the level: the window is all replicated border, stop iterating.
        if (qx < -half || qy < -half || qx > b.w + half || qy > b.h + half) break;
        double b1 = 0, b2 = 0;
        k = 0;
        for (int dy = -half; dy <= half; ++dy)
          for (int dx = -half; dx <= half; ++dx, ++k) {
            const double diff = double(I[size_t(k)]) - sample(b.img, b.w, b.h, qx + float(dx), qy + float(dy));
            b1 += diff * Ix[size_t(k)];
            b2 += diff * Iy[size_t(k)];
          }
        const double ex = (g22 * b1 - g12 * b2) / det, ey = (g11 * b2 - g12 * b1) / det;
        nx += ex;
        ny += ey;
        if (ex * ex + ey * ey < o.epsilon * o.epsilon) break;
      }
    }
    if (l > 0) {
      gx = 2 * (gx + nx);
      gy = 2 * (gy + ny);
    } else {
      gx += nx;
      gy += ny;
    }
  }
  r.u = float(u + gx);
  r.v = float(v + gy);
  const Level& b0 = B[0];
  r.ok = !flat0 && std::isfinite(r.u) && std::isfinite(r.v) && r.u >= 0 && r.v >= 0 && r.u < float(b0.w) &&
         r.v < float(b0.h);
  if (r.ok) {
    double res = 0;
    int k = 0;
    for (int dy = -half; dy <= half; ++dy)
      for (int dx = -half; dx <= half; ++dx, ++k)
        res += Wt[size_t(k)] * std::fabs(double(I[size_t(k)]) -
                                         sample(b0.img, b0.w, b0.h, r.u - 0.5f + float(dx), r.v - 0.5f + float(dy)));
    r.residual = float(res / std::max(wsum0, 1e-9));
  }
  return r;
}

}  // namespace

Tensor to_gray(const Tensor& rgb) {
  PUP_CHECK(rgb.defined() && rgb.dim() == 4 && rgb.size(3) == 3, "to_gray", "rgb shape: got ",
            rgb.defined() ? shape_str(rgb.shape()) : "undefined", ", expected [T, H, W, 3]");
  PUP_CHECK(is_floating(rgb.dtype()), "to_gray", "rgb dtype: got ", dtype_name(rgb.dtype()), ", expected a float type");
  Tensor c = rgb.detach().to(DType::F32).contiguous();
  const int64_t n = c.size(0) * c.size(1) * c.size(2);
  Tensor out = empty({c.size(0), c.size(1), c.size(2)}, DType::F32);
  const float* s = c.data<float>();
  float* d = out.data<float>();
#pragma omp parallel for schedule(static) if (n > 65536)
  for (int64_t i = 0; i < n; ++i) d[i] = 0.299f * s[3 * i] + 0.587f * s[3 * i + 1] + 0.114f * s[3 * i + 2];
  return out;
}

Tracks track_points(const Tensor& gray, const Tensor& points0, const TrackOptions& opts) {
  return track_points(gray, points0, opts, Tensor());
}

Tracks track_points(const Tensor& gray, const Tensor& points0, const TrackOptions& opts, const Tensor& masks) {
  PUP_CHECK(gray.defined() && gray.dim() == 3, kWhere, "gray shape: got ",
            gray.defined() ? shape_str(gray.shape()) : "undefined", ", expected [T, H, W]");
  PUP_CHECK(is_floating(gray.dtype()), kWhere, "gray dtype: got ", dtype_name(gray.dtype()), ", expected a float type");
  PUP_CHECK(points0.defined() && points0.dim() == 2 && points0.size(1) == 2, kWhere, "points0 shape: got ",
            points0.defined() ? shape_str(points0.shape()) : "undefined", ", expected [N, 2]");
  PUP_CHECK(opts.window >= 3 && opts.window % 2 == 1 && opts.window <= 101, kWhere, "window: got ", opts.window,
            ", expected an odd size in 3..101");
  PUP_CHECK(opts.levels >= 1 && opts.levels <= 10, kWhere, "levels: got ", opts.levels, ", expected 1..10");
  PUP_CHECK(opts.max_iters >= 1, kWhere, "max_iters: got ", opts.max_iters, ", expected >= 1");
  const int64_t T = gray.size(0), N = points0.size(0);
  const int H = int(gray.size(1)), W = int(gray.size(2));
  PUP_CHECK(T >= 1 && H >= 1 && W >= 1, kWhere, "gray shape ", shape_str(gray.shape()), " has an empty axis");
  Tensor g = gray.detach().to(DType::F32).contiguous();
  Tensor mk;
  if (masks.defined()) {
    PUP_CHECK(masks.shape() == gray.shape(), kWhere, "masks shape: got ", shape_str(masks.shape()), ", expected ",
              shape_str(gray.shape()), " like gray");
    mk = masks.detach().to(DType::F32).contiguous();
  }
  auto mask_of = [&](int64_t t) { return mk.defined() ? mk.data<float>() + size_t(t) * size_t(gray.size(1) * gray.size(2)) : nullptr; };
  std::vector<float> p0 = points0.detach().to_vector<float>();

  Tracks tr;
  tr.points = empty({T, N, 2}, DType::F32);
  tr.valid = zeros({T, N}, DType::F32);
  float* P = tr.points.data<float>();
  float* V = tr.valid.data<float>();
  for (int64_t i = 0; i < N; ++i) {
    const float u = p0[size_t(2 * i)], v = p0[size_t(2 * i + 1)];
    P[2 * i] = u;
    P[2 * i + 1] = v;
    V[i] = std::isfinite(u) && std::isfinite(v) && u >= 0 && v >= 0 && u < W && v < H ? 1.f : 0.f;
  }
  const size_t plane = size_t(H) * size_t(W);
  Pyramid prev = build_pyramid(g.data<float>(), mask_of(0), W, H, opts.levels, opts.window);
  for (int64_t t = 1; t < T; ++t) {
    Pyramid next = build_pyramid(g.data<float>() + size_t(t) * plane, mask_of(t), W, H, opts.levels, opts.window);
    const float* pp = P + size_t(t - 1) * size_t(N) * 2;
    const float* pv = V + size_t(t - 1) * size_t(N);
    float* np = P + size_t(t) * size_t(N) * 2;
    float* nv = V + size_t(t) * size_t(N);
    // Each point reads only shared pyramids and writes its own slots: any thread count gives the
    // same bits.
#pragma omp parallel for schedule(static)
    for (int64_t i = 0; i < N; ++i) {
      np[2 * i] = pp[2 * i];
      np[2 * i + 1] = pp[2 * i + 1];
      nv[i] = 0.f;
      if (pv[i] == 0.f) continue;
      Result f = track_one(prev, next, pp[2 * i], pp[2 * i + 1], opts);
      if (!f.ok || f.residual > opts.max_residual) continue;
      Result b = track_one(next, prev, f.u, f.v, opts);
      if (!b.ok) continue;
      const double e = std::hypot(double(b.u) - pp[2 * i], double(b.v) - pp[2 * i + 1]);
      if (e > opts.fb_threshold) continue;
      np[2 * i] = f.u;
      np[2 * i + 1] = f.v;
      nv[i] = 1.f;
    }
    prev = std::move(next);
  }
  return tr;
}

}  // namespace pup::anim
