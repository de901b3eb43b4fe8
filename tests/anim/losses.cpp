// The data terms of spec 5.4: values against hand-computed numbers, naive loops and the
// animation_small fixture; gradients against finite differences in f64.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "anim/camera.h"
#include "anim/losses.h"
#include "anim_test_util.h"
#include "core/pup.h"
#include "gradcheck.h"

using namespace pup;
using namespace pup::anim;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {

Tensor binary_mask(const Shape& s, uint64_t seed, double p_on = 0.5) {
  return gt(rand64(s, seed, 0, 1, false), 1 - p_on).to(DType::F64);
}

// The flow term written the slow way, pixel by pixel.
double flow_naive(const Tensor& screen, const Tensor& faces, const Tensor& p2f, const Tensor& bary, const Tensor& gt,
                  const Tensor& mask) {
  const int64_t T = screen.size(0), H = p2f.size(1), W = p2f.size(2);
  double total = 0, msum = 0;
  for (int64_t t = 0; t + 1 < T; ++t)
    for (int64_t y = 0; y < H; ++y)
      for (int64_t x = 0; x < W; ++x) {
        const int64_t f = int64_t(p2f.at({t, y, x}));
        double pred[2] = {0, 0};
        if (f >= 0)
          for (int64_t k = 0; k < 3; ++k) {
            const int64_t v = int64_t(faces.at({f, k}));
            for (int64_t c = 0; c < 2; ++c)
              pred[c] += bary.at({t, y, x, k}) * (screen.at({t + 1, v, c}) - screen.at({t, v, c}));
          }
        const double m = mask.at({t + 1, y, x});
        const double dx = (pred[0] - gt.at({t, y, x, 0})) * m, dy = (pred[1] - gt.at({t, y, x, 1})) * m;
        total += std::sqrt(dx * dx + dy * dy + 1e-6);
        msum += m;
      }
  return total / msum;
}

struct FlowCase {
  Tensor faces, p2f, gt, mask;
};
FlowCase flow_case(int64_t T, int64_t V, int64_t H, int64_t W) {
  FlowCase c;
  Generator g(5);
  c.faces = from_vector<int64_t>({0, 1, 2, 1, 2 % V, 3 % V, 2, 3 % V, 4 % V}, {3, 3});
  // Faces 0..2 or background (-1).
  c.p2f = sub(uniform({T, H, W}, 0, 3.999, g, DType::F64).to(DType::I64), from_vector<int64_t>({1}, {1}));
  c.gt = rand64({T - 1, H, W, 2}, 6, -2, 2, false);
  c.mask = binary_mask({T, H, W}, 7, 0.7);
  (void)V;
  return c;
}

}  // namespace

TEST_CASE("anim.losses: mask BCE values follow torch (log clamped at -100)") {
  Tensor a = from_vector<double>({0.2, 0.9, 0.0, 1.0, 1.0}, {5});
  Tensor m = from_vector<double>({0, 1, 1, 1, 0}, {5});
  const double expect = (-std::log(0.8) - std::log(0.9) + 100 + 0 + 100) / 5;
  CHECK(mask_bce(a, m).item() == Approx(expect).epsilon(1e-12));
  CHECK(mask_bce(a.to(DType::F32), m.to(DType::F32)).item() == Approx(expect).epsilon(1e-6));
  // Soft targets weight both logs.
  Tensor s = mask_bce(from_vector<double>({0.3}, {1}), from_vector<double>({0.25}, {1}));
  CHECK(s.item() == Approx(-(0.25 * std::log(0.3) + 0.75 * std::log(0.7))).epsilon(1e-12));
  // Saturated inputs pass no gradient (the rendered alpha's own derivative is 0 there).
  Tensor sat = from_vector<double>({1.0, 0.0, 0.5}, {3}).requires_grad_();
  mask_bce(sat, from_vector<double>({0, 1, 0}, {3})).backward();
  auto g = sat.grad().to_vector<double>();
  CHECK(g[0] == 0);
  CHECK(g[1] == 0);
  CHECK(g[2] == Approx(0.5 / 0.25 / 3).epsilon(1e-12));
  CHECK_THROWS(mask_bce(a, from_vector<double>({0, 1}, {2})));
}

TEST_CASE("anim.losses: mask BCE gradient") {
  Tensor m = rand64({3, 4}, 12, 0, 1, false);
  // Built transposed and flipped back inside: a non-contiguous input.
  Tensor a = rand64({4, 3}, 11, 0.05, 0.95);
  CHECK_GRAD([&](const V& x) { return mask_bce(t(x[0]), m); }, {a});
  Tensor b = rand64({3, 4}, 13, 0.05, 0.95);
  CHECK_GRAD([&](const V& x) { return mask_bce(x[0], binary_mask({3, 4}, 14)); }, {b});
}

TEST_CASE("anim.losses: masked RGB value and gradient") {
  Tensor x = rand64({2, 3, 4, 3}, 21, 0, 1), y = rand64({2, 3, 4, 3}, 22, 0, 1, false);
  Tensor m = binary_mask({2, 3, 4}, 23);
  Tensor mm = unsqueeze(m, -1);
  const double expect = sum(square(mul(mm, sub(x, y)))).item() / (3 * sum(m).item());
  CHECK(masked_rgb_loss(x, y, m).item() == Approx(expect).epsilon(1e-12));
  // Soft masks enter squared in the numerator and linearly in the denominator.
  Tensor ms = rand64({2, 3, 4}, 24, 0, 1, false);
  const double es = sum(square(mul(unsqueeze(ms, -1), sub(x, y)))).item() / (3 * sum(ms).item());
  CHECK(masked_rgb_loss(x, y, ms).item() == Approx(es).epsilon(1e-12));
  CHECK(masked_rgb_loss(x, y, zeros({2, 3, 4}, DType::F64)).item() == 0);
  CHECK_GRAD([&](const V& v) { return masked_rgb_loss(v[0], y, ms); }, {x});
  Tensor xt = rand64({2, 4, 3, 3}, 25, 0, 1);
  CHECK_GRAD([&](const V& v) { return masked_rgb_loss(transpose(v[0], 1, 2), y, m); }, {xt});
}

TEST_CASE("anim.losses: depth percentiles and loss") {
  // 1..100 plus values the reference treats as invalid.
  std::vector<double> d;
  for (int i = 1; i <= 100; ++i) d.push_back(i);
  d.insert(d.end(), {-1.0, 0.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()});
  DepthRange r = depth_range(from_vector<double>(d, {int64_t(d.size())}));
  CHECK(r.lo == Approx(1.99).epsilon(1e-12));   // torch.quantile(0.01): position 0.99
  CHECK(r.hi == Approx(99.01).epsilon(1e-12));  // position 98.01
  DepthRange none = depth_range(full({3}, -1.0, DType::F64));
  CHECK(none.lo == 0);
  CHECK(none.hi == 0);

  const int64_t T = 2, H = 3, W = 4;
  Tensor z = rand64({T, H, W}, 31, 1.6, 2.4), mono = rand64({T, H, W}, 32, 0.1, 0.9, false);
  Tensor m = binary_mask({T, H, W}, 33, 0.8);
  // A background pixel of the zbuf: never compared.
  z.data<double>()[3] = -1;
  DepthRange zr{1.5, 2.3}, mr{0.2, 1.0};
  // Naive: normalise, invert the mono one, keep in-range masked pixels.
  double num = 0, cnt = 0;
  auto zv = z.to_vector<double>(), mv = mono.to_vector<double>(), kv = m.to_vector<double>();
  for (size_t i = 0; i < zv.size(); ++i) {
    if (kv[i] <= 0.5 || zv[i] == -1) continue;
    const double a = (zv[i] - zr.lo) / (zr.hi - zr.lo), b = 1 - (mv[i] - mr.lo) / (mr.hi - mr.lo);
    if (a < 0 || a > 1 || b < 0 || b > 1) continue;
    num += (a - b) * (a - b);
    cnt += 1;
  }
  REQUIRE(cnt > 3);
  CHECK(depth_loss(z, mono, m, zr, mr).item() == Approx(num / cnt).epsilon(1e-12));
  CHECK(depth_loss(z, mono, zeros({T, H, W}, DType::F64), zr, mr).item() == 0);
  // Pixels far from the [0, 1] cut-offs, so the finite differences keep the same pixel set.
  Tensor zc = rand64({T, H, W}, 34, 1.7, 2.1), mc = rand64({T, H, W}, 35, 0.35, 0.85, false);
  CHECK_GRAD([&](const V& v) { return depth_loss(v[0], mc, m, zr, mr); }, {zc});
}

TEST_CASE("anim.losses: flow value and gradient") {
  const int64_t T = 3, Vn = 5, H = 3, W = 4;
  FlowCase c = flow_case(T, Vn, H, W);
  Tensor screen = rand64({T, Vn, 2}, 41, 0, 4);
  Tensor bary = rand64({T, H, W, 3}, 42, 0.05, 1);
  const double naive = flow_naive(screen, c.faces, c.p2f, bary, c.gt, c.mask);
  CHECK(flow_loss(screen, c.faces, c.p2f, bary, c.gt, c.mask).item() == Approx(naive).epsilon(1e-12));
  // f32 agrees.
  CHECK(flow_loss(screen.to(DType::F32), c.faces, c.p2f, bary.to(DType::F32), c.gt.to(DType::F32),
                  c.mask.to(DType::F32)).item() == Approx(naive).epsilon(1e-5));
  CHECK_GRAD([&](const V& v) { return flow_loss(v[0], c.faces, c.p2f, v[1], c.gt, c.mask); }, {screen, bary});
  // Screen positions handed in as [T, 2, V] transposed.
  Tensor st = rand64({T, 2, Vn}, 43, 0, 4);
  CHECK_GRAD([&](const V& v) { return flow_loss(transpose(v[0], 1, 2), c.faces, c.p2f, bary, c.gt, c.mask); }, {st});
  CHECK_THROWS(flow_loss(screen, c.faces, c.p2f, bary, slice(c.gt, 0, 0, 1), c.mask));
}

TEST_CASE("anim.losses: reprojection against animation_small") {
  REQUIRE_SHARED_OR_SKIP("fixtures/animation_small");
  auto e = test::load_fixture("animation_small", "expected.safetensors");
  Camera cam = named_view("front", 960);
  Tensor uv = project_points(cam, e.at("joint_positions"));
  const double got = reprojection_loss(uv, e.at("reproj_tracks"), e.at("reproj_vis")).item();
  CHECK(got == Approx(e.at("reproj_loss").item()).epsilon(1e-5));
}

TEST_CASE("anim.losses: reprojection weights and gradient") {
  Tensor p = rand64({3, 4, 2}, 51, 0, 10), tr = rand64({3, 4, 2}, 52, 0, 10, false);
  Tensor vis = from_vector<double>({1, 0, 1, 1}, {4});
  // Per frame: sum_n w |d|^2 / sum_n w, then the mean over frames.
  double expect = 0;
  for (int64_t t = 0; t < 3; ++t) {
    double num = 0;
    for (int64_t n = 0; n < 4; ++n) {
      double d2 = 0;
      for (int64_t c = 0; c < 2; ++c) d2 += std::pow(p.at({t, n, c}) - tr.at({t, n, c}), 2);
      num += vis.at({n}) * d2;
    }
    expect += num / 3 / 3;
  }
  CHECK(reprojection_loss(p, tr, vis).item() == Approx(expect).epsilon(1e-12));
  // A frame with no weight adds 0 (and the mean still divides by all frames).
  Tensor w = from_vector<double>({1, 0, 1, 1, 0, 0, 0, 0, 1, 0, 1, 1}, {3, 4});
  double e2 = 0;
  for (int64_t t : {0, 2}) {
    double num = 0;
    for (int64_t n = 0; n < 4; ++n) {
      double d2 = 0;
      for (int64_t c = 0; c < 2; ++c) d2 += std::pow(p.at({t, n, c}) - tr.at({t, n, c}), 2);
      num += w.at({t, n}) * d2;
    }
    e2 += num / 3 / 3;
  }
  CHECK(reprojection_loss(p, tr, w).item() == Approx(e2).epsilon(1e-12));
  CHECK_GRAD([&](const V& v) { return reprojection_loss(v[0], tr, w); }, {p});
  CHECK_THROWS(reprojection_loss(p, tr, ones({5}, DType::F64)));
}

TEST_CASE("anim.losses: view depth drift value and gradient") {
  // Front camera at z = 2 looking down -z: camera-space Z = 2 - z. Frame means 2, 2.2 and 1.6.
  const Camera front = named_view("front", 64);
  Tensor p = from_vector<double>({0.1, 0.2, 0.3, -0.1, 0.0, -0.3,   //
                                  0.5, 0.0, -0.1, 0.2, 0.3, -0.3,   //
                                  0.0, 0.0, 0.5, 0.1, -0.2, 0.3},
                                 {3, 2, 3});
  CHECK(view_depth_drift(front, p).item() == Approx((0.01 + 0.04) / 2).epsilon(1e-12));
  // Sliding sideways (x, y) keeps the depth: no penalty.
  Tensor side = from_vector<double>({0.0, 0.0, 0.1, 0.0, 0.0, -0.1, 0.4, -0.3, 0.1, 0.4, -0.3, -0.1}, {2, 2, 3});
  CHECK(view_depth_drift(front, side).item() == Approx(0).margin(1e-15));
  CHECK(view_depth_drift(front, rand64({1, 4, 3}, 61, -0.3, 0.3)).item() == 0);
  CHECK_THROWS_WITH(view_depth_drift(front, rand64({3, 4}, 62, 0, 1)), Catch::Contains("[T, N > 0, 3]"));
  // An oblique camera (every world axis moves the depth), and points handed in transposed.
  const Camera cam = look_at_camera({1.2, 0.7, 1.5}, {0, 0, 0}, {0, 1, 0}, 64);
  Tensor x = rand64({4, 5, 3}, 63, -0.4, 0.4);
  CHECK_GRAD([&](const V& v) { return view_depth_drift(cam, v[0]); }, {x});
  Tensor xt = rand64({4, 3, 5}, 64, -0.4, 0.4);
  CHECK_GRAD([&](const V& v) { return view_depth_drift(cam, transpose(v[0], 1, 2)); }, {xt});
}
