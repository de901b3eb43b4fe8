#include "core/ops/quat.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/ops/elementwise.h"
#include "core/ops/map.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"

namespace pup {

namespace {

// ---- Block ops -------------------------------------------------------------------------------
// Most quaternion ops map a small fixed block of one or two operands (a quaternion, a vector, a
// 3x3 matrix) to a small block of the output. Writing them per block, in double, with a
// hand-derived backward keeps them fast and exact; the leading axes broadcast, and the backward
// returns gradients of the broadcast shape for the engine to sum down.

constexpr int kMaxBlock = 9;

struct Plan {
  Shape lead;  // broadcast leading shape
  int64_t rows = 1;
  std::vector<Shape> lead_strides;              // per operand (0 on broadcast axes)
  std::vector<std::vector<int64_t>> tail_offs;  // per operand, offsets of the block's elements

  int64_t offset(size_t k, int64_t r) const {
    int64_t off = 0;
    for (int64_t d = int64_t(lead.size()) - 1; d >= 0; --d) {
      int64_t i = r % lead[d];
      r /= lead[d];
      off += i * lead_strides[k][d];
    }
    return off;
  }
};

Plan make_plan(const char* name, const std::vector<Tensor>& xs, const std::vector<Shape>& tails) {
  Plan p;
  std::vector<Shape> leads;
  for (size_t k = 0; k < xs.size(); ++k) {
    const Shape& s = xs[k].shape();
    const Shape& tl = tails[k];
    bool ok = s.size() >= tl.size() && std::equal(tl.begin(), tl.end(), s.end() - tl.size());
    PUP_CHECK(ok, name, "operand ", k, " shape: got ", shape_str(s), ", expected [..., ",
              shape_str(tl).substr(1));
    leads.emplace_back(s.begin(), s.end() - tl.size());
    p.lead = k == 0 ? leads[0] : broadcast_shapes(p.lead, leads[k], name);
  }
  p.rows = shape_numel(p.lead);
  for (size_t k = 0; k < xs.size(); ++k) {
    Shape ls(p.lead.size(), 0);
    size_t pad = p.lead.size() - leads[k].size();
    for (size_t d = 0; d < leads[k].size(); ++d)
      if (leads[k][d] != 1) ls[pad + d] = xs[k].strides()[d];
    p.lead_strides.push_back(ls);
    // Row-major walk over the block's axes, with the operand's own strides.
    const Shape& tl = tails[k];
    size_t t0 = xs[k].shape().size() - tl.size();
    std::vector<int64_t> offs{0};
    for (size_t a = 0; a < tl.size(); ++a) {
      std::vector<int64_t> next;
      for (int64_t o : offs)
        for (int64_t i = 0; i < tl[a]; ++i) next.push_back(o + i * xs[k].strides()[t0 + a]);
      offs = next;
    }
    p.tail_offs.push_back(offs);
  }
  return p;
}

Shape concat_shape(const Shape& a, const Shape& b) {
  Shape s = a;
  s.insert(s.end(), b.begin(), b.end());
  return s;
}

void check_float_operands(const char* name, const std::vector<Tensor>& xs) {
  for (const Tensor& x : xs) {
    PUP_CHECK(x.defined(), name, "undefined operand");
    PUP_CHECK(is_compute_float(x.dtype()), name, "dtype: got ", dtype_name(x.dtype()),
              ", expected f32 or f64");
    check_same_dtype(xs[0], x, name);
  }
}

constexpr int64_t kParRows = 4096;

// f(in[0], in[1], out) for every block; in[1] is null for unary ops.
template <class F>
Tensor blocks_forward(const char* name, const std::vector<Tensor>& xs, const std::vector<Shape>& tails,
                      const Shape& out_tail, F f) {
  Plan p = make_plan(name, xs, tails);
  Tensor out = empty(concat_shape(p.lead, out_tail), xs[0].dtype());
  const int64_t n_out = shape_numel(out_tail);
  dispatch_float(xs[0].dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    std::vector<const T*> src;
    for (const Tensor& x : xs) src.push_back(x.template data<T>());
    T* o = out.template data<T>();
#pragma omp parallel for schedule(static) if (p.rows > kParRows)
    for (int64_t r = 0; r < p.rows; ++r) {
      double in[2][kMaxBlock] = {}, res[kMaxBlock] = {};
      for (size_t k = 0; k < src.size() && k < 2; ++k) {
        const T* s = src[k] + p.offset(k, r);
        for (size_t e = 0; e < p.tail_offs[k].size(); ++e) in[k][e] = double(s[p.tail_offs[k][e]]);
      }
      f(in[0], src.size() > 1 ? in[1] : nullptr, res);
      for (int64_t e = 0; e < n_out; ++e) o[r * n_out + e] = T(res[e]);
    }
    return 0;
  });
  return out;
}

// b(in[0], in[1], gout, gin[0], gin[1]) accumulates the block's input gradients (zeroed first).
template <class B>
std::vector<Tensor> blocks_backward(const char* name, const std::vector<Tensor>& xs,
                                    const std::vector<Shape>& tails, const Shape& out_tail,
                                    const Tensor& g, B b) {
  Plan p = make_plan(name, xs, tails);
  std::vector<Tensor> grads(xs.size());
  for (size_t k = 0; k < xs.size(); ++k)
    if (xs[k].requires_grad()) grads[k] = empty(concat_shape(p.lead, tails[k]), xs[0].dtype());
  Tensor gc = g.contiguous();
  const int64_t n_out = shape_numel(out_tail);
  dispatch_float(xs[0].dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    std::vector<const T*> src;
    std::vector<T*> dst;
    for (size_t k = 0; k < xs.size(); ++k) {
      src.push_back(xs[k].template data<T>());
      dst.push_back(grads[k].defined() ? grads[k].template data<T>() : nullptr);
    }
    const T* pg = gc.template data<T>();
#pragma omp parallel for schedule(static) if (p.rows > kParRows)
    for (int64_t r = 0; r < p.rows; ++r) {
      double in[2][kMaxBlock] = {}, gin[2][kMaxBlock] = {}, go[kMaxBlock] = {};
      for (size_t k = 0; k < src.size() && k < 2; ++k) {
        const T* s = src[k] + p.offset(k, r);
        for (size_t e = 0; e < p.tail_offs[k].size(); ++e) in[k][e] = double(s[p.tail_offs[k][e]]);
      }
      for (int64_t e = 0; e < n_out; ++e) go[e] = double(pg[r * n_out + e]);
      bool two = src.size() > 1;
      b(in[0], two ? in[1] : nullptr, go, gin[0], two ? gin[1] : nullptr);
      for (size_t k = 0; k < src.size() && k < 2; ++k) {
        if (!dst[k]) continue;
        int64_t n = std::min<int64_t>(int64_t(p.tail_offs[k].size()), kMaxBlock);
        for (int64_t e = 0; e < n; ++e) dst[k][r * n + e] = T(gin[k][e]);
      }
    }
    return 0;
  });
  return grads;
}

template <class F, class B>
Tensor block_op(const char* name, const std::vector<Tensor>& xs, const std::vector<Shape>& tails,
                const Shape& out_tail, F f, B b) {
  check_float_operands(name, xs);
  Tensor out = blocks_forward(name, xs, tails, out_tail, f);
  if (needs_grad(xs)) {
    std::vector<Tensor> ins = xs;
    attach(out, name, xs, [name, ins, tails, out_tail, b](const Tensor& g) {
      return blocks_backward(name, ins, tails, out_tail, g, b);
    });
  }
  return out;
}

// ---- Small vector algebra (x, y, z, w layout) -------------------------------------------------

inline void cross(const double* a, const double* b, double* o) {
  o[0] = a[1] * b[2] - a[2] * b[1];
  o[1] = a[2] * b[0] - a[0] * b[2];
  o[2] = a[0] * b[1] - a[1] * b[0];
}
inline double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline double dot4(const double* a, const double* b) { return dot3(a, b) + a[3] * b[3]; }

inline void hamilton(const double* a, const double* b, double* o) {
  double c[3];
  cross(a, b, c);
  o[0] = a[3] * b[0] + b[3] * a[0] + c[0];
  o[1] = a[3] * b[1] + b[3] * a[1] + c[1];
  o[2] = a[3] * b[2] + b[3] * a[2] + c[2];
  o[3] = a[3] * b[3] - dot3(a, b);
}
inline void conj4(const double* a, double* o) {
  o[0] = -a[0];
  o[1] = -a[1];
  o[2] = -a[2];
  o[3] = a[3];
}

const Shape kQ{4}, kV{3}, kM{3, 3};

Tensor reorder(const Tensor& q, const char* name, const int (&perm)[4]) {
  int p[4] = {perm[0], perm[1], perm[2], perm[3]};
  return block_op(
      name, {q}, {kQ}, kQ,
      [p](const double* a, const double*, double* o) {
        for (int i = 0; i < 4; ++i) o[i] = a[p[i]];
      },
      [p](const double*, const double*, const double* g, double* ga, double*) {
        for (int i = 0; i < 4; ++i) ga[p[i]] = g[i];
      });
}

// Unit-quaternion rotation matrix (no normalisation), row-major.
Tensor unit_quat_to_matrix(const Tensor& q) {
  return block_op(
      "quat_to_matrix", {q}, {kQ}, kM,
      [](const double* a, const double*, double* R) {
        double x = a[0], y = a[1], z = a[2], w = a[3];
        R[0] = 1 - 2 * (y * y + z * z);
        R[1] = 2 * (x * y - z * w);
        R[2] = 2 * (x * z + y * w);
        R[3] = 2 * (x * y + z * w);
        R[4] = 1 - 2 * (x * x + z * z);
        R[5] = 2 * (y * z - x * w);
        R[6] = 2 * (x * z - y * w);
        R[7] = 2 * (y * z + x * w);
        R[8] = 1 - 2 * (x * x + y * y);
      },
      [](const double* a, const double*, const double* G, double* ga, double*) {
        double x = a[0], y = a[1], z = a[2], w = a[3];
        ga[0] = 2 * (y * (G[1] + G[3]) + z * (G[2] + G[6]) + w * (G[7] - G[5])) - 4 * x * (G[4] + G[8]);
        ga[1] = 2 * (x * (G[1] + G[3]) + z * (G[5] + G[7]) + w * (G[2] - G[6])) - 4 * y * (G[0] + G[8]);
        ga[2] = 2 * (x * (G[2] + G[6]) + y * (G[5] + G[7]) + w * (G[3] - G[1])) - 4 * z * (G[0] + G[4]);
        ga[3] = 2 * (z * (G[3] - G[1]) + y * (G[2] - G[6]) + x * (G[7] - G[5]));
      });
}

// Shepperd's branches for quat_from_matrix. Each has a diagonal sign pattern c (the square-root
// argument is 1 + c . diag), the component equal to s/4 (s = 2 sqrt(arg)) and, for the other three
// components, (m[a] + sign * m[b]) / s. Matrix indices are row-major.
struct Branch {
  double c[3];
  int big;
  int comp[3], a[3], b[3];
  double sign[3];
};
const Branch kBranches[4] = {
    {{1, 1, 1}, 3, {0, 1, 2}, {7, 2, 3}, {5, 6, 1}, {-1, -1, -1}},   // trace
    {{1, -1, -1}, 0, {3, 1, 2}, {7, 1, 2}, {5, 3, 6}, {-1, 1, 1}},   // m00
    {{-1, 1, -1}, 1, {3, 0, 2}, {2, 1, 5}, {6, 3, 7}, {-1, 1, 1}},   // m11
    {{-1, -1, 1}, 2, {3, 0, 1}, {3, 2, 5}, {1, 6, 7}, {-1, 1, 1}},   // m22
};

const Branch& pick_branch(const double* m) {
  double cand[4] = {m[0] + m[4] + m[8], m[0], m[4], m[8]};
  int best = 0;
  for (int i = 1; i < 4; ++i)
    if (cand[i] > cand[best]) best = i;
  return kBranches[best];
}

struct BranchEval {
  double r = 0;     // sqrt(arg); s = 2r
  double num[3];    // numerators of the three divided components
  double q[4];      // result before the sign flip
  double flip = 1;  // -1 when w < 0 was flipped to w >= 0
};

BranchEval eval_branch(const Branch& br, const double* m) {
  BranchEval e;
  double arg = 1 + br.c[0] * m[0] + br.c[1] * m[4] + br.c[2] * m[8];
  e.r = std::sqrt(std::max(arg, 1e-24));  // only a non-rotation input gets here below 1
  e.q[br.big] = e.r / 2;
  for (int i = 0; i < 3; ++i) {
    e.num[i] = m[br.a[i]] + br.sign[i] * m[br.b[i]];
    e.q[br.comp[i]] = e.num[i] / (2 * e.r);
  }
  e.flip = e.q[3] < 0 ? -1 : 1;
  return e;
}

}  // namespace

Tensor quat_from_wxyz(const Tensor& q) { return reorder(q, "quat_from_wxyz", {1, 2, 3, 0}); }
Tensor quat_to_wxyz(const Tensor& q) { return reorder(q, "quat_to_wxyz", {3, 0, 1, 2}); }

Tensor quat_identity(const Shape& lead, DType t) {
  Shape s = concat_shape(lead, kQ);
  Tensor out = zeros(s, t);
  Tensor w = select(out, -1, 3);
  copy_into(w, full(w.shape(), 1.0, t));
  return out;
}

Tensor quat_mul(const Tensor& a, const Tensor& b) {
  return block_op(
      "quat_mul", {a, b}, {kQ, kQ}, kQ,
      [](const double* x, const double* y, double* o) { hamilton(x, y, o); },
      [](const double* x, const double* y, const double* g, double* gx, double* gy) {
        // The product is linear in each factor; the adjoints are products with the conjugates.
        double cx[4], cy[4];
        conj4(x, cx);
        conj4(y, cy);
        hamilton(g, cy, gx);
        hamilton(cx, g, gy);
      });
}

Tensor quat_conjugate(const Tensor& q) {
  return block_op(
      "quat_conjugate", {q}, {kQ}, kQ, [](const double* a, const double*, double* o) { conj4(a, o); },
      [](const double*, const double*, const double* g, double* ga, double*) { conj4(g, ga); });
}

Tensor quat_inverse(const Tensor& q, double eps) {
  return block_op(
      "quat_inverse", {q}, {kQ}, kQ,
      [eps](const double* a, const double*, double* o) {
        double n2 = std::max(dot4(a, a), eps * eps);
        conj4(a, o);
        for (int i = 0; i < 4; ++i) o[i] /= n2;
      },
      [eps](const double* a, const double*, const double* g, double* ga, double*) {
        double raw = dot4(a, a), n2 = std::max(raw, eps * eps);
        double cg[4], ca[4];
        conj4(g, cg);
        conj4(a, ca);
        // d/dq of conj(q)/|q|^2; the second term vanishes where the norm is clamped.
        double k = raw > eps * eps ? 2 * dot4(g, ca) / (n2 * n2) : 0;
        for (int i = 0; i < 4; ++i) ga[i] = cg[i] / n2 - k * a[i];
      });
}

Tensor quat_normalize(const Tensor& q, double eps) {
  return block_op(
      "quat_normalize", {q}, {kQ}, kQ,
      [eps](const double* a, const double*, double* o) {
        double n = std::max(std::sqrt(dot4(a, a)), eps);
        for (int i = 0; i < 4; ++i) o[i] = a[i] / n;
      },
      [eps](const double* a, const double*, const double* g, double* ga, double*) {
        double raw = std::sqrt(dot4(a, a));
        if (raw <= eps) {
          for (int i = 0; i < 4; ++i) ga[i] = g[i] / eps;
          return;
        }
        double y[4];
        for (int i = 0; i < 4; ++i) y[i] = a[i] / raw;
        double yg = dot4(y, g);
        for (int i = 0; i < 4; ++i) ga[i] = (g[i] - y[i] * yg) / raw;
      });
}

Tensor quat_rotate(const Tensor& q, const Tensor& v) {
  return block_op(
      "quat_rotate", {q, v}, {kQ, kV}, kV,
      [](const double* a, const double* x, double* o) {
        double t[3], ut[3];
        cross(a, x, t);
        cross(a, t, ut);
        for (int i = 0; i < 3; ++i) o[i] = x[i] + 2 * a[3] * t[i] + 2 * ut[i];
      },
      [](const double* a, const double* x, const double* g, double* ga, double* gx) {
        const double* u = a;
        double w = a[3];
        double t[3], gu[3], gu_u[3], xg[3];
        cross(u, x, t);
        cross(g, u, gu);
        cross(gu, u, gu_u);
        cross(x, g, xg);
        double uv = dot3(u, x), ug = dot3(u, g), vg = dot3(x, g);
        for (int i = 0; i < 3; ++i) {
          gx[i] = g[i] + 2 * w * gu[i] + 2 * gu_u[i];
          ga[i] = 2 * w * xg[i] + 2 * (g[i] * uv + x[i] * ug - 2 * u[i] * vg);
        }
        ga[3] = 2 * dot3(t, g);
      });
}

Tensor quat_to_matrix(const Tensor& q) { return unit_quat_to_matrix(quat_normalize(q)); }

Tensor quat_from_matrix(const Tensor& m) {
  return block_op(
      "quat_from_matrix", {m}, {kM}, kQ,
      [](const double* a, const double*, double* o) {
        BranchEval e = eval_branch(pick_branch(a), a);
        for (int i = 0; i < 4; ++i) o[i] = e.flip * e.q[i];
      },
      [](const double* a, const double*, const double* g, double* ga, double*) {
        const Branch& br = pick_branch(a);
        BranchEval e = eval_branch(br, a);
        double r = e.r;
        // Through q[big] = r/2 and q[comp] = num / (2r), with dr/dm_ii = c_i / (2r).
        double dr = e.flip * g[br.big] / 2;
        for (int i = 0; i < 3; ++i) {
          double gc = e.flip * g[br.comp[i]];
          ga[br.a[i]] += gc / (2 * r);
          ga[br.b[i]] += br.sign[i] * gc / (2 * r);
          dr -= gc * e.num[i] / (2 * r * r);
        }
        for (int i = 0; i < 3; ++i) ga[4 * i] += dr * br.c[i] / (2 * r);
      });
}

Tensor quat_log(const Tensor& q) {
  // out = f(|v|, w) v after flipping q to w >= 0, with f = atan2(|v|, w) / |v| and its series
  // 1/w (1 - t/3 + t^2/5), t = (|v|/w)^2, where |v| << w (the identity and tiny rotations).
  struct Parts {
    double s = 1, w = 0, vn = 0, r2 = 0, f = 0, h = 0;  // h = f'(|v|) / |v|
    double v[3] = {0, 0, 0};
  };
  auto parts = [](const double* a) {
    Parts p;
    p.s = a[3] < 0 ? -1 : 1;
    for (int i = 0; i < 3; ++i) p.v[i] = p.s * a[i];
    p.w = p.s * a[3];
    p.vn = std::sqrt(dot3(p.v, p.v));
    p.r2 = p.vn * p.vn + p.w * p.w;
    if (p.r2 == 0) return p;  // zero quaternion: zero result and gradient
    if (p.vn < 1e-3 * p.w) {
      double t = (p.vn / p.w) * (p.vn / p.w);
      p.f = (1 - t / 3 + t * t / 5) / p.w;
      p.h = (-2.0 / 3 + 4 * t / 5) / (p.w * p.w * p.w);
    } else {
      p.f = std::atan2(p.vn, p.w) / p.vn;
      p.h = (p.w / p.r2 - p.f) / (p.vn * p.vn);
    }
    return p;
  };
  return block_op(
      "quat_log", {q}, {kQ}, kV,
      [parts](const double* a, const double*, double* o) {
        Parts p = parts(a);
        for (int i = 0; i < 3; ++i) o[i] = p.f * p.v[i];
      },
      [parts](const double* a, const double*, const double* g, double* ga, double*) {
        Parts p = parts(a);
        if (p.r2 == 0) return;
        double vg = dot3(p.v, g);
        for (int i = 0; i < 3; ++i) ga[i] = p.s * (p.f * g[i] + p.h * vg * p.v[i]);
        ga[3] = p.s * (-vg / p.r2);
      });
}

Tensor quat_exp(const Tensor& r) {
  // sinc(h) = sin(h)/h and sinc'(h)/h, by series near h = 0.
  auto sinc = [](double h, double& d_over_h) {
    if (h < 1e-4) {
      d_over_h = -1.0 / 3 + h * h / 30;
      return 1 - h * h / 6 + h * h * h * h / 120;
    }
    double s = std::sin(h) / h;
    d_over_h = (std::cos(h) - s) / (h * h);
    return s;
  };
  return block_op(
      "quat_exp", {r}, {kV}, kQ,
      [sinc](const double* a, const double*, double* o) {
        double h = std::sqrt(dot3(a, a)), d;
        double s = sinc(h, d);
        for (int i = 0; i < 3; ++i) o[i] = s * a[i];
        o[3] = std::cos(h);
      },
      [sinc](const double* a, const double*, const double* g, double* ga, double*) {
        double h = std::sqrt(dot3(a, a)), d;
        double s = sinc(h, d);
        double ag = dot3(a, g);
        for (int i = 0; i < 3; ++i) ga[i] = s * g[i] + d * ag * a[i] - s * a[i] * g[3];
      });
}

Tensor quat_angle(const Tensor& a, const Tensor& b) {
  Tensor d = abs(sum(mul(a, b), {-1}));
  return mul(acos(clamp(d, -1 + 1e-6, 1 - 1e-6)), 2.0);
}

Tensor quat_slerp(const Tensor& a, const Tensor& b, const Tensor& t) {
  check_float_operands("quat_slerp", {a, b, t});
  PUP_CHECK(a.dim() >= 1 && a.size(-1) == 4 && b.dim() >= 1 && b.size(-1) == 4, "quat_slerp",
            "shapes: got ", shape_str(a.shape()), " and ", shape_str(b.shape()), ", expected [..., 4]");
  const double kLerp = 0.9995;  // above this cosine sin(theta) is too small to divide by
  Tensor d = sum(mul(a, b), {-1}, true);
  Tensor flip;
  {
    NoGrad ng;
    flip = where(lt(d.detach(), 0.0), full({}, -1.0, d.dtype()), full({}, 1.0, d.dtype()));
  }
  Tensor b2 = mul(b, flip), c = mul(d, flip);
  Tensor tt = unsqueeze(t, -1);
  Tensor lerp = quat_normalize(add(a, mul(tt, sub(b2, a))));
  // Both branches are evaluated; the clamp keeps the unused one finite (no NaN through where).
  Tensor theta = acos(clamp(c, 0.0, kLerp));
  Tensor wa = sin(mul(rsub(1.0, tt), theta)), wb = sin(mul(tt, theta));
  Tensor sl = div(add(mul(wa, a), mul(wb, b2)), sin(theta));
  return where(gt(c, kLerp), lerp, sl);
}

Tensor quat_slerp(const Tensor& a, const Tensor& b, double t) {
  return quat_slerp(a, b, full({}, t, a.dtype()));
}

}  // namespace pup
