#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "anim/track.h"
#include "core/pup.h"
#include "fixtures.h"
#include "io/frames.h"

using namespace pup;
using pup::anim::TrackOptions;
using pup::anim::Tracks;

namespace {

// A smooth, aperiodic-looking texture: plane waves of several orientations with periods from 9
// to 80 px and amplitudes falling with frequency (like natural images, so the coarse pyramid
// levels are not dominated by aliased detail). A sub-pixel shift of the analytic pattern is exact,
// with no resampling error in the test itself.
double texture(double x, double y) {
  static const double w[][4] = {{0.071, 0.032, 0.3, 1.0},   {-0.05, 0.11, 1.1, 0.8},  {0.19, -0.13, 2.0, 0.5},
                                {0.07, 0.23, 0.7, 0.45},    {0.41, 0.24, 2.9, 0.25},  {-0.38, -0.19, 0.2, 0.25},
                                {0.52, -0.47, 1.7, 0.15},   {-0.2, 0.6, 0.9, 0.15}};
  double s = 0;
  for (const auto& k : w) s += k[3] * std::sin(k[0] * x + k[1] * y + k[2]);
  return 0.5 + s / 8.0;
}

// Frame pixels (row y, column x) sample the pattern at their centres mapped back by `inv`.
template <class F>
void render(float* dst, int W, int H, F inv) {
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      double sx, sy;
      inv(x + 0.5, y + 0.5, &sx, &sy);
      dst[size_t(y) * size_t(W) + size_t(x)] = float(texture(sx, sy));
    }
}

struct Shift {
  double dx, dy;
};

Tensor shifted_video(int W, int H, const std::vector<Shift>& shifts) {
  Tensor g = empty({int64_t(shifts.size()), H, W});
  for (size_t t = 0; t < shifts.size(); ++t)
    render(g.data<float>() + t * size_t(W) * size_t(H), W, H, [&](double u, double v, double* sx, double* sy) {
      *sx = u - shifts[t].dx;
      *sy = v - shifts[t].dy;
    });
  return g;
}

Tensor grid_points(double lo, double hi, int n) {
  std::vector<float> p;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      p.push_back(float(lo + (hi - lo) * i / (n - 1)));
      p.push_back(float(lo + (hi - lo) * j / (n - 1)));
    }
  return from_vector(p, {int64_t(p.size() / 2), 2});
}

}  // namespace

TEST_CASE("anim.track: to_gray uses Rec. 601 luma and checks its input") {
  Tensor rgb = from_vector(std::vector<float>{1, 0, 0, 0, 1, 0, 0, 0, 1, 0.2f, 0.4f, 0.6f}, {1, 2, 2, 3});
  Tensor g = anim::to_gray(rgb);
  REQUIRE(g.shape() == Shape{1, 2, 2});
  CHECK(g.at({0, 0, 0}) == Approx(0.299));
  CHECK(g.at({0, 0, 1}) == Approx(0.587));
  CHECK(g.at({0, 1, 0}) == Approx(0.114));
  CHECK(g.at({0, 1, 1}) == Approx(0.299 * 0.2 + 0.587 * 0.4 + 0.114 * 0.6));
  CHECK_THROWS_WITH(anim::to_gray(zeros({2, 2, 3})), Catch::Contains("expected [T, H, W, 3]"));
  CHECK_THROWS_WITH(anim::to_gray(zeros({1, 2, 2, 3}, DType::U8)), Catch::Contains("float"));
}

TEST_CASE("anim.track: known sub-pixel shifts are recovered within 0.05 px") {
  const int W = 160, H = 144;
  std::vector<Shift> s = {{0, 0}, {0.3, 0.7}, {1.6, -0.4}, {3.25, 2.1}, {6.7, 4.45}, {-2.2, 9.8}};
  Tensor g = shifted_video(W, H, s);
  Tensor p0 = grid_points(40, 100, 4);
  Tracks tr = anim::track_points(g, p0);
  REQUIRE(tr.points.shape() == Shape{6, 16, 2});
  REQUIRE(tr.valid.shape() == Shape{6, 16});
  double worst = 0;
  for (int64_t t = 0; t < 6; ++t)
    for (int64_t i = 0; i < 16; ++i) {
      CHECK(tr.valid.at({t, i}) == 1.0);
      worst = std::max(worst, std::fabs(tr.points.at({t, i, 0}) - (p0.at({i, 0}) + s[size_t(t)].dx)));
      worst = std::max(worst, std::fabs(tr.points.at({t, i, 1}) - (p0.at({i, 1}) + s[size_t(t)].dy)));
    }
  std::printf("anim.track: worst shift error %.4f px\n", worst);
  CHECK(worst < 0.05);

  // A large jump (12 px) needs the pyramid: one level alone cannot see that far.
  Tensor big = shifted_video(W, H, {{0, 0}, {12.0, -7.5}});
  Tracks pyr = anim::track_points(big, p0);
  for (int64_t i = 0; i < 16; ++i) {
    CHECK(pyr.valid.at({1, i}) == 1.0);
    CHECK(pyr.points.at({1, i, 0}) == Approx(p0.at({i, 0}) + 12.0).margin(0.05));
    CHECK(pyr.points.at({1, i, 1}) == Approx(p0.at({i, 1}) - 7.5).margin(0.05));
  }
  TrackOptions one;
  one.levels = 1;
  one.window = 7;
  Tracks flat = anim::track_points(big, p0, one);
  int right = 0;
  for (int64_t i = 0; i < 16; ++i)
    right += flat.valid.at({1, i}) == 1.0 && std::fabs(flat.points.at({1, i, 0}) - p0.at({i, 0}) - 12.0) < 0.5;
  CHECK(right < 8);
}

TEST_CASE("anim.track: a rotation about the centre is followed point by point") {
  const int W = 128, H = 128;
  // A translational window model is biased under rotation by about 0.1 px per degree of turn
  // between two frames (measured: 0.05 at 0.5 deg, 0.19 at 2 deg, window 21), so the step is 1 deg.
  const double c = 64, a = 1.0 * M_PI / 180.0;
  Tensor g = empty({2, H, W});
  for (int t = 0; t < 2; ++t) {
    const double th = a * t, ct = std::cos(th), st = std::sin(th);
    render(g.data<float>() + size_t(t) * W * H, W, H, [&](double u, double v, double* sx, double* sy) {
      // Inverse rotation: where in frame 0 the pixel came from.
      *sx = c + ct * (u - c) + st * (v - c);
      *sy = c - st * (u - c) + ct * (v - c);
    });
  }
  Tensor p0 = grid_points(34, 94, 4);
  Tracks tr = anim::track_points(g, p0);
  double worst = 0;
  for (int t = 1; t < 2; ++t) {
    const double th = a * t, ct = std::cos(th), st = std::sin(th);
    for (int64_t i = 0; i < 16; ++i) {
      const double x = p0.at({i, 0}) - c, y = p0.at({i, 1}) - c;
      CHECK(tr.valid.at({t, i}) == 1.0);
      worst = std::max(worst, std::hypot(tr.points.at({t, i, 0}) - (c + ct * x - st * y),
                                         tr.points.at({t, i, 1}) - (c + st * x + ct * y)));
    }
  }
  std::printf("anim.track: worst rotation error %.4f px\n", worst);
  CHECK(worst < 0.1);
}

TEST_CASE("anim.track: points that leave the image or get occluded are lost and stay lost") {
  const int W = 96, H = 96;
  // Everything drifts right by 3 px per frame; point 0 starts 5 px from the right edge.
  std::vector<Shift> s;
  for (int t = 0; t < 6; ++t) s.push_back({3.0 * t, 0.0});
  Tensor g = shifted_video(W, H, s);
  // Frames 3.. get an occluder over the point at (30, 70): a flat grey square that moves along,
  // and frames 4.. a textured one over the point at (60, 30) (another pattern, of higher contrast).
  float* d = g.data<float>();
  for (int t = 3; t < 6; ++t)
    for (int y = 55; y < 85; ++y)
      for (int x = 20 + 3 * t; x < 50 + 3 * t; ++x) d[(size_t(t) * H + y) * W + x] = 0.5f;
  for (int t = 4; t < 6; ++t)
    for (int y = 15; y < 45; ++y)
      for (int x = 45 + 3 * t; x < 75 + 3 * t; ++x) d[(size_t(t) * H + y) * W + x] = float(0.5 + 2.5 * (texture(1.7 * y, -1.3 * x) - 0.5));
  Tensor p0 = from_vector(std::vector<float>{91, 40, 30, 70, 60, 30, 20, 20}, {4, 2});
  Tracks tr = anim::track_points(g, p0);
  auto lost_at = [&](int64_t i) {
    for (int64_t t = 0; t < 6; ++t)
      if (tr.valid.at({t, i}) == 0.0) {
        for (int64_t k = t; k < 6; ++k) CHECK(tr.valid.at({k, i}) == 0.0);
        return t;
      }
    return int64_t(6);
  };
  CHECK(lost_at(0) == 2);  // x = 91 + 6 = 97 > 96
  CHECK(lost_at(1) == 3);
  CHECK(lost_at(2) == 4);
  CHECK(lost_at(3) == 6);
  // A lost point keeps its last tracked position.
  CHECK(tr.points.at({5, 0, 0}) == tr.points.at({1, 0, 0}));
  CHECK(tr.points.at({5, 0, 1}) == tr.points.at({1, 0, 1}));
  CHECK(tr.points.at({5, 1, 0}) == Approx(36.0).margin(0.1));
  CHECK(tr.points.at({5, 3, 0}) == Approx(35.0).margin(0.05));
  // A flat image has nothing to track: lost at the first step.
  Tracks flat = anim::track_points(full({3, 40, 40}, 0.7), from_vector(std::vector<float>{20, 20}, {1, 2}));
  CHECK(flat.valid.at({0, 0}) == 1.0);
  CHECK(flat.valid.at({1, 0}) == 0.0);
  // A seed outside the image is invalid from frame 0.
  Tracks out = anim::track_points(g, from_vector(std::vector<float>{-1, 10}, {1, 2}));
  CHECK(out.valid.at({0, 0}) == 0.0);
}

TEST_CASE("anim.track: masks keep a static background from holding back a point near an edge") {
  // A textured square slides 2 px per frame over a static backdrop of another texture; the point
  // is 3 px inside its left edge, so most of its window sees the backdrop.
  const int W = 96, H = 96, T = 4;
  Tensor g = empty({T, H, W}), m = zeros({T, H, W});
  for (int t = 0; t < T; ++t)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const bool fg = x >= 30 + 2 * t && x < 60 + 2 * t && y >= 30 && y < 60;
        const double u = x + 0.5, v = y + 0.5;
        g.data<float>()[(size_t(t) * H + y) * W + x] =
            float(0.5 + 2.0 * ((fg ? texture(u - 2 * t, v) : texture(1.3 * v + 50, 0.7 * u)) - 0.5));
        m.data<float>()[(size_t(t) * H + y) * W + x] = fg ? 1.f : 0.f;
      }
  Tensor p0 = from_vector(std::vector<float>{33, 45, 45, 45}, {2, 2});
  Tracks with = anim::track_points(g, p0, {}, m);
  Tracks without = anim::track_points(g, p0);
  double worst_with = 0, err_without = 0;
  for (int t = 1; t < T; ++t) {
    CHECK(with.valid.at({t, 0}) == 1.0);
    worst_with = std::max(worst_with, std::hypot(with.points.at({t, 0, 0}) - (33 + 2 * t), with.points.at({t, 0, 1}) - 45));
    // The centre point sees only the square either way.
    CHECK(with.points.at({t, 1, 0}) == Approx(45 + 2 * t).margin(0.05));
    CHECK(without.points.at({t, 1, 0}) == Approx(45 + 2 * t).margin(0.05));
  }
  err_without = std::hypot(without.points.at({T - 1, 0, 0}) - (33 + 2 * (T - 1)), without.points.at({T - 1, 0, 1}) - 45);
  std::printf("anim.track: edge point with masks %.3f px, without: %.3f px (valid %g)\n", worst_with, err_without,
              without.valid.at({T - 1, 0}));
  CHECK(worst_with < 0.1);
  // Without masks the point is held back (measured 0.30 px after three steps) or dropped.
  CHECK((err_without > 0.2 || without.valid.at({T - 1, 0}) == 0.0));
  CHECK_THROWS_WITH(anim::track_points(g, p0, {}, zeros({T, H, W - 1})), Catch::Contains("masks shape"));
}

TEST_CASE("anim.track: one frame, bad arguments, and thread-count independence") {
  Tensor p0 = grid_points(16, 48, 5);
  Tracks one = anim::track_points(shifted_video(64, 64, {{0, 0}}), p0);
  REQUIRE(one.points.shape() == Shape{1, 25, 2});
  CHECK(one.points.to_vector<float>() == p0.to_vector<float>());
  CHECK(one.valid.to_vector<float>() == std::vector<float>(25, 1.f));

  Tensor g = shifted_video(64, 64, {{0, 0}, {0.5, 0.25}, {1.0, 0.5}, {2.5, -1.0}});
  CHECK_THROWS_WITH(anim::track_points(zeros({64, 64}), p0), Catch::Contains("expected [T, H, W]"));
  CHECK_THROWS_WITH(anim::track_points(g, zeros({3, 3})), Catch::Contains("expected [N, 2]"));
  TrackOptions even;
  even.window = 20;
  CHECK_THROWS_WITH(anim::track_points(g, p0, even), Catch::Contains("window"));
  TrackOptions nolev;
  nolev.levels = 0;
  CHECK_THROWS_WITH(anim::track_points(g, p0, nolev), Catch::Contains("levels"));

  // f64 input gives the f32 result (the tracker works in f32 whatever it is given).
  Tracks a = anim::track_points(g, p0);
  Tracks b = anim::track_points(g.to(DType::F64), p0.to(DType::F64));
  CHECK(a.points.to_vector<float>() == b.points.to_vector<float>());
#ifdef _OPENMP
  const int n = omp_get_max_threads();
  omp_set_num_threads(1);
  Tracks s1 = anim::track_points(g, p0);
  omp_set_num_threads(3);
  Tracks s3 = anim::track_points(g, p0);
  omp_set_num_threads(n);
  CHECK(s1.points.to_vector<float>() == s3.points.to_vector<float>());
  CHECK(s1.valid.to_vector<float>() == s3.valid.to_vector<float>());
  CHECK(s1.points.to_vector<float>() == a.points.to_vector<float>());
#endif
}

namespace {

// One reference clip: frames read through io::read_frames, ground truth from gt.bin by offset.
struct Clip {
  nlohmann::json gt, cam;
  std::vector<char> bin;
  int T = 0, J = 0, V = 0, S = 0;
  Tensor gray, mask;
  template <class E>
  const E* arr(const char* name) const {
    return reinterpret_cast<const E*>(bin.data() + gt["arrays"][name]["offset"].get<size_t>());
  }
  // Pixel position of world point p (the projection of the clips' README).
  void project(const float* p, double* u, double* v) const {
    const auto& M = cam["world_to_camera_gl"];
    double c[3];
    for (int r = 0; r < 3; ++r)
      c[r] = M[r][0].get<double>() * p[0] + M[r][1].get<double>() * p[1] + M[r][2].get<double>() * p[2] +
             M[r][3].get<double>();
    const double f = cam["focal_ndc"].get<double>();
    *u = S / 2.0 * (1 + f * c[0] / -c[2]);
    *v = S / 2.0 * (1 - f * c[1] / -c[2]);
  }
};

Clip load_clip(const std::string& name) {
  Clip c;
  const std::string dir = pup::test::shared_dir() + "/clips/" + name;
  c.gt = nlohmann::json::parse(std::ifstream(dir + "/gt.json"));
  c.cam = nlohmann::json::parse(std::ifstream(dir + "/camera.json"));
  std::ifstream f(dir + "/gt.bin", std::ios::binary);
  c.bin.assign(std::istreambuf_iterator<char>(f), {});
  c.T = c.gt["num_frames"];
  c.J = c.gt["num_joints"];
  c.V = c.gt["num_vertices"];
  io::VideoFrames vf = io::read_frames(dir + "/frames");
  c.S = int(vf.rgb.size(1));
  REQUIRE(vf.rgb.size(0) == c.T);
  REQUIRE(c.S == c.cam["width"].get<int>());
  c.gray = anim::to_gray(vf.rgb);
  c.mask = vf.mask;
  return c;
}

struct TrackError {
  double mean_valid = 0;  // mean px error over t >= 1 of points still tracked
  double mean_all = 0;    // same, lost points counted at their last position
  double valid_share = 0; // share of (point, frame >= 1) pairs still tracked
  double mean_static = 0; // baseline: every point left at its frame-0 position
  int n = 0;
};

// Tracks seeds (their frame-0 GT positions) and compares with GT positions gt(t, i, u, v).
template <class G>
TrackError track_and_score(const Clip& c, int n, G gt, const TrackOptions& opts, bool masked) {
  std::vector<float> p0;
  for (int i = 0; i < n; ++i) {
    double u, v;
    gt(0, i, &u, &v);
    p0.push_back(float(u));
    p0.push_back(float(v));
  }
  Tracks tr = masked ? anim::track_points(c.gray, from_vector(p0, {n, 2}), opts, c.mask)
                     : anim::track_points(c.gray, from_vector(p0, {n, 2}), opts);
  TrackError e;
  e.n = n;
  double sv = 0, sa = 0, ss = 0;
  int64_t nv = 0, na = 0;
  const float* P = tr.points.data<float>();
  const float* Vd = tr.valid.data<float>();
  for (int t = 1; t < c.T; ++t)
    for (int i = 0; i < n; ++i) {
      double u, v;
      gt(t, i, &u, &v);
      const double d = std::hypot(P[(size_t(t) * n + i) * 2] - u, P[(size_t(t) * n + i) * 2 + 1] - v);
      sa += d;
      ss += std::hypot(p0[size_t(2 * i)] - u, p0[size_t(2 * i + 1)] - v);
      ++na;
      if (Vd[size_t(t) * n + i] != 0) {
        sv += d;
        ++nv;
      }
    }
  e.mean_all = sa / double(na);
  e.mean_static = ss / double(na);
  e.mean_valid = nv ? sv / double(nv) : 0;
  e.valid_share = double(nv) / double(na);
  return e;
}

// Frame-0 visible joints and (a subsample of) visible vertices, tracked through the clip.
struct Scores {
  TrackError joints, vertices;
};

Scores score_clip(const Clip& c, const TrackOptions& opts = {}, bool masked = true) {
  const float* j2d = c.arr<float>("joints_2d");
  std::vector<int> joints;
  for (int j = 0; j < c.J; ++j)
    if (c.gt["joint_visible0"][j].get<int>()) joints.push_back(j);
  REQUIRE(!joints.empty());
  TrackError ej = track_and_score(c, int(joints.size()), [&](int t, int i, double* u, double* v) {
    *u = j2d[(size_t(t) * c.J + joints[size_t(i)]) * 2];
    *v = j2d[(size_t(t) * c.J + joints[size_t(i)]) * 2 + 1];
  }, opts, masked);
  const uint8_t* vis = c.arr<uint8_t>("vertex_visible0");
  const float* verts = c.arr<float>("vertices");
  std::vector<int> vs;
  for (int i = 0; i < c.V; ++i)
    if (vis[i]) vs.push_back(i);
  // At most ~200 vertices, evenly spread over the index range.
  std::vector<int> pick;
  const size_t stride = std::max<size_t>(1, vs.size() / 200);
  for (size_t k = 0; k < vs.size(); k += stride) pick.push_back(vs[k]);
  TrackError ev = track_and_score(c, int(pick.size()), [&](int t, int i, double* u, double* v) {
    c.project(verts + (size_t(t) * c.V + pick[size_t(i)]) * 3, u, v);
  }, opts, masked);
  return {ej, ev};
}

Scores report_clip(const Clip& c, const std::string& name, bool masked = false, const char* label = "") {
  Scores r = score_clip(c, {}, masked);
  std::printf("anim.track %s%s: joints n=%d mean %.2f px (tracked), %.2f px (all), %.0f%% tracked | "
              "vertices n=%d mean %.2f px (tracked), %.2f px (all), %.0f%% tracked | static baseline joints %.2f px, "
              "vertices %.2f px\n",
              name.c_str(), label, r.joints.n, r.joints.mean_valid, r.joints.mean_all, 100 * r.joints.valid_share,
              r.vertices.n, r.vertices.mean_valid, r.vertices.mean_all, 100 * r.vertices.valid_share,
              r.joints.mean_static, r.vertices.mean_static);
  return r;
}

}  // namespace

// Bounds from the measured values (see the printed line): tracked vertices stay within ~2-3 px
// of the ground truth, and counting lost points at their last position still beats leaving every
// point where it was in frame 0. Joints lie inside the body, so the surface seen at their frame-0
// projection slides over them and they are lost early.
void check_clip(const Scores& r, double vertex_tracked_px, double vertex_share, double vs_static = 0.9) {
  CHECK(r.vertices.mean_valid < vertex_tracked_px);
  CHECK(r.vertices.valid_share > vertex_share);
  CHECK(r.vertices.mean_all < vs_static * r.vertices.mean_static);
  // Joints are no better than standing still on the Fox (measured 7.2 vs 6.8 px): bound loosely.
  CHECK(r.joints.mean_all < r.joints.mean_static * 1.3);
}

TEST_CASE("anim.track: Fox_Walk joints and visible vertices follow the ground truth") {
  REQUIRE_SHARED_OR_SKIP("clips/Fox_Walk");
  Clip c = load_clip("Fox_Walk");
  Scores r = report_clip(c, "Fox_Walk");
  check_clip(r, 2.5, 0.3);
  CHECK(r.vertices.mean_all < 7.5);
  CHECK(r.joints.mean_valid < 5);
  // With the masks weighting the windows (measured: tracked vertices 1.39 px, 28% tracked).
  Scores m = report_clip(c, "Fox_Walk", true, " (masked)");
  check_clip(m, 2.0, 0.25);
}

TEST_CASE("anim.track: Penguin_amuse tracking errors are bounded") {
  REQUIRE_SHARED_OR_SKIP("clips/Penguin_amuse");
  check_clip(report_clip(load_clip("Penguin_amuse"), "Penguin_amuse"), 3.5, 0.4, 0.95);
}

// A third clip (3273 vertices, 19 joints), kept out of the default run for time.
TEST_CASE("anim.track: CesiumMan_walk tracking errors are bounded", "[.][measure]") {
  REQUIRE_SHARED_OR_SKIP("clips/CesiumMan_walk");
  check_clip(report_clip(load_clip("CesiumMan_walk"), "CesiumMan_walk"), 3.5, 0.3);
}

// Not run by default: the option sweep behind the defaults (run with "[measure]").
TEST_CASE("anim.track: option sweep on the clips", "[.][measure]") {
  REQUIRE_SHARED_OR_SKIP("clips/Fox_Walk");
  for (const char* name : {"Fox_Walk", "Penguin_amuse", "CesiumMan_walk"}) {
    Clip c = load_clip(name);
    struct Variant {
      const char* label;
      TrackOptions o;
    };
    std::vector<Variant> vs(7);
    vs[0].label = "default";
    vs[1].label = "no-eig";
    vs[1].o.min_eigen = 0;
    vs[2].label = "fb0.75";
    vs[2].o.fb_threshold = 0.75;
    vs[3].label = "fb5";
    vs[3].o.fb_threshold = 5;
    vs[4].label = "none";
    vs[4].o.min_eigen = 0, vs[4].o.max_residual = 1e9, vs[4].o.fb_threshold = 1e9;
    vs[5].label = "fb3";
    vs[5].o.fb_threshold = 3;
    vs[6].label = "unmasked";
    for (const auto& v : vs) {
      Scores r = score_clip(c, v.o, v.label != std::string("unmasked"));
      std::printf("%s %-8s joints %.2f/%.2f px %.0f%% | verts %.2f/%.2f px %.0f%%\n", name, v.label,
                  r.joints.mean_valid, r.joints.mean_all, 100 * r.joints.valid_share, r.vertices.mean_valid,
                  r.vertices.mean_all, 100 * r.vertices.valid_share);
    }
  }
}
