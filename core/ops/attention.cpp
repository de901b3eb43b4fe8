#include "core/ops/attention.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/kernels/gemm.h"
#include "core/ops/elementwise.h"
#include "core/ops/linalg.h"
#include "core/ops/map.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"

namespace pup {

namespace {

constexpr const char* kWhere = "attention";

struct Geom {
  int64_t B = 0, H = 0, Lq = 0, Lk = 0, D = 0, Dv = 0;
  double scale = 1;
  bool causal = false;
  int64_t offset() const { return Lk - Lq; }  // causal alignment of the last query with the last key
};

// Whether s broadcasts to exactly `to` (checked here so the error names the argument).
bool broadcasts_to(const Shape& s, const Shape& to) {
  if (s.size() > to.size()) return false;
  size_t lead = to.size() - s.size();
  for (size_t i = 0; i < s.size(); ++i)
    if (s[i] != 1 && s[i] != to[lead + i]) return false;
  return true;
}

void check_mask(const Tensor& m, int64_t B, int64_t L, const char* what) {
  if (!m.defined()) return;
  PUP_CHECK(m.dtype() == DType::Bool, kWhere, what, " dtype: got ", dtype_name(m.dtype()),
            ", expected bool");
  Shape want{B, L};
  PUP_CHECK(broadcasts_to(m.shape(), want), kWhere, what,
            " shape: got ", shape_str(m.shape()), ", expected ", shape_str(want), " (batch may be 1)");
}

Geom validate(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& bias,
              const Tensor& key_mask, const Tensor& query_mask, bool causal, double scale) {
  PUP_CHECK(q.defined() && k.defined() && v.defined(), kWhere, "q, k and v must be defined");
  PUP_CHECK(q.dim() == 4, kWhere, "q shape: got ", shape_str(q.shape()), ", expected [B,H,Lq,D]");
  PUP_CHECK(k.dim() == 4, kWhere, "k shape: got ", shape_str(k.shape()), ", expected [B,H,Lk,D]");
  PUP_CHECK(v.dim() == 4, kWhere, "v shape: got ", shape_str(v.shape()), ", expected [B,H,Lk,Dv]");
  PUP_CHECK(is_compute_float(q.dtype()), kWhere, "dtype: got ", dtype_name(q.dtype()),
            ", expected f32 or f64");
  check_same_dtype(q, k, kWhere);
  check_same_dtype(q, v, kWhere);
  Geom g;
  Shape bh = broadcast_shapes(broadcast_shapes({q.size(0), q.size(1)}, {k.size(0), k.size(1)}, kWhere),
                              {v.size(0), v.size(1)}, kWhere);
  g.B = bh[0];
  g.H = bh[1];
  g.Lq = q.size(2);
  g.Lk = k.size(2);
  g.D = q.size(3);
  g.Dv = v.size(3);
  PUP_CHECK(k.size(3) == g.D, kWhere, "key width: got ", shape_str(k.shape()), " for q ",
            shape_str(q.shape()), ", expected the same last axis");
  PUP_CHECK(v.size(2) == g.Lk, kWhere, "value length: got ", shape_str(v.shape()), " for k ",
            shape_str(k.shape()), ", expected the same Lk");
  if (bias.defined()) {
    check_same_dtype(q, bias, kWhere);
    Shape full{g.B, g.H, g.Lq, g.Lk};
    PUP_CHECK(broadcasts_to(bias.shape(), full), kWhere,
              "bias shape: got ", shape_str(bias.shape()), ", expected broadcastable to ",
              shape_str(full));
  }
  check_mask(key_mask, g.B, g.Lk, "key_mask");
  check_mask(query_mask, g.B, g.Lq, "query_mask");
  PUP_CHECK(!causal || g.Lq <= g.Lk, kWhere, "causal needs Lq <= Lk: got Lq ", g.Lq, ", Lk ", g.Lk);
  g.causal = causal;
  g.scale = std::isnan(scale) ? 1.0 / std::sqrt(double(std::max<int64_t>(g.D, 1))) : scale;
  return g;
}

// A [B,H,L,W] operand read in place: rows of W contiguous, any stride on B/H/L (stride 0 where
// it broadcasts). Only a last axis with stride != 1 forces a copy, so cache views cost nothing.
template <class T>
struct Operand {
  Tensor keep;
  const T* p = nullptr;
  int64_t sb = 0, sh = 0, sl = 0;
  const T* block(int64_t b, int64_t h) const { return p + b * sb + h * sh; }
};

template <class T>
Operand<T> operand(const Tensor& x) {
  Operand<T> o;
  o.keep = (x.size(3) <= 1 || x.strides()[3] == 1) ? x : x.detach().contiguous();
  o.p = o.keep.template data<T>();
  o.sb = o.keep.size(0) == 1 ? 0 : o.keep.strides()[0];
  o.sh = o.keep.size(1) == 1 ? 0 : o.keep.strides()[1];
  o.sl = o.keep.strides()[2];
  return o;
}

// Masks and bias, read with broadcast strides.
template <class T>
struct Extras {
  Tensor bias_keep, km_keep, qm_keep;
  const T* bias = nullptr;
  Shape bst;  // broadcast strides to [B,H,Lq,Lk]
  const uint8_t *km = nullptr, *qm = nullptr;
  Shape kst, qst;

  bool query_ok(int64_t b, int64_t i) const { return !qm || qm[b * qst[0] + i * qst[1]]; }
  bool key_ok(int64_t b, int64_t j) const { return !km || km[b * kst[0] + j * kst[1]]; }
};

template <class T>
Extras<T> extras(const Geom& g, const Tensor& bias, const Tensor& key_mask, const Tensor& query_mask) {
  Extras<T> e;
  if (bias.defined()) {
    e.bias_keep = bias.detach();
    e.bias = e.bias_keep.template data<T>();
    e.bst = broadcast_strides(e.bias_keep, {g.B, g.H, g.Lq, g.Lk});
  }
  if (key_mask.defined()) {
    e.km_keep = key_mask;
    e.km = key_mask.data<uint8_t>();
    e.kst = broadcast_strides(key_mask, {g.B, g.Lk});
  }
  if (query_mask.defined()) {
    e.qm_keep = query_mask;
    e.qm = query_mask.data<uint8_t>();
    e.qst = broadcast_strides(query_mask, {g.B, g.Lq});
  }
  return e;
}

// Scores of block (b, h) into S [Lq, Lk]: scale q k^T + bias, and -inf where not allowed.
template <class T>
void block_scores(const Geom& g, const Operand<T>& q, const Operand<T>& k, const Extras<T>& ex,
                  int64_t b, int64_t h, T* S) {
  kernels::gemm(false, true, g.Lq, g.Lk, g.D, T(g.scale), q.block(b, h), q.sl, k.block(b, h), k.sl,
                T(0), S, g.Lk);
  const T ninf = -std::numeric_limits<T>::infinity();
  for (int64_t i = 0; i < g.Lq; ++i) {
    T* row = S + i * g.Lk;
    if (!ex.query_ok(b, i)) {
      std::fill(row, row + g.Lk, ninf);
      continue;
    }
    if (ex.bias) {
      const T* br = ex.bias + b * ex.bst[0] + h * ex.bst[1] + i * ex.bst[2];
      for (int64_t j = 0; j < g.Lk; ++j) row[j] += br[j * ex.bst[3]];
    }
    int64_t last = g.causal ? i + g.offset() : g.Lk - 1;  // last visible key
    for (int64_t j = 0; j < g.Lk; ++j)
      if (j > last || !ex.key_ok(b, j)) row[j] = ninf;
  }
}

bool parallel_blocks(const Geom& g) {
  return g.B * g.H > 1 && g.B * g.H * g.Lq * g.Lk * std::max<int64_t>(g.D + g.Dv, 1) > (1 << 16);
}

template <class T>
struct Forward {
  Tensor out, lse;
};

template <class T>
Forward<T> forward(const Geom& g, const Operand<T>& q, const Operand<T>& k, const Operand<T>& v,
                   const Extras<T>& ex) {
  Forward<T> f;
  f.out = empty({g.B, g.H, g.Lq, g.Dv}, dtype_of<T>::value);
  f.lse = empty({g.B, g.H, g.Lq}, dtype_of<T>::value);
  T* po = f.out.template data<T>();
  T* pl = f.lse.template data<T>();
  const int64_t nbh = g.B * g.H;
#pragma omp parallel for schedule(static) if (parallel_blocks(g))
  for (int64_t bh = 0; bh < nbh; ++bh) {
    int64_t b = bh / g.H, h = bh % g.H;
    std::vector<T> S(size_t(g.Lq * g.Lk));
    block_scores(g, q, k, ex, b, h, S.data());
    T* lse = pl + bh * g.Lq;
    for (int64_t i = 0; i < g.Lq; ++i) {
      T* row = S.data() + i * g.Lk;
      T m = -std::numeric_limits<T>::infinity();
      for (int64_t j = 0; j < g.Lk; ++j) m = std::max(m, row[j]);
      if (m == -std::numeric_limits<T>::infinity()) {  // nothing to attend: a zero row
        std::fill(row, row + g.Lk, T(0));
        lse[i] = m;
        continue;
      }
      T z = 0;
      for (int64_t j = 0; j < g.Lk; ++j) {
        row[j] = std::exp(row[j] - m);
        z += row[j];
      }
      T inv = T(1) / z;
      for (int64_t j = 0; j < g.Lk; ++j) row[j] *= inv;
      lse[i] = m + std::log(z);
    }
    kernels::gemm(false, false, g.Lq, g.Dv, g.Lk, T(1), S.data(), g.Lk, v.block(b, h), v.sl, T(0),
                  po + bh * g.Lq * g.Dv, g.Dv);
  }
  return f;
}

struct Grads {
  Tensor dq, dk, dv, dbias;
};

template <class T>
Grads backward(const Geom& g, const Operand<T>& q, const Operand<T>& k, const Operand<T>& v,
               const Extras<T>& ex, const Tensor& lse_t, const Tensor& gout, bool want_q,
               bool want_k, bool want_v, bool want_bias) {
  const DType dt = dtype_of<T>::value;
  Grads r;
  if (want_q) r.dq = empty({g.B, g.H, g.Lq, g.D}, dt);
  if (want_k) r.dk = empty({g.B, g.H, g.Lk, g.D}, dt);
  if (want_v) r.dv = empty({g.B, g.H, g.Lk, g.Dv}, dt);
  if (want_bias) r.dbias = empty({g.B, g.H, g.Lq, g.Lk}, dt);
  Tensor go = gout.contiguous();
  const T* pg = go.template data<T>();
  const T* pl = lse_t.template data<T>();
  T* pdq = want_q ? r.dq.template data<T>() : nullptr;
  T* pdk = want_k ? r.dk.template data<T>() : nullptr;
  T* pdv = want_v ? r.dv.template data<T>() : nullptr;
  T* pdb = want_bias ? r.dbias.template data<T>() : nullptr;
  const int64_t nbh = g.B * g.H;
#pragma omp parallel for schedule(static) if (parallel_blocks(g))
  for (int64_t bh = 0; bh < nbh; ++bh) {
    int64_t b = bh / g.H, h = bh % g.H;
    const int64_t n = g.Lq * g.Lk;
    std::vector<T> P(static_cast<size_t>(n)), dS(static_cast<size_t>(n));
    block_scores(g, q, k, ex, b, h, P.data());
    const T* lse = pl + bh * g.Lq;
    for (int64_t i = 0; i < g.Lq; ++i) {
      T* row = P.data() + i * g.Lk;
      bool empty_row = lse[i] == -std::numeric_limits<T>::infinity();
      for (int64_t j = 0; j < g.Lk; ++j) row[j] = empty_row ? T(0) : std::exp(row[j] - lse[i]);
    }
    const T* gb = pg + bh * g.Lq * g.Dv;
    if (pdv)
      kernels::gemm(true, false, g.Lk, g.Dv, g.Lq, T(1), P.data(), g.Lk, gb, g.Dv, T(0),
                    pdv + bh * g.Lk * g.Dv, g.Dv);
    if (!pdq && !pdk && !pdb) continue;
    // dS = P * (dP - rowsum(P * dP)) with dP = dO v^T: the softmax backward.
    kernels::gemm(false, true, g.Lq, g.Lk, g.Dv, T(1), gb, g.Dv, v.block(b, h), v.sl, T(0), dS.data(),
                  g.Lk);
    for (int64_t i = 0; i < g.Lq; ++i) {
      const T* pr = P.data() + i * g.Lk;
      T* dr = dS.data() + i * g.Lk;
      T di = 0;
      for (int64_t j = 0; j < g.Lk; ++j) di += pr[j] * dr[j];
      for (int64_t j = 0; j < g.Lk; ++j) dr[j] = pr[j] * (dr[j] - di);
    }
    if (pdb) std::copy(dS.begin(), dS.end(), pdb + bh * n);
    if (pdq)
      kernels::gemm(false, false, g.Lq, g.D, g.Lk, T(g.scale), dS.data(), g.Lk, k.block(b, h), k.sl,
                    T(0), pdq + bh * g.Lq * g.D, g.D);
    if (pdk)
      kernels::gemm(true, false, g.Lk, g.D, g.Lq, T(g.scale), dS.data(), g.Lk, q.block(b, h), q.sl,
                    T(0), pdk + bh * g.Lk * g.D, g.D);
  }
  return r;
}

}  // namespace

Tensor attention(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& bias,
                 const Tensor& key_mask, const Tensor& query_mask, bool causal, double scale) {
  Geom g = validate(q, k, v, bias, key_mask, query_mask, causal, scale);
  Tensor out, lse;
  dispatch_float(q.dtype(), kWhere, [&](auto tag) {
    using T = decltype(tag);
    auto f = forward<T>(g, operand<T>(q), operand<T>(k), operand<T>(v),
                        extras<T>(g, bias, key_mask, query_mask));
    out = f.out;
    lse = f.lse;
    return 0;
  });
  if (needs_grad({q, k, v, bias})) {
    bool gq = q.requires_grad(), gk = k.requires_grad(), gv = v.requires_grad();
    bool gb = bias.defined() && bias.requires_grad();
    Tensor qd = q.detach(), kd = k.detach(), vd = v.detach(), bd = bias.defined() ? bias.detach() : Tensor();
    attach(out, kWhere, {q, k, v, bias},
           [g, qd, kd, vd, bd, key_mask, query_mask, lse, gq, gk, gv, gb](const Tensor& gout) {
             Grads r = dispatch_float(qd.dtype(), kWhere, [&](auto tag) {
               using T = decltype(tag);
               return backward<T>(g, operand<T>(qd), operand<T>(kd), operand<T>(vd),
                                  extras<T>(g, bd, key_mask, query_mask), lse, gout, gq, gk, gv, gb);
             });
             return std::vector<Tensor>{r.dq, r.dk, r.dv, r.dbias};
           });
  }
  return out;
}

Tensor attention_reference(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& bias,
                           const Tensor& key_mask, const Tensor& query_mask, bool causal,
                           double scale) {
  Geom g = validate(q, k, v, bias, key_mask, query_mask, causal, scale);
  // Which (b, i, j) may attend; shared by every head.
  Tensor allowed = empty({g.B, 1, g.Lq, g.Lk}, DType::Bool);
  {
    Tensor km = key_mask.defined() ? expand(key_mask, {g.B, g.Lk}).contiguous() : Tensor();
    Tensor qm = query_mask.defined() ? expand(query_mask, {g.B, g.Lq}).contiguous() : Tensor();
    uint8_t* pa = allowed.data<uint8_t>();
    for (int64_t b = 0; b < g.B; ++b)
      for (int64_t i = 0; i < g.Lq; ++i)
        for (int64_t j = 0; j < g.Lk; ++j) {
          bool ok = (!qm.defined() || qm.data<uint8_t>()[b * g.Lq + i]) &&
                    (!km.defined() || km.data<uint8_t>()[b * g.Lk + j]) &&
                    (!g.causal || j <= i + g.offset());
          pa[(b * g.Lq + i) * g.Lk + j] = ok;
        }
  }
  Tensor s = mul(matmul(q, transpose(k, -1, -2)), g.scale);
  if (bias.defined()) s = add(s, bias);
  // The reference models fill with -FLT_MAX; the allowed factor then zeroes empty rows exactly.
  Tensor sm = where(allowed, s, full({}, -std::numeric_limits<float>::max(), q.dtype()));
  Tensor e = mul(exp(sub(sm, amax(sm, {-1}, true))), allowed.to(q.dtype()));
  Tensor p = div(e, clamp_min(sum(e, {-1}, true), 1e-30));
  return matmul(p, v);
}

}  // namespace pup
