#include "anim/losses.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <vector>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/ops/elementwise.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"

namespace pup::anim {
namespace {

// Fixed-size chunks, partial sums added in chunk order: the same bits for any thread count.
constexpr int64_t kChunk = 1 << 15;

template <class F>
double chunked_sum(int64_t n, F f) {
  const int64_t nc = (n + kChunk - 1) / kChunk;
  std::vector<double> part(size_t(std::max<int64_t>(nc, 1)), 0.0);
#pragma omp parallel for schedule(static) if (nc > 1)
  for (int64_t c = 0; c < nc; ++c) part[size_t(c)] = f(c * kChunk, std::min(n, (c + 1) * kChunk));
  double s = 0;
  for (double p : part) s += p;
  return s;
}

template <class F>
void chunked_for(int64_t n, F f) {
  const int64_t nc = (n + kChunk - 1) / kChunk;
#pragma omp parallel for schedule(static) if (nc > 1)
  for (int64_t c = 0; c < nc; ++c) f(c * kChunk, std::min(n, (c + 1) * kChunk));
}

Tensor as(const Tensor& x, DType t) { return x.detach().to(t).contiguous(); }

void check_float(const Tensor& x, const char* where, const char* what) {
  PUP_CHECK(x.defined(), where, what, ": got an undefined tensor, expected a tensor");
  PUP_CHECK(x.dtype() == DType::F32 || x.dtype() == DType::F64, where, what, ": got dtype ", dtype_name(x.dtype()),
            ", expected f32 or f64");
}

bool valid_depth(double d) { return std::isfinite(d) && d > 1e-8 && d != -1.0; }

}  // namespace

Tensor mask_bce(const Tensor& alpha, const Tensor& target) {
  const char* where = "anim.mask_bce";
  check_float(alpha, where, "alpha");
  PUP_CHECK(target.defined() && target.shape() == alpha.shape(), where, "target: got ",
            target.defined() ? target.str() : std::string("undefined"), ", expected shape ", shape_str(alpha.shape()));
  const DType dt = alpha.dtype();
  const Tensor a = alpha.detach().contiguous(), m = as(target, dt);
  const int64_t n = a.numel();
  PUP_CHECK(n > 0, where, "alpha: got ", alpha.str(), ", expected a non-empty tensor");
  double total = dispatch_float(dt, where, [&](auto tag) {
    using T = decltype(tag);
    const T* pa = a.data<T>();
    const T* pm = m.data<T>();
    return chunked_sum(n, [&](int64_t b, int64_t e) {
      double s = 0;
      for (int64_t i = b; i < e; ++i) {
        const double p = pa[i], y = pm[i];
        // Skipping a zero factor also skips log(0) = -inf times 0.
        if (y != 0) s -= y * std::max(std::log(p), -100.0);
        if (y != 1) s -= (1 - y) * std::max(std::log1p(-p), -100.0);
      }
      return s;
    });
  });
  Tensor out = scalar(total / double(n), dt);
  if (needs_grad({alpha})) {
    attach(out, where, {alpha}, [a, m, n, dt](const Tensor& g) {
      const double gs = g.item() / double(n);
      Tensor gi = empty(a.shape(), dt);
      dispatch_float(dt, "anim.mask_bce", [&](auto tag) {
        using T = decltype(tag);
        const T* pa = a.data<T>();
        const T* pm = m.data<T>();
        T* pg = gi.data<T>();
        chunked_for(n, [&](int64_t b, int64_t e) {
          for (int64_t i = b; i < e; ++i) {
            const double p = pa[i], den = (1 - p) * p;
            pg[i] = den == 0 ? T(0) : T(gs * (p - double(pm[i])) / std::max(den, 1e-12));
          }
        });
        return 0;
      });
      return std::vector<Tensor>{gi};
    });
  }
  return out;
}

Tensor masked_rgb_loss(const Tensor& rgb, const Tensor& target, const Tensor& mask) {
  const char* where = "anim.masked_rgb_loss";
  check_float(rgb, where, "rgb");
  PUP_CHECK(rgb.dim() == 4 && rgb.size(3) == 3, where, "rgb: got ", rgb.str(), ", expected [T, H, W, 3]");
  PUP_CHECK(target.defined() && target.shape() == rgb.shape(), where, "target: got ",
            target.defined() ? target.str() : std::string("undefined"), ", expected shape ", shape_str(rgb.shape()));
  const Shape ms{rgb.size(0), rgb.size(1), rgb.size(2)};
  PUP_CHECK(mask.defined() && mask.shape() == ms, where, "mask: got ",
            mask.defined() ? mask.str() : std::string("undefined"), ", expected shape ", shape_str(ms));
  const DType dt = rgb.dtype();
  const Tensor x = rgb.detach().contiguous(), y = as(target, dt), m = as(mask, dt);
  const int64_t np = m.numel();
  double msum = 0, sq = 0;
  dispatch_float(dt, where, [&](auto tag) {
    using T = decltype(tag);
    const T* px = x.data<T>();
    const T* py = y.data<T>();
    const T* pm = m.data<T>();
    msum = chunked_sum(np, [&](int64_t b, int64_t e) {
      double s = 0;
      for (int64_t i = b; i < e; ++i) s += pm[i];
      return s;
    });
    sq = chunked_sum(np, [&](int64_t b, int64_t e) {
      double s = 0;
      for (int64_t i = b; i < e; ++i) {
        const double w = pm[i];
        if (w == 0) continue;
        for (int c = 0; c < 3; ++c) {
          const double d = w * (double(px[3 * i + c]) - double(py[3 * i + c]));
          s += d * d;
        }
      }
      return s;
    });
    return 0;
  });
  const double denom = 3 * msum;
  Tensor out = scalar(denom > 0 ? sq / denom : 0.0, dt);
  if (needs_grad({rgb}) && denom > 0) {
    attach(out, where, {rgb}, [x, y, m, np, dt, denom](const Tensor& g) {
      const double gs = 2 * g.item() / denom;
      Tensor gi = empty(x.shape(), dt);
      dispatch_float(dt, "anim.masked_rgb_loss", [&](auto tag) {
        using T = decltype(tag);
        const T* px = x.data<T>();
        const T* py = y.data<T>();
        const T* pm = m.data<T>();
        T* pg = gi.data<T>();
        chunked_for(np, [&](int64_t b, int64_t e) {
          for (int64_t i = b; i < e; ++i) {
            const double w2 = double(pm[i]) * double(pm[i]);
            if (w2 == 0) {
              pg[3 * i] = pg[3 * i + 1] = pg[3 * i + 2] = T(0);
              continue;
            }
            for (int c = 0; c < 3; ++c)
              pg[3 * i + c] = T(gs * w2 * (double(px[3 * i + c]) - double(py[3 * i + c])));
          }
        });
        return 0;
      });
      return std::vector<Tensor>{gi};
    });
  }
  return out;
}

DepthRange depth_range(const Tensor& d, double q_lo, double q_hi) {
  std::vector<double> v;
  for (double x : d.detach().to_vector<double>())
    if (valid_depth(x)) v.push_back(x);
  DepthRange r;
  if (v.empty()) return r;
  std::sort(v.begin(), v.end());
  auto q = [&](double f) {
    const double pos = f * double(v.size() - 1);
    const size_t i = size_t(std::floor(pos));
    const size_t j = std::min(i + 1, v.size() - 1);
    return v[i] + (pos - double(i)) * (v[j] - v[i]);
  };
  r.lo = q(q_lo);
  r.hi = q(q_hi);
  return r;
}

Tensor depth_loss(const Tensor& zbuf, const Tensor& mono, const Tensor& mask, const DepthRange& zr,
                  const DepthRange& mr) {
  const char* where = "anim.depth_loss";
  check_float(zbuf, where, "zbuf");
  PUP_CHECK(zbuf.dim() == 3, where, "zbuf: got ", zbuf.str(), ", expected [T, H, W]");
  PUP_CHECK(mono.defined() && mono.shape() == zbuf.shape(), where, "mono: got ",
            mono.defined() ? mono.str() : std::string("undefined"), ", expected shape ", shape_str(zbuf.shape()));
  PUP_CHECK(mask.defined() && mask.shape() == zbuf.shape(), where, "mask: got ",
            mask.defined() ? mask.str() : std::string("undefined"), ", expected shape ", shape_str(zbuf.shape()));
  const DType dt = zbuf.dtype();
  const Tensor z = zbuf.detach().contiguous(), mo = as(mono, dt), m = as(mask, dt);
  const int64_t n = z.numel();
  const double zs = zr.hi - zr.lo, ms = mr.hi - mr.lo;
  // A degenerate range normalises nothing: no pixel can be compared.
  const bool usable = zs > 0 && ms > 0;
  const double zi = usable ? 1 / zs : 0, mi = usable ? 1 / ms : 0;
  std::vector<uint8_t> keep(size_t(n), 0);
  double count = 0, sq = 0;
  if (usable) {
    dispatch_float(dt, where, [&](auto tag) {
      using T = decltype(tag);
      const T* pz = z.data<T>();
      const T* pmo = mo.data<T>();
      const T* pm = m.data<T>();
      count = chunked_sum(n, [&](int64_t b, int64_t e) {
        double c = 0;
        for (int64_t i = b; i < e; ++i) {
          const double a = pz[i], o = pmo[i];
          if (!(double(pm[i]) > 0.5) || !valid_depth(a) || !valid_depth(o)) continue;
          const double an = a * zi - zr.lo * zi, on = 1 - (o * mi - mr.lo * mi);
          if (an < 0 || an > 1 || on < 0 || on > 1) continue;
          keep[size_t(i)] = 1;
          c += 1;
        }
        return c;
      });
      sq = chunked_sum(n, [&](int64_t b, int64_t e) {
        double s = 0;
        for (int64_t i = b; i < e; ++i) {
          if (!keep[size_t(i)]) continue;
          const double d = (double(pz[i]) * zi - zr.lo * zi) - (1 - (double(pmo[i]) * mi - mr.lo * mi));
          s += d * d;
        }
        return s;
      });
      return 0;
    });
  }
  Tensor out = scalar(count > 0 ? sq / count : 0.0, dt);
  if (needs_grad({zbuf}) && count > 0) {
    auto kp = std::make_shared<std::vector<uint8_t>>(std::move(keep));
    const double zlo = zr.lo, mlo = mr.lo;
    attach(out, where, {zbuf}, [z, mo, kp, n, dt, zi, mi, zlo, mlo, count](const Tensor& g) {
      const double gs = 2 * g.item() / count;
      Tensor gi = zeros(z.shape(), dt);
      dispatch_float(dt, "anim.depth_loss", [&](auto tag) {
        using T = decltype(tag);
        const T* pz = z.data<T>();
        const T* pmo = mo.data<T>();
        T* pg = gi.data<T>();
        chunked_for(n, [&](int64_t b, int64_t e) {
          for (int64_t i = b; i < e; ++i) {
            if (!(*kp)[size_t(i)]) continue;
            const double d = (double(pz[i]) * zi - zlo * zi) - (1 - (double(pmo[i]) * mi - mlo * mi));
            pg[i] = T(gs * d * zi);
          }
        });
        return 0;
      });
      return std::vector<Tensor>{gi};
    });
  }
  return out;
}

Tensor flow_loss(const Tensor& screen, const Tensor& faces, const Tensor& pix_to_face, const Tensor& bary,
                 const Tensor& flow_gt, const Tensor& mask) {
  const char* where = "anim.flow_loss";
  check_float(screen, where, "screen");
  check_float(bary, where, "bary");
  PUP_CHECK(screen.dim() == 3 && screen.size(2) == 2, where, "screen: got ", screen.str(), ", expected [T, V, 2]");
  const int64_t T = screen.size(0), V = screen.size(1);
  PUP_CHECK(T >= 2, where, "frames: got ", T, ", expected >= 2");
  PUP_CHECK(pix_to_face.defined() && pix_to_face.dim() == 3 && pix_to_face.size(0) == T, where, "pix_to_face: got ",
            pix_to_face.defined() ? pix_to_face.str() : std::string("undefined"), ", expected [", T, ", H, W]");
  const int64_t H = pix_to_face.size(1), W = pix_to_face.size(2);
  PUP_CHECK(bary.shape() == Shape({T, H, W, 3}), where, "bary: got ", bary.str(), ", expected ",
            shape_str({T, H, W, 3}));
  PUP_CHECK(flow_gt.defined() && flow_gt.shape() == Shape({T - 1, H, W, 2}), where, "flow_gt: got ",
            flow_gt.defined() ? flow_gt.str() : std::string("undefined"), ", expected ", shape_str({T - 1, H, W, 2}));
  PUP_CHECK(mask.defined() && mask.shape() == Shape({T, H, W}), where, "mask: got ",
            mask.defined() ? mask.str() : std::string("undefined"), ", expected ", shape_str({T, H, W}));
  PUP_CHECK(bary.dtype() == screen.dtype(), where, "bary dtype: got ", dtype_name(bary.dtype()), ", expected ",
            dtype_name(screen.dtype()));
  const DType dt = screen.dtype();
  const Tensor S = screen.detach().contiguous(), B = bary.detach().contiguous(), G = as(flow_gt, dt),
               M = as(mask, dt);
  auto fv = faces.to_vector<int64_t>();
  // Held as a tensor (no copy when it is already contiguous i64, as render's is).
  const Tensor P2F = pix_to_face.detach().to(DType::I64).contiguous();
  const int64_t* p2f = P2F.data<int64_t>();
  const int64_t F = faces.size(0);
  for (int64_t f : fv) PUP_CHECK(f >= 0 && f < V, where, "face index: got ", f, ", expected in [0, ", V, ")");
  auto fp = std::make_shared<std::vector<int64_t>>(std::move(fv));
  const int64_t HW = H * W;
  double msum = 0, total = 0;
  dispatch_float(dt, where, [&](auto tag) {
    using TT = decltype(tag);
    const TT* ps = S.data<TT>();
    const TT* pb = B.data<TT>();
    const TT* pg = G.data<TT>();
    const TT* pm = M.data<TT>();
    msum = chunked_sum((T - 1) * HW, [&](int64_t b, int64_t e) {
      double s = 0;
      for (int64_t i = b; i < e; ++i) s += pm[HW + i];
      return s;
    });
    total = chunked_sum((T - 1) * HW, [&](int64_t b, int64_t e) {
      double s = 0;
      for (int64_t i = b; i < e; ++i) {
        const int64_t t = i / HW;
        const int64_t f = p2f[i];
        double pred[2] = {0, 0};
        if (f >= 0 && f < F)
          for (int k = 0; k < 3; ++k) {
            const int64_t v = (*fp)[size_t(3 * f + k)];
            const double w = pb[3 * i + k];
            for (int c = 0; c < 2; ++c)
              pred[c] += w * (double(ps[((t + 1) * V + v) * 2 + c]) - double(ps[(t * V + v) * 2 + c]));
          }
        const double mk = pm[HW + i];
        const double dx = (pred[0] - double(pg[2 * i])) * mk, dy = (pred[1] - double(pg[2 * i + 1])) * mk;
        s += std::sqrt(dx * dx + dy * dy + 1e-6);
      }
      return s;
    });
    return 0;
  });
  // The reference divides by the mask sum unguarded; an empty mask gives no usable flow term.
  Tensor out = scalar(msum > 0 ? total / msum : 0.0, dt);
  const bool gs_ = screen.requires_grad(), gb_ = bary.requires_grad();
  if (needs_grad({screen, bary}) && msum > 0) {
    attach(out, where, {screen, bary}, [S, B, G, M, P2F, fp, T, V, F, HW, dt, msum, gs_, gb_](const Tensor& g) {
      const double gsc = g.item() / msum;
      Tensor gS = zeros(S.shape(), dt), gB = zeros(B.shape(), dt);
      dispatch_float(dt, "anim.flow_loss", [&](auto tag) {
        using TT = decltype(tag);
        const TT* ps = S.data<TT>();
        const TT* pb = B.data<TT>();
        const TT* pg = G.data<TT>();
        const TT* pm = M.data<TT>();
        TT* gb = gB.data<TT>();
        const int64_t* p2f = P2F.data<int64_t>();
        // Frame t writes the vertices of frames t and t+1: a private [2, V, 2] buffer per frame,
        // added in frame order afterwards.
        std::vector<std::vector<double>> acc(size_t(T - 1));
#pragma omp parallel for schedule(dynamic, 1) if ((T - 1) * HW > (1 << 15))
        for (int64_t t = 0; t < T - 1; ++t) {
          auto& a = acc[size_t(t)];
          a.assign(size_t(4 * V), 0.0);
          for (int64_t p = 0; p < HW; ++p) {
            const int64_t i = t * HW + p;
            const int64_t f = p2f[i];
            if (f < 0 || f >= F) continue;
            double pred[2] = {0, 0}, mot[3][2];
            for (int k = 0; k < 3; ++k) {
              const int64_t v = (*fp)[size_t(3 * f + k)];
              for (int c = 0; c < 2; ++c) {
                mot[k][c] = double(ps[((t + 1) * V + v) * 2 + c]) - double(ps[(t * V + v) * 2 + c]);
                pred[c] += double(pb[3 * i + k]) * mot[k][c];
              }
            }
            const double mk = pm[HW + i];
            const double dx = (pred[0] - double(pg[2 * i])) * mk, dy = (pred[1] - double(pg[2 * i + 1])) * mk;
            const double cinv = 1 / std::sqrt(dx * dx + dy * dy + 1e-6);
            const double gp[2] = {gsc * dx * cinv * mk, gsc * dy * cinv * mk};
            for (int k = 0; k < 3; ++k) {
              const int64_t v = (*fp)[size_t(3 * f + k)];
              const double w = pb[3 * i + k];
              for (int c = 0; c < 2; ++c) {
                a[size_t(v * 2 + c)] -= w * gp[c];
                a[size_t((V + v) * 2 + c)] += w * gp[c];
              }
              gb[3 * i + k] = TT(gp[0] * mot[k][0] + gp[1] * mot[k][1]);
            }
          }
        }
        TT* gs = gS.data<TT>();
        std::vector<double> sum(size_t(T * V * 2), 0.0);
        for (int64_t t = 0; t < T - 1; ++t) {
          const auto& a = acc[size_t(t)];
          for (int64_t j = 0; j < 2 * V; ++j) {
            sum[size_t(t * V * 2 + j)] += a[size_t(j)];
            sum[size_t((t + 1) * V * 2 + j)] += a[size_t(2 * V + j)];
          }
        }
        for (size_t j = 0; j < sum.size(); ++j) gs[j] = TT(sum[j]);
        return 0;
      });
      return std::vector<Tensor>{gs_ ? gS : Tensor(), gb_ ? gB : Tensor()};
    });
  }
  return out;
}

Tensor reprojection_loss(const Tensor& pred, const Tensor& tracks, const Tensor& weight) {
  const char* where = "anim.reprojection_loss";
  check_float(pred, where, "pred");
  PUP_CHECK(pred.dim() == 3 && pred.size(2) == 2, where, "pred: got ", pred.str(), ", expected [T, N, 2]");
  PUP_CHECK(tracks.defined() && tracks.shape() == pred.shape(), where, "tracks: got ",
            tracks.defined() ? tracks.str() : std::string("undefined"), ", expected shape ", shape_str(pred.shape()));
  const int64_t T = pred.size(0), N = pred.size(1);
  PUP_CHECK(weight.defined() && (weight.shape() == Shape{N} || weight.shape() == Shape({T, N})), where,
            "weight: got ", weight.defined() ? weight.str() : std::string("undefined"), ", expected [", N, "] or [",
            T, ", ", N, "]");
  const DType dt = pred.dtype();
  Tensor w = as(weight, dt);
  if (w.dim() == 1) w = expand(reshape(w, {1, N}), {T, N}).contiguous();
  Tensor d2 = sum(square(sub(pred, as(tracks, dt))), {-1});      // [T, N]
  Tensor num = sum(mul(d2, w), {1});                               // [T]
  Tensor den = sum(w, {1});
  // A frame without weight gives 0 / 1 = 0 instead of the reference's 0 / 0.
  Tensor safe = pup::where(pup::gt(den, 0.0), den, ones_like(den));
  return mean(div(num, safe));
}

Tensor view_depth_drift(const Camera& cam, const Tensor& points) {
  const char* where = "anim.view_depth_drift";
  check_float(points, where, "points");
  PUP_CHECK(points.dim() == 3 && points.size(2) == 3 && points.size(1) > 0, where, "points: got ", points.str(),
            ", expected [T, N > 0, 3]");
  const int64_t T = points.size(0);
  if (T < 2) return scalar(0.0, points.dtype());
  Tensor z = mean(select(transform_points_view(cam, points), -1, 2), {1});  // [T]
  Tensor rel = sub(div(slice(z, 0, 1, T), slice(z, 0, 0, 1)), 1.0);
  return mean(square(rel));
}

}  // namespace pup::anim
