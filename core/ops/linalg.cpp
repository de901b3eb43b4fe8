#include "core/ops/linalg.h"

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/kernels/gemm.h"
#include "core/ops/elementwise.h"
#include "core/ops/map.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"

namespace pup {

namespace {

// How a 2-D matrix view is handed to gemm without a copy, if its strides allow it.
struct MatArg {
  Tensor t;  // the tensor whose data is read (possibly a contiguous copy)
  bool trans = false;
  int64_t ld = 0;
};

MatArg as_gemm_operand(const Tensor& m) {
  // m: [..., r, c]; the caller walks batch axes with m's own strides.
  int64_t nd = m.dim();
  int64_t r = m.shape()[nd - 2], c = m.shape()[nd - 1];
  int64_t sr = m.strides()[nd - 2], sc = m.strides()[nd - 1];
  bool rows_ok = r == 1 || sr >= c;  // broadcast rows (stride 0) would alias: copy them
  if ((sc == 1 || c == 1) && (r == 1 || sr > 0)) return {m, false, r == 1 ? c : sr};
  if ((sr == 1 || r == 1) && (c == 1 || sc > 0)) return {m, true, sc};
  (void)rows_ok;
  return {m.contiguous(), false, c};
}

// [B..., M, K] x [B..., K, N] with equal batch shapes (already broadcast). No autograd here.
Tensor matmul_batched(const Tensor& a, const Tensor& b) {
  int64_t nd = a.dim();
  int64_t M = a.shape()[nd - 2], K = a.shape()[nd - 1], N = b.shape()[nd - 1];
  Shape batch(a.shape().begin(), a.shape().end() - 2);
  Shape out_shape = batch;
  out_shape.push_back(M);
  out_shape.push_back(N);
  Tensor out = empty(out_shape, a.dtype());
  MatArg A = as_gemm_operand(a), B = as_gemm_operand(b);
  int64_t nb = shape_numel(batch);
  dispatch_float(a.dtype(), "matmul", [&](auto tag) {
    using T = decltype(tag);
    const T* pa = A.t.template data<T>();
    const T* pb = B.t.template data<T>();
    T* po = out.template data<T>();
    for (int64_t i = 0; i < nb; ++i) {
      // Element offset of batch i in each operand.
      int64_t oa = 0, ob = 0, rem = i;
      for (int64_t d = int64_t(batch.size()) - 1; d >= 0; --d) {
        int64_t idx = rem % batch[d];
        rem /= batch[d];
        oa += idx * A.t.strides()[d];
        ob += idx * B.t.strides()[d];
      }
      kernels::gemm(A.trans, B.trans, M, N, K, T(1), pa + oa, A.ld, pb + ob, B.ld, T(0),
                    po + i * M * N, N);
    }
    return 0;
  });
  return out;
}

// Core product of operands with rank >= 2, batch axes broadcast.
Tensor matmul_nd(const Tensor& a, const Tensor& b) {
  check_same_dtype(a, b, "matmul");
  int64_t K = a.shape().back();
  PUP_CHECK(b.shape()[b.dim() - 2] == K, "matmul", "inner sizes: got ", shape_str(a.shape()), " x ",
            shape_str(b.shape()));
  Tensor out;
  if (b.dim() == 2 && a.dim() > 2) {
    // Fold a's batch into M: one large GEMM against the shared matrix.
    Shape s = a.shape();
    Tensor a2 = reshape(a.detach(), {-1, K});
    Tensor o2 = matmul_batched(a2, b.detach());
    s.back() = b.shape()[1];
    out = reshape(o2, s);
  } else {
    Shape ba(a.shape().begin(), a.shape().end() - 2), bb(b.shape().begin(), b.shape().end() - 2);
    Shape batch = broadcast_shapes(ba, bb, "matmul");
    Shape sa = batch, sb = batch;
    sa.insert(sa.end(), a.shape().end() - 2, a.shape().end());
    sb.insert(sb.end(), b.shape().end() - 2, b.shape().end());
    NoGrad ng;
    out = matmul_batched(expand(a, sa), expand(b, sb));
  }
  if (needs_grad({a, b})) {
    bool ga = a.requires_grad(), gb = b.requires_grad();
    attach(out, "matmul", {a, b}, [a, b, ga, gb](const Tensor& g) {
      // sum_to in the engine folds broadcast batch axes.
      return std::vector<Tensor>{ga ? matmul_nd(g, transpose(b, -1, -2)) : Tensor(),
                                 gb ? matmul_nd(transpose(a, -1, -2), g) : Tensor()};
    });
  }
  return out;
}

}  // namespace

Tensor matmul(const Tensor& a, const Tensor& b) {
  PUP_CHECK(a.dim() >= 1 && b.dim() >= 1, "matmul", "0-d operand: got ", a.str(), " x ", b.str());
  if (a.dim() == 1 && b.dim() == 1)
    return reshape(matmul_nd(unsqueeze(a, 0), unsqueeze(b, 1)), {});
  if (a.dim() == 1) return squeeze(matmul_nd(unsqueeze(a, 0), b), -2);
  if (b.dim() == 1) return squeeze(matmul_nd(a, unsqueeze(b, 1)), -1);
  return matmul_nd(a, b);
}

Tensor bmm(const Tensor& a, const Tensor& b) {
  PUP_CHECK(a.dim() == 3 && b.dim() == 3 && a.size(0) == b.size(0), "bmm",
            "shapes: got ", shape_str(a.shape()), " x ", shape_str(b.shape()), ", expected [B,M,K] x [B,K,N]");
  return matmul_nd(a, b);
}

Tensor linear(const Tensor& x, const Tensor& w, const Tensor& bias) {
  PUP_CHECK(w.dim() == 2, "linear", "weight rank: got ", shape_str(w.shape()), ", expected [out, in]");
  check_same_dtype(x, w, "linear");
  PUP_CHECK(x.dim() >= 1 && x.shape().back() == w.size(1), "linear", "input features: got ",
            shape_str(x.shape()), ", expected last axis ", w.size(1));
  if (bias.defined()) {
    check_same_dtype(x, bias, "linear");
    PUP_CHECK(bias.dim() == 1 && bias.size(0) == w.size(0), "linear", "bias shape: got ",
              shape_str(bias.shape()), ", expected [", w.size(0), "]");
  }
  int64_t in = w.size(1), outf = w.size(0);
  Shape os = x.shape();
  os.back() = outf;
  Tensor out;
  {
    NoGrad ng;
    Tensor x2 = reshape(x, {-1, in}).contiguous();
    Tensor wc = w.contiguous();
    int64_t M = x2.size(0);
    out = empty({M, outf}, x.dtype());
    dispatch_float(x.dtype(), "linear", [&](auto tag) {
      using T = decltype(tag);
      T* o = out.template data<T>();
      T beta = T(0);
      if (bias.defined()) {
        Tensor bc = bias.contiguous();
        const T* bp = bc.template data<T>();
        for (int64_t i = 0; i < M; ++i) std::copy(bp, bp + outf, o + i * outf);
        beta = T(1);
      }
      kernels::gemm(false, true, M, outf, in, T(1), x2.template data<T>(), in, wc.template data<T>(), in,
                    beta, o, outf);
      return 0;
    });
    out = reshape(out, os);
  }
  if (needs_grad({x, w, bias})) {
    bool gx = x.requires_grad(), gw = w.requires_grad(), gbias = bias.defined() && bias.requires_grad();
    attach(out, "linear", {x, w, bias}, [x, w, gx, gw, gbias, in, outf](const Tensor& g) {
      Tensor g2 = reshape(g, {-1, outf});
      Tensor dx = gx ? reshape(matmul(g2, w), x.shape()) : Tensor();
      Tensor dw = gw ? matmul(t(g2), reshape(x, {-1, in})) : Tensor();
      Tensor db = gbias ? sum(g2, {0}) : Tensor();
      return std::vector<Tensor>{dx, dw, db};
    });
  }
  return out;
}

}  // namespace pup
