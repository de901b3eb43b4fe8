#include <catch2/catch.hpp>

#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "core/ops/conv.h"
#include "core/pup.h"
#include "gradcheck.h"
#include "test_util.h"

using namespace pup;
using pup::test::max_abs_diff;
using pup::test::rand64;
using V = std::vector<Tensor>;
using A3 = std::array<int64_t, 3>;

namespace {

// Sizes of the trailing nd axes of s, padded in front with ones to three.
A3 sp3(const Shape& s, int nd) {
  A3 r{1, 1, 1};
  for (int a = 0; a < nd; ++a) r[3 - nd + a] = s[s.size() - nd + a];
  return r;
}
A3 arg3(int64_t v, int nd, int64_t fill) {
  A3 r{fill, fill, fill};
  for (int a = 3 - nd; a < 3; ++a) r[a] = v;
  return r;
}
A3 arg3(const SizeArgs& v, int nd, int64_t fill) {
  if (v.size() == 1) return arg3(v[0], nd, fill);
  A3 r{fill, fill, fill};
  for (int a = 0; a < nd; ++a) r[3 - nd + a] = v[a];
  return r;
}
Shape out_shape(int64_t n, int64_t c, const A3& sp, int nd) {
  Shape s{n, c};
  for (int a = 3 - nd; a < 3; ++a) s.push_back(sp[a]);
  return s;
}

// The definition, one output element at a time: the twin the im2col + GEMM path is checked against.
Tensor naive_conv(int nd, const Tensor& x, const Tensor& w, const Tensor& b, const SizeArgs& stride,
                  const SizeArgs& pad, const SizeArgs& dil, int64_t groups) {
  const auto xv = x.to_vector<double>(), wv = w.to_vector<double>();
  const auto bv = b.defined() ? b.to_vector<double>() : std::vector<double>();
  const int64_t N = x.size(0), Cin = x.size(1), Cout = w.size(0), Cig = Cin / groups,
                Cog = Cout / groups;
  const A3 in = sp3(x.shape(), nd), k = sp3(w.shape(), nd), s = arg3(stride, nd, 1),
           p = arg3(pad, nd, 0), d = arg3(dil, nd, 1);
  A3 o;
  for (int a = 0; a < 3; ++a) o[a] = (in[a] + 2 * p[a] - d[a] * (k[a] - 1) - 1) / s[a] + 1;
  std::vector<double> out(size_t(N * Cout * o[0] * o[1] * o[2]));
  size_t idx = 0;
  for (int64_t n = 0; n < N; ++n)
    for (int64_t co = 0; co < Cout; ++co)
      for (int64_t z = 0; z < o[0]; ++z)
        for (int64_t y = 0; y < o[1]; ++y)
          for (int64_t xx = 0; xx < o[2]; ++xx) {
            double acc = bv.empty() ? 0.0 : bv[co];
            const int64_t g = co / Cog;
            for (int64_t ci = 0; ci < Cig; ++ci)
              for (int64_t kz = 0; kz < k[0]; ++kz)
                for (int64_t ky = 0; ky < k[1]; ++ky)
                  for (int64_t kx = 0; kx < k[2]; ++kx) {
                    const int64_t iz = z * s[0] - p[0] + kz * d[0], iy = y * s[1] - p[1] + ky * d[1],
                                  ix = xx * s[2] - p[2] + kx * d[2];
                    if (iz < 0 || iz >= in[0] || iy < 0 || iy >= in[1] || ix < 0 || ix >= in[2])
                      continue;
                    const int64_t c = g * Cig + ci;
                    acc += xv[(((n * Cin + c) * in[0] + iz) * in[1] + iy) * in[2] + ix] *
                           wv[(((co * Cig + ci) * k[0] + kz) * k[1] + ky) * k[2] + kx];
                  }
            out[idx++] = acc;
          }
  return from_vector<double>(out, out_shape(N, Cout, o, nd), x.dtype());
}

// Transposed convolution as its definition: every input element scatters a scaled kernel.
Tensor naive_conv_transpose(int nd, const Tensor& x, const Tensor& w, const Tensor& b,
                            const SizeArgs& stride, const SizeArgs& pad, const SizeArgs& opad,
                            int64_t groups, const SizeArgs& dil) {
  const auto xv = x.to_vector<double>(), wv = w.to_vector<double>();
  const int64_t N = x.size(0), Cin = x.size(1), Cig = Cin / groups, Cog = w.size(1),
                Cout = Cog * groups;
  const A3 in = sp3(x.shape(), nd), k = sp3(w.shape(), nd), s = arg3(stride, nd, 1),
           p = arg3(pad, nd, 0), d = arg3(dil, nd, 1), op = arg3(opad, nd, 0);
  A3 o;
  for (int a = 0; a < 3; ++a) o[a] = (in[a] - 1) * s[a] - 2 * p[a] + d[a] * (k[a] - 1) + op[a] + 1;
  const int64_t L = o[0] * o[1] * o[2];
  std::vector<double> out(size_t(N * Cout * L), 0.0);
  if (b.defined()) {
    const auto bv = b.to_vector<double>();
    for (int64_t n = 0; n < N; ++n)
      for (int64_t c = 0; c < Cout; ++c)
        for (int64_t i = 0; i < L; ++i) out[(n * Cout + c) * L + i] = bv[c];
  }
  for (int64_t n = 0; n < N; ++n)
    for (int64_t ci = 0; ci < Cin; ++ci)
      for (int64_t z = 0; z < in[0]; ++z)
        for (int64_t y = 0; y < in[1]; ++y)
          for (int64_t xx = 0; xx < in[2]; ++xx) {
            const double v = xv[(((n * Cin + ci) * in[0] + z) * in[1] + y) * in[2] + xx];
            const int64_t g = ci / Cig;
            for (int64_t oc = 0; oc < Cog; ++oc)
              for (int64_t kz = 0; kz < k[0]; ++kz)
                for (int64_t ky = 0; ky < k[1]; ++ky)
                  for (int64_t kx = 0; kx < k[2]; ++kx) {
                    const int64_t oz = z * s[0] - p[0] + kz * d[0], oy = y * s[1] - p[1] + ky * d[1],
                                  ox = xx * s[2] - p[2] + kx * d[2];
                    if (oz < 0 || oz >= o[0] || oy < 0 || oy >= o[1] || ox < 0 || ox >= o[2])
                      continue;
                    out[((n * Cout + g * Cog + oc) * o[0] + oz) * o[1] * o[2] + oy * o[2] + ox] +=
                        v * wv[(((ci * Cog + oc) * k[0] + kz) * k[1] + ky) * k[2] + kx];
                  }
          }
  return from_vector<double>(out, out_shape(N, Cout, o, nd), x.dtype());
}


Tensor conv_nd(int nd, const Tensor& x, const Tensor& w, const Tensor& b, const SizeArgs& s,
               const SizeArgs& p, const SizeArgs& d, int64_t g) {
  if (nd == 1) return conv1d(x, w, b, s, p, d, g);
  if (nd == 2) return conv2d(x, w, b, s, p, d, g);
  return conv3d(x, w, b, s, p, d, g);
}
Tensor convt_nd(int nd, const Tensor& x, const Tensor& w, const Tensor& b, const SizeArgs& s,
                const SizeArgs& p, const SizeArgs& op, int64_t g, const SizeArgs& d) {
  if (nd == 1) return conv_transpose1d(x, w, b, s, p, op, g, d);
  if (nd == 2) return conv_transpose2d(x, w, b, s, p, op, g, d);
  return conv_transpose3d(x, w, b, s, p, op, g, d);
}

Tensor rnd(const Shape& s, uint64_t seed, DType t) {
  Generator g(seed);
  return uniform(s, -1, 1, g, t);
}

Shape with_sp(Shape lead, int nd, int64_t v) {
  for (int a = 0; a < nd; ++a) lead.push_back(v + a);  // unequal sizes catch swapped axes
  return lead;
}

}  // namespace

TEST_CASE("core.conv: conv2d hand-computed values") {
  Tensor x = reshape(arange(1, 17, 1, DType::F64), {1, 1, 4, 4});
  Tensor w = from_vector<double>({1, 2, 3, 4}, {1, 1, 2, 2});
  Tensor b = from_vector<double>({0.5}, {1});
  Tensor y = conv2d(x, w, b, {2});
  CHECK(y.shape() == Shape{1, 1, 2, 2});
  CHECK(y.to_vector<double>() == std::vector<double>{44.5, 64.5, 124.5, 144.5});
  // Zero padding: a 3x3 box filter over ones counts the in-bounds taps.
  Tensor ones3 = ones({1, 1, 3, 3}, DType::F64);
  Tensor box = ones({1, 1, 3, 3}, DType::F64);
  CHECK(conv2d(ones3, box, Tensor(), {1}, {1}).to_vector<double>() ==
        std::vector<double>{4, 6, 4, 6, 9, 6, 4, 6, 4});
  // Dilation 2 on a 5-wide row reads elements 0, 2, 4.
  Tensor r = reshape(arange(0, 5, 1, DType::F64), {1, 1, 5});
  Tensor w3 = from_vector<double>({1, 10, 100}, {1, 1, 3});
  CHECK(conv1d(r, w3, Tensor(), {1}, {0}, {2}).to_vector<double>() == std::vector<double>{420});
  // Groups: each output channel sees only its own input channel.
  Tensor x2 = from_vector<double>({1, 2, 3, 4}, {1, 2, 2});
  Tensor wg = from_vector<double>({2, 0, 0, 3}, {2, 1, 2});
  CHECK(conv1d(x2, wg, Tensor(), {1}, {0}, {1}, 2).to_vector<double>() ==
        std::vector<double>{2, 12});
  CHECK(conv1d(reshape(x2, {2, 2}), wg, Tensor(), {1}, {0}, {1}, 2).shape() == Shape{2, 1});
}

TEST_CASE("core.conv: conv1d/2d/3d match the direct convolution in f32 and f64") {
  struct Case {
    int nd;
    int64_t N, Cin, Cout, sp, k;
    SizeArgs s, p, d;
    int64_t g;
    bool bias;
  };
  const std::vector<Case> cases = {
      {1, 2, 4, 6, 9, 3, {1}, {0}, {1}, 1, true},   {1, 1, 4, 4, 11, 3, {2}, {2}, {2}, 2, false},
      {1, 3, 3, 5, 6, 1, {1}, {0}, {1}, 1, true},   {2, 2, 3, 4, 6, 3, {1}, {1}, {1}, 1, true},
      {2, 1, 4, 6, 7, 3, {2, 1}, {1, 0}, {1, 2}, 2, true},
      {2, 2, 6, 6, 5, 1, {1}, {0}, {1}, 3, false},  {2, 1, 2, 3, 8, 2, {3}, {1}, {1}, 1, true},
      {3, 1, 2, 3, 5, 3, {1}, {1}, {1}, 1, true},   {3, 2, 4, 4, 5, 2, {2, 1, 1}, {0, 1, 1}, {1, 1, 2}, 2, false},
      {3, 1, 3, 2, 4, 1, {1}, {0}, {1}, 1, true},
  };
  for (DType t : {DType::F64, DType::F32}) {
    uint64_t seed = 100;
    for (const Case& c : cases) {
      Shape ws{c.Cout, c.Cin / c.g};
      for (int a = 0; a < c.nd; ++a) ws.push_back(c.k + (c.k > 1 && a == c.nd - 1 ? -1 : 0));
      Tensor x = rnd(with_sp({c.N, c.Cin}, c.nd, c.sp), ++seed, t), w = rnd(ws, ++seed, t);
      Tensor b = c.bias ? rnd({c.Cout}, ++seed, t) : Tensor();
      Tensor y = conv_nd(c.nd, x, w, b, c.s, c.p, c.d, c.g);
      Tensor ref = naive_conv(c.nd, x, w, b, c.s, c.p, c.d, c.g);
      INFO("nd " << c.nd << " x " << shape_str(x.shape()) << " w " << shape_str(ws) << " "
                 << dtype_name(t));
      CHECK(y.dtype() == t);
      CHECK(max_abs_diff(y, ref) < (t == DType::F64 ? 1e-12 : 1e-5));
    }
  }
}

TEST_CASE("core.conv: conv_transpose matches the scatter definition") {
  Tensor x = from_vector<double>({1, 2, 3, 4}, {1, 1, 2, 2});
  Tensor w = ones({1, 1, 2, 2}, DType::F64);
  CHECK(conv_transpose2d(x, w).to_vector<double>() ==
        std::vector<double>{1, 3, 2, 4, 10, 6, 3, 7, 4});
  CHECK(conv_transpose2d(x, w, Tensor(), {2}).to_vector<double>() ==
        std::vector<double>{1, 1, 2, 2, 1, 1, 2, 2, 3, 3, 4, 4, 3, 3, 4, 4});
  CHECK(conv_transpose2d(rnd({1, 2, 4, 4}, 1, DType::F32), rnd({2, 3, 3, 3}, 2, DType::F32),
                         Tensor(), {2}, {1}, {1})
            .shape() == Shape{1, 3, 8, 8});
  struct Case {
    int nd;
    int64_t N, Cin, Cout, sp, k;
    SizeArgs s, p, op;
    int64_t g;
    SizeArgs d;
    bool bias;
  };
  const std::vector<Case> cases = {
      {1, 2, 4, 6, 5, 3, {2}, {1}, {1}, 2, {1}, true},
      {2, 1, 3, 2, 4, 4, {4}, {0}, {0}, 1, {1}, true},  // PartField's k4 s4 upsampler shape
      {2, 2, 4, 4, 3, 3, {2, 1}, {1, 0}, {1, 0}, 2, {1, 2}, false},
      {2, 1, 2, 3, 3, 3, {1}, {1}, {1}, 1, {2}, true},  // output_padding below dilation
      {2, 1, 2, 2, 4, 1, {1}, {0}, {0}, 1, {1}, false},  // 1x1: the direct GEMM path
      {3, 1, 2, 4, 3, 2, {2}, {0}, {1}, 2, {1}, true},
  };
  for (DType t : {DType::F64, DType::F32}) {
    uint64_t seed = 200;
    for (const Case& c : cases) {
      Shape ws{c.Cin, c.Cout / c.g};
      for (int a = 0; a < c.nd; ++a) ws.push_back(c.k);
      Tensor x = rnd(with_sp({c.N, c.Cin}, c.nd, c.sp), ++seed, t), w = rnd(ws, ++seed, t);
      Tensor b = c.bias ? rnd({c.Cout}, ++seed, t) : Tensor();
      Tensor y = convt_nd(c.nd, x, w, b, c.s, c.p, c.op, c.g, c.d);
      Tensor ref = naive_conv_transpose(c.nd, x, w, b, c.s, c.p, c.op, c.g, c.d);
      INFO("nd " << c.nd << " x " << shape_str(x.shape()) << " w " << shape_str(ws) << " "
                 << dtype_name(t));
      CHECK(max_abs_diff(y, ref) < (t == DType::F64 ? 1e-12 : 1e-5));
    }
  }
}

TEST_CASE("core.conv: conv_transpose2d is the adjoint of conv2d") {
  // <conv(x, w), y> = <x, conv_transpose(y, w)> with matching geometry.
  Tensor x = rnd({2, 4, 7, 6}, 31, DType::F64), w = rnd({6, 2, 3, 2}, 32, DType::F64);
  Tensor y = conv2d(x, w, Tensor(), {2, 1}, {1, 1}, {1, 2}, 2);
  Tensor c = rnd(y.shape(), 33, DType::F64);
  Tensor xt = conv_transpose2d(c, w, Tensor(), {2, 1}, {1, 1}, {0, 0}, 2, {1, 2});
  CHECK(xt.shape() == Shape{2, 4, 7, 6});
  CHECK(sum(mul(y, c)).item() == Approx(sum(mul(x, xt)).item()).epsilon(1e-12));
}

TEST_CASE("core.conv: gradient checks of conv1d/2d/3d") {
  Tensor x1 = rand64({2, 4, 7}, 1), w1 = rand64({6, 2, 3}, 2), b1 = rand64({6}, 3);
  CHECK_GRAD([](const V& v) { return conv1d(v[0], v[1], v[2], {2}, {1}, {1}, 2); }, {x1, w1, b1});
  CHECK_GRAD([](const V& v) { return conv1d(v[0], v[1], v[2], {1}, {2}, {2}); },
             {rand64({1, 3, 6}, 4), rand64({2, 3, 3}, 5), rand64({2}, 6)});
  // Non-contiguous input: stored channels-last and permuted inside.
  Tensor x2 = rand64({2, 5, 6, 2}, 7), w2 = rand64({3, 2, 3, 2}, 8), b2 = rand64({3}, 9);
  CHECK_GRAD(
      [](const V& v) {
        return conv2d(permute(v[0], {0, 3, 1, 2}), v[1], v[2], {2, 1}, {1, 0}, {1, 2});
      },
      {x2, w2, b2});
  // 1x1 grouped conv (direct GEMM path) and an unbatched 3x3 one with a transposed weight view.
  CHECK_GRAD([](const V& v) { return conv2d(v[0], v[1], v[2], {1}, {0}, {1}, 2); },
             {rand64({2, 4, 3, 3}, 10), rand64({6, 2, 1, 1}, 11), rand64({6}, 12)});
  CHECK_GRAD([](const V& v) { return conv2d(v[0], transpose(v[1], 2, 3), Tensor(), {1}, {1}); },
             {rand64({2, 4, 5}, 13), rand64({3, 2, 3, 3}, 14)});
  CHECK_GRAD([](const V& v) { return conv3d(v[0], v[1], v[2], {1, 2, 1}, {1}, {1}, 2); },
             {rand64({1, 2, 4, 4, 3}, 15), rand64({2, 1, 3, 3, 2}, 16), rand64({2}, 17)});
  CHECK_GRAD([](const V& v) { return conv3d(v[0], v[1], Tensor(), {2}, {0}, {1, 1, 2}); },
             {rand64({2, 2, 4, 3, 5}, 18), rand64({3, 2, 2, 2, 2}, 19)});
}

TEST_CASE("core.conv: gradient checks of conv_transpose1d/2d/3d") {
  CHECK_GRAD([](const V& v) { return conv_transpose2d(v[0], v[1], v[2], {2}, {1}, {1}, 2); },
             {rand64({2, 4, 3, 3}, 21), rand64({4, 3, 3, 3}, 22), rand64({6}, 23)});
  CHECK_GRAD(
      [](const V& v) { return conv_transpose2d(v[0], v[1], Tensor(), {1, 2}, {1, 0}, {0, 1}, 1, {2, 1}); },
      {rand64({1, 2, 3, 4}, 24), rand64({2, 2, 2, 3}, 25)});
  CHECK_GRAD([](const V& v) { return conv_transpose2d(v[0], v[1], v[2], {4}); },
             {rand64({1, 3, 2, 2}, 26), rand64({3, 2, 4, 4}, 27), rand64({2}, 28)});
  CHECK_GRAD(
      [](const V& v) { return conv_transpose1d(slice(v[0], 2, 0, 8, 2), v[1], v[2], {3}, {1}, {2}); },
      {rand64({2, 2, 8}, 29), rand64({2, 3, 3}, 30), rand64({3}, 31)});
  CHECK_GRAD([](const V& v) { return conv_transpose3d(v[0], v[1], v[2], {2}, {1}, {1}, 2); },
             {rand64({1, 2, 2, 3, 2}, 32), rand64({2, 1, 3, 2, 3}, 33), rand64({2}, 34)});
}

TEST_CASE("core.conv: results do not depend on the thread count") {
  Tensor x = rnd({2, 8, 12, 11, 10}, 41, DType::F32), w = rnd({16, 8, 3, 3, 3}, 42, DType::F32);
  Tensor b = rnd({16}, 43, DType::F32);
  x.requires_grad_();
  w.requires_grad_();
  auto run = [&](int threads) {
    omp_set_num_threads(threads);
    x.zero_grad();
    w.zero_grad();
    Tensor y = conv3d(x, w, b, {1}, {1});
    Generator g(3);
    Tensor c = uniform(y.shape(), -1, 1, g, DType::F32);
    sum(mul(y, c)).backward();
    return std::vector<std::vector<float>>{y.to_vector<float>(), x.grad().to_vector<float>(),
                                           w.grad().to_vector<float>()};
  };
  const int keep = omp_get_max_threads();
  auto one = run(1), two = run(2);
  omp_set_num_threads(keep);
  CHECK(one == two);
  // The im2col slabs and the GEMM agree with the definition on a problem big enough to be sliced.
  Tensor ref = naive_conv(3, x.detach(), w.detach(), b, {1}, {1}, {1}, 1);
  CHECK(max_abs_diff(conv3d(x.detach(), w.detach(), b, {1}, {1}), ref) < 1e-4);
}

TEST_CASE("core.conv: argument errors name the op and the mismatch") {
  Tensor x = zeros({1, 3, 5, 5}), w = zeros({4, 2, 3, 3});
  CHECK_THROWS_WITH(conv2d(x, w), Catch::Contains("[conv2d] input channels: got 3, expected 2"));
  CHECK_THROWS_WITH(conv2d(x, zeros({4, 3, 7, 7})), Catch::Contains("[conv2d] kernel size"));
  CHECK_THROWS_WITH(conv2d(x, zeros({4, 3, 3, 3}), zeros({3})), Catch::Contains("bias shape"));
  CHECK_THROWS_WITH(conv2d(x, zeros({4, 3, 3, 3}), Tensor(), {1, 1, 1}),
                    Catch::Contains("stride: got 3 values"));
  CHECK_THROWS_WITH(conv2d(x, zeros({4, 3, 3, 3}, DType::F64)), Catch::Contains("dtype mismatch"));
  CHECK_THROWS_WITH(conv_transpose2d(x, zeros({3, 2, 3, 3}), Tensor(), {2}, {0}, {2}),
                    Catch::Contains("output_padding"));
  CHECK_THROWS_WITH(max_pool2d(x, {3}, {1}, {2}), Catch::Contains("[max_pool2d] padding"));
  CHECK_THROWS_WITH(conv3d(zeros({5, 5}), w), Catch::Contains("[conv3d] input rank"));
}

TEST_CASE("core.pool: max_pool2d hand-computed values, ties and NaN") {
  Tensor x = from_vector<double>({1, 5, 2, 0,  //
                                  3, 4, 8, 7,  //
                                  0, 9, 1, 1,  //
                                  6, 2, 1, 1},
                                 {1, 1, 4, 4});
  auto [y, idx] = max_pool2d_with_indices(x, {2});
  CHECK(y.to_vector<double>() == std::vector<double>{5, 8, 9, 1});
  // The first maximum in scan order wins a tie (the all-ones bottom-right block -> index 10).
  CHECK(idx.to_vector<int64_t>() == std::vector<int64_t>{1, 6, 9, 10});
  Tensor xg = x.clone().requires_grad_();
  sum(max_pool2d(xg, {2})).backward();
  std::vector<double> g(16, 0.0);
  g[1] = g[6] = g[9] = g[10] = 1;
  CHECK(xg.grad().to_vector<double>() == g);
  // Padding never wins, even against negative values; stride 1 with padding 1 keeps the size.
  Tensor neg = from_vector<double>({-3, -1, -2, -4}, {1, 2, 2});
  CHECK(max_pool2d(neg, {3}, {1}, {1}).to_vector<double>() ==
        std::vector<double>{-1, -1, -1, -1});
  // ceil_mode keeps the partial window at the end: 5 -> 3 instead of 2.
  Tensor r = reshape(arange(0, 25, 1, DType::F64), {1, 1, 5, 5});
  CHECK(max_pool2d(r, {2}, {2}, {0}, {1}, true).to_vector<double>() ==
        std::vector<double>{6, 8, 9, 16, 18, 19, 21, 23, 24});
  CHECK(max_pool2d(r, {2}, {2}).shape() == Shape{1, 1, 2, 2});
  // Dilation 2: the 2x2 taps are (0,0),(0,2),(2,0),(2,2).
  CHECK(max_pool2d(r, {2}, {1}, {0}, {2}).at({0, 0, 0, 0}) == 12);
  Tensor nanx = from_vector<double>({1, std::nan(""), 3, 2}, {1, 1, 2, 2});
  CHECK(std::isnan(max_pool2d(nanx, {2}).item()));
}

TEST_CASE("core.pool: avg_pool2d padding, count_include_pad, ceil_mode, divisor_override") {
  Tensor x = ones({1, 1, 3, 3}, DType::F64);
  auto v = avg_pool2d(x, {3}, {1}, {1}).to_vector<double>();
  std::vector<double> expect = {4. / 9, 6. / 9, 4. / 9, 6. / 9, 1, 6. / 9, 4. / 9, 6. / 9, 4. / 9};
  for (size_t i = 0; i < v.size(); ++i) CHECK(v[i] == Approx(expect[i]));
  CHECK(avg_pool2d(x, {3}, {1}, {1}, false, false).to_vector<double>() ==
        std::vector<double>(9, 1.0));
  CHECK(avg_pool2d(x, {3}, {1}, {1}, false, true, 2).at({0, 0, 1, 1}) == 4.5);
  // The ceil-mode overhang is not counted even with count_include_pad: the last window of a
  // 3-wide axis with k=2, s=2 averages one element over a divisor of 1. With padding 1 every
  // window counts its padded cells (divisor 4).
  Tensor r = reshape(arange(0, 9, 1, DType::F64), {1, 1, 3, 3});
  CHECK(avg_pool2d(r, {2}, {2}, {0}, true).to_vector<double>() ==
        std::vector<double>{2, 3.5, 6.5, 8});
  CHECK(avg_pool2d(r, {2}, {2}, {1}, true).to_vector<double>() ==
        std::vector<double>{0, 0.75, 2.25, 6});
  // Without padding, average pooling is a depthwise conv with a constant kernel.
  Tensor z = rnd({2, 3, 7, 6}, 51, DType::F64);
  Tensor box = full({3, 1, 3, 2}, 1.0 / 6, DType::F64);
  CHECK(max_abs_diff(avg_pool2d(z, {3, 2}, {2, 2}), conv2d(z, box, Tensor(), {2, 2}, {0}, {1}, 3)) <
        1e-14);
}

TEST_CASE("core.pool: gradient checks of max and average pooling") {
  // Uniform draws have no ties, so max pooling is differentiable at these points.
  CHECK_GRAD([](const V& v) { return max_pool2d(v[0], {3}, {2}, {1}); }, {rand64({2, 2, 5, 6}, 61)});
  CHECK_GRAD([](const V& v) { return max_pool2d(permute(v[0], {0, 3, 1, 2}), {2, 3}, {1, 2}, {1, 1}, {2, 1}, true); },
             {rand64({1, 6, 7, 2}, 62)});
  CHECK_GRAD([](const V& v) { return max_pool3d(v[0], {2}, {2}, {1}); }, {rand64({1, 2, 3, 4, 5}, 63)});
  CHECK_GRAD([](const V& v) { return avg_pool2d(v[0], {3}, {2}, {1}); }, {rand64({2, 2, 5, 6}, 64)});
  CHECK_GRAD([](const V& v) { return avg_pool2d(v[0], {2, 3}, {2, 1}, {1, 1}, true, false); },
             {rand64({1, 2, 5, 4}, 65)});
  CHECK_GRAD([](const V& v) { return avg_pool3d(v[0], {2, 3, 2}, {1, 2, 2}, {1, 1, 0}, true); },
             {rand64({3, 3, 4, 5}, 66)});
}
