#include "core/ops/elementwise.h"

#include <cmath>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/ops/map.h"

namespace pup {

namespace {

// A float-only unary op: forward f(x), derivative df(x, y) with y = f(x) for the backward.
template <class F, class DF>
Tensor unary_float(const Tensor& x, const char* name, F f, DF df) {
  Tensor out = dispatch_float(x.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    return map_unary<T, T>(x, x.dtype(), [&](T v) -> T { return T(f(v)); });
  });
  if (needs_grad({x})) {
    Tensor y = out.detach();  // a detached alias: no reference cycle through the node
    attach(out, name, {x}, [x, y, df, name](const Tensor& g) {
      Tensor d = dispatch_float(x.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        return map_binary<T, T, T>(x, y, x.dtype(), name,
                                   [&](T xv, T yv) -> T { return T(df(xv, yv)); });
      });
      return std::vector<Tensor>{mul(g, d)};
    });
  }
  return out;
}

template <class F>
Tensor binary_arith(const Tensor& a, const Tensor& b, const char* name, F f) {
  check_same_dtype(a, b, name);
  return dispatch_arith(a.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    return map_binary<T, T, T>(a, b, a.dtype(), name, [&](T x, T y) -> T { return T(f(x, y)); });
  });
}

template <class F>
Tensor compare(const Tensor& a, const Tensor& b, const char* name, F f) {
  check_same_dtype(a, b, name);
  return dispatch_arith(a.dtype(), name, [&](auto tag) {
    using T = decltype(tag);
    return map_binary<uint8_t, T, T>(a, b, DType::Bool, name,
                                     [&](T x, T y) -> uint8_t { return f(x, y) ? 1 : 0; });
  });
}

Tensor like_scalar(const Tensor& x, double v) { return scalar(v, x.dtype()); }

}  // namespace

Tensor add(const Tensor& a, const Tensor& b) {
  Tensor out = binary_arith(a, b, "add", [](auto x, auto y) { return x + y; });
  if (needs_grad({a, b}))
    attach(out, "add", {a, b}, [](const Tensor& g) { return std::vector<Tensor>{g, g}; });
  return out;
}

Tensor sub(const Tensor& a, const Tensor& b) {
  Tensor out = binary_arith(a, b, "sub", [](auto x, auto y) { return x - y; });
  if (needs_grad({a, b}))
    attach(out, "sub", {a, b}, [](const Tensor& g) { return std::vector<Tensor>{g, neg(g)}; });
  return out;
}

Tensor mul(const Tensor& a, const Tensor& b) {
  Tensor out = binary_arith(a, b, "mul", [](auto x, auto y) { return x * y; });
  if (needs_grad({a, b})) {
    bool ga = a.requires_grad(), gb = b.requires_grad();
    attach(out, "mul", {a, b}, [a, b, ga, gb](const Tensor& g) {
      return std::vector<Tensor>{ga ? mul(g, b) : Tensor(), gb ? mul(g, a) : Tensor()};
    });
  }
  return out;
}

Tensor div(const Tensor& a, const Tensor& b) {
  Tensor out = binary_arith(a, b, "div", [](auto x, auto y) { return x / y; });
  if (needs_grad({a, b})) {
    bool gb = b.requires_grad();
    attach(out, "div", {a, b}, [a, b, gb](const Tensor& g) {
      Tensor ga = div(g, b);
      return std::vector<Tensor>{ga, gb ? neg(div(mul(ga, a), b)) : Tensor()};
    });
  }
  return out;
}

Tensor pow(const Tensor& a, const Tensor& b) {
  check_same_dtype(a, b, "pow");
  Tensor out = dispatch_float(a.dtype(), "pow", [&](auto tag) {
    using T = decltype(tag);
    return map_binary<T, T, T>(a, b, a.dtype(), "pow", [](T x, T y) { return T(std::pow(x, y)); });
  });
  if (needs_grad({a, b})) {
    Tensor y = out.detach();
    bool gb = b.requires_grad();
    attach(out, "pow", {a, b}, [a, b, y, gb](const Tensor& g) {
      Tensor da = mul(g, mul(b, pow(a, sub(b, like_scalar(b, 1)))));
      return std::vector<Tensor>{da, gb ? mul(g, mul(y, log(a))) : Tensor()};
    });
  }
  return out;
}

namespace {
// maximum/minimum: the gradient goes to the selected operand, split evenly on ties (as PyTorch).
Tensor select_extreme(const Tensor& a, const Tensor& b, bool is_max) {
  const char* name = is_max ? "maximum" : "minimum";
  Tensor out = binary_arith(a, b, name, [is_max](auto x, auto y) {
    return is_max ? (x > y || std::isnan(double(x)) ? x : y) : (x < y || std::isnan(double(x)) ? x : y);
  });
  if (needs_grad({a, b})) {
    attach(out, name, {a, b}, [a, b, is_max, name](const Tensor& g) {
      Tensor wa = dispatch_float(a.dtype(), name, [&](auto tag) {
        using T = decltype(tag);
        return map_binary<T, T, T>(a, b, a.dtype(), name, [is_max](T x, T y) -> T {
          if (x == y) return T(0.5);
          return (is_max ? x > y : x < y) ? T(1) : T(0);
        });
      });
      return std::vector<Tensor>{mul(g, wa), mul(g, rsub(1.0, wa))};
    });
  }
  return out;
}
}  // namespace

Tensor maximum(const Tensor& a, const Tensor& b) { return select_extreme(a, b, true); }
Tensor minimum(const Tensor& a, const Tensor& b) { return select_extreme(a, b, false); }

Tensor add(const Tensor& a, double b) { return add(a, like_scalar(a, b)); }
Tensor sub(const Tensor& a, double b) { return sub(a, like_scalar(a, b)); }
Tensor mul(const Tensor& a, double b) { return mul(a, like_scalar(a, b)); }
Tensor div(const Tensor& a, double b) { return div(a, like_scalar(a, b)); }
Tensor rsub(double a, const Tensor& b) { return sub(like_scalar(b, a), b); }
Tensor rdiv(double a, const Tensor& b) { return div(like_scalar(b, a), b); }

Tensor pow(const Tensor& a, double p) {
  return unary_float(
      a, "pow", [p](auto x) { return std::pow(x, decltype(x)(p)); },
      [p](auto x, auto) { return p == 0 ? 0 : p * std::pow(x, decltype(x)(p - 1)); });
}

Tensor neg(const Tensor& x) {
  Tensor out = dispatch_arith(x.dtype(), "neg", [&](auto tag) {
    using T = decltype(tag);
    return map_unary<T, T>(x, x.dtype(), [](T v) -> T { return T(-v); });
  });
  if (needs_grad({x}))
    attach(out, "neg", {x}, [](const Tensor& g) { return std::vector<Tensor>{neg(g)}; });
  return out;
}

Tensor exp(const Tensor& x) {
  return unary_float(x, "exp", [](auto v) { return std::exp(v); }, [](auto, auto y) { return y; });
}
Tensor log(const Tensor& x) {
  return unary_float(x, "log", [](auto v) { return std::log(v); }, [](auto v, auto) { return 1 / v; });
}
Tensor sqrt(const Tensor& x) {
  return unary_float(x, "sqrt", [](auto v) { return std::sqrt(v); },
                     [](auto, auto y) { return 0.5 / y; });
}
Tensor rsqrt(const Tensor& x) {
  return unary_float(x, "rsqrt", [](auto v) { return 1 / std::sqrt(v); },
                     [](auto, auto y) { return -0.5 * y * y * y; });
}
Tensor square(const Tensor& x) {
  return unary_float(x, "square", [](auto v) { return v * v; }, [](auto v, auto) { return 2 * v; });
}
Tensor abs(const Tensor& x) {
  return unary_float(x, "abs", [](auto v) { return std::abs(v); },
                     [](auto v, auto) { return v > 0 ? 1 : (v < 0 ? -1 : 0); });
}
Tensor sin(const Tensor& x) {
  return unary_float(x, "sin", [](auto v) { return std::sin(v); },
                     [](auto v, auto) { return std::cos(v); });
}
Tensor cos(const Tensor& x) {
  return unary_float(x, "cos", [](auto v) { return std::cos(v); },
                     [](auto v, auto) { return -std::sin(v); });
}
Tensor acos(const Tensor& x, double eps) {
  return unary_float(
      x, "acos",
      [eps](auto v) {
        using T = decltype(v);
        return std::acos(std::clamp(v, T(-1 + eps), T(1 - eps)));
      },
      [eps](auto v, auto) {
        using T = decltype(v);
        if (v < T(-1 + eps) || v > T(1 - eps)) return T(0);
        return T(-1) / std::sqrt(1 - v * v);
      });
}
Tensor sigmoid(const Tensor& x) {
  return unary_float(
      x, "sigmoid",
      [](auto v) {
        using T = decltype(v);
        if (v >= 0) return T(1) / (1 + std::exp(-v));
        T e = std::exp(v);
        return e / (1 + e);
      },
      [](auto, auto y) { return y * (1 - y); });
}
Tensor tanh(const Tensor& x) {
  return unary_float(x, "tanh", [](auto v) { return std::tanh(v); },
                     [](auto, auto y) { return 1 - y * y; });
}
Tensor relu(const Tensor& x) {
  return unary_float(x, "relu", [](auto v) { return v > 0 ? v : decltype(v)(0); },
                     [](auto v, auto) { return v > 0 ? 1 : 0; });
}
Tensor leaky_relu(const Tensor& x, double slope) {
  return unary_float(
      x, "leaky_relu", [slope](auto v) { return v > 0 ? v : decltype(v)(slope) * v; },
      [slope](auto v, auto) { return v > 0 ? 1.0 : slope; });
}
Tensor gelu(const Tensor& x) {
  return unary_float(
      x, "gelu",
      [](auto v) {
        using T = decltype(v);
        return T(0.5) * v * (1 + std::erf(v * T(M_SQRT1_2)));
      },
      [](auto v, auto) {
        using T = decltype(v);
        T cdf = T(0.5) * (1 + std::erf(v * T(M_SQRT1_2)));
        T pdf = std::exp(T(-0.5) * v * v) * T(0.3989422804014327);
        return cdf + v * pdf;
      });
}
Tensor silu(const Tensor& x) {
  return unary_float(
      x, "silu",
      [](auto v) { return v / (1 + std::exp(-v)); },
      [](auto v, auto) {
        using T = decltype(v);
        T s = T(1) / (1 + std::exp(-v));
        return s * (1 + v * (1 - s));
      });
}
Tensor clamp(const Tensor& x, double lo, double hi) {
  PUP_CHECK(lo <= hi, "clamp", "bounds: got lo ", lo, " > hi ", hi);
  return unary_float(
      x, "clamp",
      [lo, hi](auto v) {
        using T = decltype(v);
        return std::isnan(v) ? v : std::min(std::max(v, T(lo)), T(hi));
      },
      [lo, hi](auto v, auto) { return (v >= lo && v <= hi) ? 1 : 0; });
}
Tensor clamp_min(const Tensor& x, double lo) { return clamp(x, lo, INFINITY); }
Tensor clamp_max(const Tensor& x, double hi) { return clamp(x, -INFINITY, hi); }
Tensor sign(const Tensor& x) {
  return dispatch_arith(x.dtype(), "sign", [&](auto tag) {
    using T = decltype(tag);
    return map_unary<T, T>(x, x.dtype(), [](T v) -> T { return T(v > 0 ? 1 : (v < 0 ? -1 : 0)); });
  });
}

Tensor eq(const Tensor& a, const Tensor& b) { return compare(a, b, "eq", [](auto x, auto y) { return x == y; }); }
Tensor ne(const Tensor& a, const Tensor& b) { return compare(a, b, "ne", [](auto x, auto y) { return x != y; }); }
Tensor lt(const Tensor& a, const Tensor& b) { return compare(a, b, "lt", [](auto x, auto y) { return x < y; }); }
Tensor le(const Tensor& a, const Tensor& b) { return compare(a, b, "le", [](auto x, auto y) { return x <= y; }); }
Tensor gt(const Tensor& a, const Tensor& b) { return compare(a, b, "gt", [](auto x, auto y) { return x > y; }); }
Tensor ge(const Tensor& a, const Tensor& b) { return compare(a, b, "ge", [](auto x, auto y) { return x >= y; }); }
Tensor gt(const Tensor& a, double b) { return gt(a, like_scalar(a, b)); }
Tensor lt(const Tensor& a, double b) { return lt(a, like_scalar(a, b)); }

Tensor logical_not(const Tensor& m) {
  PUP_CHECK(m.dtype() == DType::Bool, "logical_not", "dtype: got ", dtype_name(m.dtype()),
            ", expected bool");
  return map_unary<uint8_t, uint8_t>(m, DType::Bool, [](uint8_t v) -> uint8_t { return v ? 0 : 1; });
}

Tensor isfinite(const Tensor& x) {
  return dispatch_float(x.dtype(), "isfinite", [&](auto tag) {
    using T = decltype(tag);
    return map_unary<uint8_t, T>(x, DType::Bool, [](T v) -> uint8_t { return std::isfinite(v); });
  });
}

Tensor where(const Tensor& cond, const Tensor& a, const Tensor& b) {
  PUP_CHECK(cond.dtype() == DType::Bool, "where", "condition dtype: got ", dtype_name(cond.dtype()),
            ", expected bool");
  check_same_dtype(a, b, "where");
  Tensor out = dispatch_bytes(a.dtype(), [&](auto tag) {
    using T = decltype(tag);
    return map_ternary<T, uint8_t, T, T>(cond, a, b, a.dtype(), "where",
                                         [](uint8_t c, T x, T y) { return c ? x : y; });
  });
  if (needs_grad({a, b})) {
    attach(out, "where", {a, b}, [cond](const Tensor& g) {
      Tensor z = zeros({}, g.dtype());
      return std::vector<Tensor>{where(cond, g, z), where(cond, z, g)};
    });
  }
  return out;
}

Tensor masked_fill(const Tensor& x, const Tensor& mask, double value) {
  return where(mask, full({}, value, x.dtype()), x);
}

}  // namespace pup
