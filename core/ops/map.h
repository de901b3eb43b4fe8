#pragma once
// Element-wise maps over strided, broadcast operands into a new contiguous tensor. Op files use
// these for their forward passes; the backward passes are compositions of ops.
#include "core/strided.h"

namespace pup {

template <class To, class Ti, class F>
Tensor map_unary(const Tensor& x, DType out_t, F f) {
  Tensor out = empty(x.shape(), out_t);
  To* o = out.data<To>();
  const Ti* a = x.data<Ti>();
  for_each_row<2>(x.shape(), {out.strides(), x.strides()},
                  [&](int64_t n, std::array<int64_t, 2> off, std::array<int64_t, 2> in) {
                    To* op = o + off[0];
                    const Ti* ap = a + off[1];
                    if (in[1] == 1) {
                      for (int64_t i = 0; i < n; ++i) op[i] = f(ap[i]);
                    } else {
                      for (int64_t i = 0; i < n; ++i) op[i] = f(ap[i * in[1]]);
                    }
                  });
  return out;
}

template <class To, class Ta, class Tb, class F>
Tensor map_binary(const Tensor& a, const Tensor& b, DType out_t, const char* where, F f) {
  Shape s = broadcast_shapes(a.shape(), b.shape(), where);
  Tensor out = empty(s, out_t);
  To* o = out.data<To>();
  const Ta* pa = a.data<Ta>();
  const Tb* pb = b.data<Tb>();
  for_each_row<3>(s, {out.strides(), broadcast_strides(a, s), broadcast_strides(b, s)},
                  [&](int64_t n, std::array<int64_t, 3> off, std::array<int64_t, 3> in) {
                    To* op = o + off[0];
                    const Ta* ap = pa + off[1];
                    const Tb* bp = pb + off[2];
                    if (in[1] == 1 && in[2] == 1) {
                      for (int64_t i = 0; i < n; ++i) op[i] = f(ap[i], bp[i]);
                    } else if (in[1] == 1 && in[2] == 0) {
                      const Tb bv = *bp;
                      for (int64_t i = 0; i < n; ++i) op[i] = f(ap[i], bv);
                    } else {
                      for (int64_t i = 0; i < n; ++i) op[i] = f(ap[i * in[1]], bp[i * in[2]]);
                    }
                  });
  return out;
}

template <class To, class Ta, class Tb, class Tc, class F>
Tensor map_ternary(const Tensor& a, const Tensor& b, const Tensor& c, DType out_t, const char* where,
                   F f) {
  Shape s = broadcast_shapes(broadcast_shapes(a.shape(), b.shape(), where), c.shape(), where);
  Tensor out = empty(s, out_t);
  To* o = out.data<To>();
  const Ta* pa = a.data<Ta>();
  const Tb* pb = b.data<Tb>();
  const Tc* pc = c.data<Tc>();
  for_each_row<4>(
      s, {out.strides(), broadcast_strides(a, s), broadcast_strides(b, s), broadcast_strides(c, s)},
      [&](int64_t n, std::array<int64_t, 4> off, std::array<int64_t, 4> in) {
        for (int64_t i = 0; i < n; ++i)
          o[off[0] + i] = f(pa[off[1] + i * in[1]], pb[off[2] + i * in[2]], pc[off[3] + i * in[3]]);
      });
  return out;
}

// The dtype rule shared by binary ops: operands must agree, and the error names the op.
inline void check_same_dtype(const Tensor& a, const Tensor& b, const char* where) {
  PUP_CHECK(a.dtype() == b.dtype(), where, "dtype mismatch: got ", dtype_name(a.dtype()), " and ",
            dtype_name(b.dtype()), ", expected equal dtypes (no implicit promotion)");
}

}  // namespace pup
