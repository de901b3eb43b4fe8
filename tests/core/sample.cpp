#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cmath>

#include "core/ops/sample.h"
#include "core/pup.h"
#include "gradcheck.h"
#include "test_util.h"

using namespace pup;
using pup::test::max_abs_diff;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {

Tensor rnd(const Shape& s, uint64_t seed, double lo, double hi, DType t = DType::F64) {
  Generator g(seed);
  return uniform(s, lo, hi, g, t);
}


// Folding by the period, a different route to torch's reflect-then-clip.
double fold(double x, int64_t size, bool align) {
  if (align) {
    if (size == 1) return 0;
    const double period = 2.0 * double(size - 1);
    double m = std::fmod(std::abs(x), period);
    if (m > double(size - 1)) m = period - m;
    return m;
  }
  const double period = 2.0 * double(size);
  double m = std::fmod(std::abs(x + 0.5), period);
  if (m > double(size)) m = period - m;
  return std::clamp(m - 0.5, 0.0, double(size - 1));
}

double source(double g, int64_t size, GridPadding pad, bool align) {
  double x = align ? (g + 1) * 0.5 * double(size - 1) : ((g + 1) * double(size) - 1) * 0.5;
  if (pad == GridPadding::Border) x = std::clamp(x, 0.0, double(size - 1));
  if (pad == GridPadding::Reflection) x = fold(x, size, align);
  return x;
}

double tent(double d) { return std::max(0.0, 1.0 - std::abs(d)); }

// Nearest with ties to even, written without nearbyint.
int64_t round_half_even(double x) {
  double r = std::floor(x + 0.5);
  if (r - x == 0.5 && std::fmod(r, 2.0) != 0) r -= 1;
  return int64_t(r);
}

// The twin of grid_sample: bilinear as a sum of tent functions over every pixel (zero outside
// comes for free), nearest as an explicit pixel lookup. 4-D input is handled as D = 1.
Tensor naive_grid_sample(const Tensor& input, const Tensor& grid, GridSampleMode mode,
                         GridPadding pad, bool align) {
  const bool is3 = input.dim() == 5;
  const int64_t N = input.size(0), C = input.size(1), D = is3 ? input.size(2) : 1,
                H = input.size(-2), W = input.size(-1);
  const int64_t Do = is3 ? grid.size(1) : 1, Ho = grid.size(-3), Wo = grid.size(-2);
  const int nd = is3 ? 3 : 2;
  const auto in = input.to_vector<double>(), gr = grid.to_vector<double>();
  std::vector<double> out;
  for (int64_t n = 0; n < N; ++n)
    for (int64_t c = 0; c < C; ++c)
      for (int64_t p = 0; p < Do * Ho * Wo; ++p) {
        const double* g = &gr[size_t((n * Do * Ho * Wo + p) * nd)];
        const double sx = source(g[0], W, pad, align), sy = source(g[1], H, pad, align);
        const double sz = is3 ? source(g[2], D, pad, align) : 0.0;
        const double* plane = &in[size_t((n * C + c) * D * H * W)];
        double acc = 0;
        if (mode == GridSampleMode::Nearest) {
          const int64_t ix = round_half_even(sx), iy = round_half_even(sy), iz = round_half_even(sz);
          if (ix >= 0 && ix < W && iy >= 0 && iy < H && iz >= 0 && iz < D)
            acc = plane[(iz * H + iy) * W + ix];
        } else {
          for (int64_t z = 0; z < D; ++z)
            for (int64_t y = 0; y < H; ++y)
              for (int64_t x = 0; x < W; ++x)
                acc += plane[(z * H + y) * W + x] * tent(sx - double(x)) * tent(sy - double(y)) *
                       (is3 ? tent(sz - double(z)) : 1.0);
        }
        out.push_back(acc);
      }
  Shape os{N, C};
  if (is3) os.push_back(Do);
  os.push_back(Ho);
  os.push_back(Wo);
  return from_vector<double>(out, os);
}

// The twin of linear interpolate: torch's source index, clamped to the input, read through tents.
Tensor naive_linear(const Tensor& x, const Shape& size, bool align) {
  const int nd = int(x.dim()) - 2;
  std::array<int64_t, 3> in{1, 1, 1}, out{1, 1, 1};
  for (int a = 0; a < nd; ++a) {
    in[3 - nd + a] = x.size(2 + a);
    out[3 - nd + a] = size[a];
  }
  auto src = [&](int a, int64_t o) {
    if (in[a] == out[a]) return double(o);
    double s = align ? (out[a] > 1 ? double(o) * double(in[a] - 1) / double(out[a] - 1) : 0.0)
                     : (double(o) + 0.5) * double(in[a]) / double(out[a]) - 0.5;
    return std::clamp(s, 0.0, double(in[a] - 1));
  };
  const auto xv = x.to_vector<double>();
  const int64_t planes = x.size(0) * x.size(1), Lin = in[0] * in[1] * in[2];
  std::vector<double> res;
  for (int64_t p = 0; p < planes; ++p)
    for (int64_t od = 0; od < out[0]; ++od)
      for (int64_t oh = 0; oh < out[1]; ++oh)
        for (int64_t ow = 0; ow < out[2]; ++ow) {
          double acc = 0;
          for (int64_t d = 0; d < in[0]; ++d)
            for (int64_t h = 0; h < in[1]; ++h)
              for (int64_t w = 0; w < in[2]; ++w)
                acc += xv[size_t(p * Lin + (d * in[1] + h) * in[2] + w)] *
                       tent(src(0, od) - double(d)) * tent(src(1, oh) - double(h)) *
                       tent(src(2, ow) - double(w));
          res.push_back(acc);
        }
  Shape os{x.size(0), x.size(1)};
  for (int a = 0; a < nd; ++a) os.push_back(size[a]);
  return from_vector<double>(res, os);
}

const GridPadding kPads[] = {GridPadding::Zeros, GridPadding::Border, GridPadding::Reflection};
const GridSampleMode kModes[] = {GridSampleMode::Bilinear, GridSampleMode::Nearest};

}  // namespace

TEST_CASE("core.sample: grid_sample at pixel centres returns the pixels") {
  const int64_t H = 3, W = 4;
  Tensor x = reshape(arange(0, 12, 1, DType::F64), {1, 1, H, W});
  for (bool align : {true, false}) {
    std::vector<double> g;
    for (int64_t i = 0; i < H; ++i)
      for (int64_t j = 0; j < W; ++j) {
        g.push_back(align ? -1 + 2.0 * double(j) / double(W - 1) : -1 + (2.0 * double(j) + 1) / double(W));
        g.push_back(align ? -1 + 2.0 * double(i) / double(H - 1) : -1 + (2.0 * double(i) + 1) / double(H));
      }
    Tensor grid = from_vector<double>(g, {1, H, W, 2});
    for (GridSampleMode m : kModes)
      for (GridPadding p : kPads) {
        auto v = grid_sample(x, grid, m, p, align).to_vector<double>();
        for (int64_t i = 0; i < H * W; ++i) CHECK(v[i] == Approx(double(i)).margin(1e-12));
      }
  }
}

TEST_CASE("core.sample: grid_sample hand-computed bilinear, padding and nearest values") {
  Tensor x = from_vector<double>({1, 2, 3, 4}, {1, 1, 2, 2});
  auto at = [&](double gx, double gy, GridSampleMode m, GridPadding p, bool align) {
    return grid_sample(x, from_vector<double>({gx, gy}, {1, 1, 1, 2}), m, p, align).item();
  };
  const auto B = GridSampleMode::Bilinear, Nn = GridSampleMode::Nearest;
  const auto Z = GridPadding::Zeros, Bo = GridPadding::Border, R = GridPadding::Reflection;
  CHECK(at(0, 0, B, Z, true) == 2.5);
  CHECK(at(0.5, -1, B, Z, true) == 1.75);  // x index 0.75 on the top row
  CHECK(at(0, 0, B, Z, false) == 2.5);
  // align_corners=false: -1 is the outer edge of pixel 0, index -0.5, half of it outside.
  CHECK(at(-1, -0.5, B, Z, false) == 0.5);
  CHECK(at(-1, -0.5, B, Bo, false) == 1);
  // Far outside: zeros reads nothing, border clamps to the nearest edge pixel.
  CHECK(at(-3, 5, B, Z, true) == 0);
  CHECK(at(-3, 5, B, Bo, true) == 3);
  CHECK(at(7, 0, B, Bo, true) == 3);  // right column, half-way down: (2 + 4) / 2
  // Reflection, align_corners=true: index 1.5 on a 2-wide axis folds back to 0.5.
  CHECK(at(2, -1, B, R, true) == 1.5);
  // Reflection, align_corners=false: index 2 reflects about the edge 1.5 to 1, then clips.
  CHECK(at(1.5, -0.5, B, R, false) == 2);
  // Nearest rounds half to even: index 0.5 -> 0, and (align false) x=0 is index 0.5 too.
  CHECK(at(0, -1, Nn, Z, true) == 1);
  Tensor row = reshape(arange(1, 5, 1, DType::F64), {1, 1, 1, 4});
  auto near_x = [&](double gx) {
    return grid_sample(row, from_vector<double>({gx, 0}, {1, 1, 1, 2}), Nn, Z, false).item();
  };
  CHECK(near_x(-0.5) == 1);   // index 0.5
  CHECK(near_x(0.0) == 3);    // index 1.5
  CHECK(near_x(-1.2) == 0);   // index -0.9 rounds to -1: outside
  CHECK(near_x(-0.95) == 1);  // index -0.4 rounds to 0
}

TEST_CASE("core.sample: grid_sample 3-D reads x, y, z as W, H, D") {
  // value = 100 d + 10 h + w is linear, so trilinear sampling reproduces it at any inside point.
  const int64_t D = 2, H = 3, W = 4;
  std::vector<double> v;
  for (int64_t d = 0; d < D; ++d)
    for (int64_t h = 0; h < H; ++h)
      for (int64_t w = 0; w < W; ++w) v.push_back(double(100 * d + 10 * h + w));
  Tensor x = from_vector<double>(v, {1, 1, D, H, W});
  Tensor grid = rnd({1, 2, 3, 4, 3}, 5, -1, 1);
  Tensor y = grid_sample(x, grid, GridSampleMode::Bilinear, GridPadding::Zeros, true);
  auto gv = grid.to_vector<double>(), yv = y.to_vector<double>();
  for (size_t p = 0; p < yv.size(); ++p) {
    const double sw = (gv[3 * p] + 1) / 2 * (W - 1), sh = (gv[3 * p + 1] + 1) / 2 * (H - 1),
                 sd = (gv[3 * p + 2] + 1) / 2 * (D - 1);
    CHECK(yv[p] == Approx(100 * sd + 10 * sh + sw).epsilon(1e-12));
  }
  // Exact corner: x=1 (w=3), y=0 (h=1), z=1 (d=1).
  CHECK(grid_sample(x, from_vector<double>({1, 0, 1}, {1, 1, 1, 1, 3}), GridSampleMode::Nearest,
                    GridPadding::Zeros, true)
            .item() == 113);
}

TEST_CASE("core.sample: grid_sample matches the tent-function twin in every mode") {
  for (DType t : {DType::F64, DType::F32}) {
    Tensor x2 = rnd({2, 3, 4, 5}, 11, -1, 1, t), g2 = rnd({2, 3, 4, 2}, 12, -1.6, 1.6, t);
    Tensor x3 = rnd({2, 2, 3, 4, 5}, 13, -1, 1, t), g3 = rnd({2, 2, 3, 2, 3}, 14, -1.6, 1.6, t);
    for (GridSampleMode m : kModes)
      for (GridPadding p : kPads)
        for (bool align : {true, false}) {
          INFO("mode " << int(m) << " padding " << int(p) << " align " << align << " "
                       << dtype_name(t));
          const double tol = t == DType::F64 ? 1e-12 : 1e-5;
          Tensor y2 = grid_sample(x2, g2, m, p, align);
          CHECK(y2.dtype() == t);
          CHECK(max_abs_diff(y2, naive_grid_sample(x2, g2, m, p, align)) < tol);
          CHECK(max_abs_diff(grid_sample(x3, g3, m, p, align), naive_grid_sample(x3, g3, m, p, align)) <
                tol);
        }
  }
}

TEST_CASE("core.sample: gradient checks of grid_sample w.r.t. input and grid") {
  // Uniform draws stay off the kinks (integer indices, clip and fold points) almost surely.
  for (GridSampleMode m : kModes)
    for (GridPadding p : kPads)
      for (bool align : {true, false}) {
        INFO("mode " << int(m) << " padding " << int(p) << " align " << align);
        Tensor x2 = rand64({2, 2, 3, 4}, 21), g2 = rand64({2, 3, 2, 2}, 22, -1.3, 1.3);
        CHECK_GRAD([=](const V& v) { return grid_sample(v[0], v[1], m, p, align); }, {x2, g2});
        // A channels-last grid read through a permuted view.
        Tensor x3 = rand64({1, 2, 2, 3, 3}, 23), g3 = rand64({1, 3, 2, 2, 2}, 24, -1.3, 1.3);
        CHECK_GRAD(
            [=](const V& v) { return grid_sample(v[0], permute(v[1], {0, 2, 3, 4, 1}), m, p, align); },
            {x3, g3});
      }
  // Nearest has exactly zero gradient w.r.t. the grid.
  Tensor g = rand64({1, 2, 2, 2}, 25);
  sum(grid_sample(rand64({1, 1, 3, 3}, 26, -1, 1, false), g, GridSampleMode::Nearest)).backward();
  CHECK(g.grad().to_vector<double>() == std::vector<double>(8, 0.0));
}

TEST_CASE("core.sample: grid_sample argument errors") {
  Tensor x = zeros({1, 2, 3, 3});
  CHECK_THROWS_WITH(grid_sample(x, zeros({1, 2, 2, 3})), Catch::Contains("[grid_sample] grid shape"));
  CHECK_THROWS_WITH(grid_sample(x, zeros({2, 2, 2, 2})), Catch::Contains("batch: got grid 2, expected 1"));
  CHECK_THROWS_WITH(grid_sample(x, zeros({1, 2, 2, 2}, DType::F64)), Catch::Contains("dtype mismatch"));
}

TEST_CASE("core.sample: nearest interpolation hand-computed values") {
  Tensor x = from_vector<double>({1, 2, 3, 4}, {1, 1, 2, 2});
  CHECK(upsample_nearest(x, 2).to_vector<double>() ==
        std::vector<double>{1, 1, 2, 2, 1, 1, 2, 2, 3, 3, 4, 4, 3, 3, 4, 4});
  Tensor c = from_vector<double>({1, 2, 3, 4, 5, 6, 7, 8}, {1, 1, 2, 2, 2});
  Tensor u = upsample_nearest(c, 2);
  CHECK(u.shape() == Shape{1, 1, 4, 4, 4});
  for (int64_t d = 0; d < 4; ++d)
    for (int64_t h = 0; h < 4; ++h)
      for (int64_t w = 0; w < 4; ++w)
        CHECK(u.at({0, 0, d, h, w}) == c.at({0, 0, d / 2, h / 2, w / 2}));
  Tensor r = from_vector<double>({10, 20, 30}, {1, 1, 3});
  CHECK(interpolate(r, {5}).to_vector<double>() == std::vector<double>{10, 10, 20, 20, 30});
  CHECK(interpolate(r, {5}, InterpMode::NearestExact).to_vector<double>() ==
        std::vector<double>{10, 10, 20, 30, 30});
  Tensor r5 = from_vector<double>({0, 1, 2, 3, 4}, {1, 1, 5});
  CHECK(interpolate(r5, {3}).to_vector<double>() == std::vector<double>{0, 1, 3});
  CHECK(interpolate(r5, {3}, InterpMode::NearestExact).to_vector<double>() ==
        std::vector<double>{0, 2, 4});
  CHECK(interpolate_scale(x, {1.0, 3.0}).shape() == Shape{1, 1, 2, 6});
}

TEST_CASE("core.sample: linear interpolation hand values and the tent twin") {
  Tensor x = from_vector<double>({1, 2, 3, 4}, {1, 1, 2, 2});
  CHECK(interpolate(x, {4}, InterpMode::Linear, false).to_vector<double>() ==
        std::vector<double>{1, 1.25, 1.75, 2, 1.5, 1.75, 2.25, 2.5, 2.5, 2.75, 3.25, 3.5, 3, 3.25,
                            3.75, 4});
  auto a = interpolate(x, {4}, InterpMode::Linear, true).to_vector<double>();
  for (int64_t i = 0; i < 4; ++i)
    for (int64_t j = 0; j < 4; ++j) CHECK(a[i * 4 + j] == Approx(1 + j / 3.0 + 2 * i / 3.0));
  // A scale factor sets the ratio to 1/scale, not in/out: 3 * 1.7 -> 5 outputs at ratio 1/1.7.
  Tensor r = from_vector<double>({0, 10, 20}, {1, 1, 3});
  auto s = interpolate_scale(r, {1.7}, InterpMode::Linear).to_vector<double>();
  REQUIRE(s.size() == 5);
  for (int64_t o = 0; o < 5; ++o)
    CHECK(s[o] == Approx(10 * std::clamp((o + 0.5) / 1.7 - 0.5, 0.0, 2.0)));
  CHECK(interpolate(r, {5}, InterpMode::Linear).at({0, 0, 1}) == Approx(10 * (1.5 * 0.6 - 0.5)));
  for (bool align : {true, false}) {
    Tensor x1 = rnd({2, 2, 5}, 31, -1, 1), x2 = rnd({1, 3, 4, 3}, 32, -1, 1),
           x3 = rnd({1, 2, 3, 2, 4}, 33, -1, 1);
    CHECK(max_abs_diff(interpolate(x1, {8}, InterpMode::Linear, align), naive_linear(x1, {8}, align)) < 1e-12);
    CHECK(max_abs_diff(interpolate(x1, {3}, InterpMode::Linear, align), naive_linear(x1, {3}, align)) < 1e-12);
    CHECK(max_abs_diff(interpolate(x2, {7, 3}, InterpMode::Linear, align),
                       naive_linear(x2, {7, 3}, align)) < 1e-12);
    CHECK(max_abs_diff(interpolate(x3, {5, 1, 6}, InterpMode::Linear, align),
                       naive_linear(x3, {5, 1, 6}, align)) < 1e-12);
    Tensor f = x3.to(DType::F32);
    CHECK(max_abs_diff(interpolate(f, {5, 4, 6}, InterpMode::Linear, align),
                       naive_linear(x3, {5, 4, 6}, align)) < 1e-5);
  }
  CHECK_THROWS_WITH(interpolate(x, {4}, InterpMode::Nearest, true),
                    Catch::Contains("[interpolate] align_corners"));
  CHECK_THROWS_WITH(interpolate(x, {4, 4, 4}), Catch::Contains("size: got 3 values"));
}

TEST_CASE("core.sample: gradient checks of interpolate") {
  Tensor x1 = rand64({2, 2, 4}, 41), x2 = rand64({1, 2, 3, 4}, 42), x3 = rand64({1, 2, 2, 3, 2}, 43);
  CHECK_GRAD([](const V& v) { return upsample_nearest(v[0], 2); }, {x2});
  CHECK_GRAD([](const V& v) { return upsample_nearest(v[0], 2); }, {x3});
  CHECK_GRAD([](const V& v) { return interpolate(v[0], {5, 7}); }, {x2});
  CHECK_GRAD([](const V& v) { return interpolate(v[0], {3, 4, 3}, InterpMode::NearestExact); }, {x3});
  for (bool align : {true, false}) {
    CHECK_GRAD([=](const V& v) { return interpolate(v[0], {7}, InterpMode::Linear, align); }, {x1});
    CHECK_GRAD([=](const V& v) { return interpolate(transpose(v[0], 2, 3), {5, 2}, InterpMode::Linear, align); },
               {x2});
    CHECK_GRAD([=](const V& v) { return interpolate(v[0], {3, 5, 4}, InterpMode::Linear, align); }, {x3});
    CHECK_GRAD([=](const V& v) { return interpolate_scale(v[0], {1.5, 2.5}, InterpMode::Linear, align); },
               {x2});
  }
}
