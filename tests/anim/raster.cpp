#include <catch2/catch.hpp>

#include <omp.h>

#include <cmath>

#include "anim/raster.h"
#include "anim_test_util.h"
#include "core/pup.h"
#include "gradcheck.h"

using namespace pup;
using namespace pup::anim;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {

// The fixture's camera: the reference front.json through create_camera_from_blender (its R is
// PyTorch3D's row-vector matrix, ours transposed).
Camera fixture_camera(int64_t size) {
  Camera c;
  const double e = 4.371138828673793e-08;
  c.R = {-1, 0, 0, 0, 1, e, 0, e, -1};
  c.T = {0, -8.742277657347586e-08, 2};
  c.fov_deg = 39.597755432128906;
  c.width = c.height = size;
  return c;
}

RenderOptions all_outputs() {
  RenderOptions o;
  o.depth = o.bary = o.dists = true;
  return o;
}

// A small random mesh in front of the front camera: a fan of triangles around a centre plus a
// few loose ones, some overlapping in depth, in f64.
struct SmallMesh {
  Tensor verts, faces, colors;
};
SmallMesh small_mesh(uint64_t seed, int64_t n_rim = 7) {
  Generator g(seed);
  std::vector<double> v{0.02, -0.01, 0.1};
  for (int64_t i = 0; i < n_rim; ++i) {
    double a = 2 * M_PI * double(i) / double(n_rim) + 0.3 * g.uniform01(g.advance(1));
    double r = 0.35 + 0.2 * g.uniform01(g.advance(1));
    v.insert(v.end(), {r * std::cos(a), r * std::sin(a), 0.25 * (g.uniform01(g.advance(1)) - 0.5)});
  }
  std::vector<int64_t> f;
  for (int64_t i = 0; i < n_rim; ++i) f.insert(f.end(), {0, 1 + i, 1 + (i + 1) % n_rim});
  // Two loose triangles: one in front of the fan, one behind it.
  const int64_t b = 1 + n_rim;
  v.insert(v.end(), {-0.3, -0.3, 0.3, 0.1, -0.35, 0.35, -0.1, 0.05, 0.32});
  v.insert(v.end(), {0.4, 0.4, -0.4, -0.2, 0.3, -0.3, 0.3, -0.2, -0.35});
  f.insert(f.end(), {b, b + 1, b + 2, b + 3, b + 4, b + 5});
  const int64_t nv = int64_t(v.size()) / 3;
  SmallMesh m;
  m.verts = from_vector<double>(v, {nv, 3});
  m.faces = from_vector<int64_t>(f, {int64_t(f.size()) / 3, 3});
  m.colors = uniform({nv, 3}, 0.1, 0.9, g, DType::F64);
  return m;
}

// Runs a scope on n OpenMP threads. The many tiny tensor ops of the reference renderer would
// otherwise spend their time waking threads on a loaded machine; the parallel paths are compared
// with the serial ones bit for bit in their own test.
struct Threads {
  int prev;
  explicit Threads(int n) : prev(omp_get_max_threads()) { omp_set_num_threads(n); }
  ~Threads() { omp_set_num_threads(prev); }
};

// A torus of n x n vertices, tilted, with small triangles of a few pixels each at 128^2.
SmallMesh torus(int64_t n) {
  std::vector<double> v;
  std::vector<int64_t> f;
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j) {
      const double a = 2 * M_PI * double(i) / double(n), b = 2 * M_PI * double(j) / double(n);
      const double r = 0.32 + 0.12 * std::cos(b), y = r * std::sin(a), z = 0.12 * std::sin(b);
      v.insert(v.end(), {r * std::cos(a), 0.8 * y - 0.6 * z, 0.6 * y + 0.8 * z});
      const int64_t p = i * n + j, q = ((i + 1) % n) * n + j, pj = i * n + (j + 1) % n, qj = ((i + 1) % n) * n + (j + 1) % n;
      f.insert(f.end(), {p, q, qj, p, qj, pj});
    }
  SmallMesh m;
  m.verts = from_vector<double>(v, {n * n, 3});
  m.faces = from_vector<int64_t>(f, {2 * n * n, 3});
  Generator g(4);
  m.colors = uniform({n * n, 3}, 0.1, 0.9, g, DType::F64);
  return m;
}

int64_t count_diff(const Tensor& a, const Tensor& b) {
  auto va = a.to_vector<int64_t>(), vb = b.to_vector<int64_t>();
  int64_t n = 0;
  for (size_t i = 0; i < va.size(); ++i) n += va[i] != vb[i];
  return n;
}

// Values only where both renders cover the pixel with the same face.
Tensor on_agreeing(const Tensor& x, const Tensor& p2f_a, const Tensor& p2f_b) {
  Tensor same = eq(p2f_a, p2f_b);
  Shape s = same.shape();
  while (int64_t(s.size()) < x.dim()) s.push_back(1);
  return where(reshape(same, s), x, zeros({}, x.dtype()));
}

}  // namespace

TEST_CASE("anim.raster: pixel-centre and axis conventions") {
  // One triangle covering the right half-plane of the image centre in the front view (world +x
  // is image right), NDC pixel centres at 1 - (2j + 1) / W.
  Camera c = named_view("front", 8);
  Tensor verts = from_vector<double>({0.0, -1, 0, 1.5, -1, 0, 0.0, 1, 0}, {3, 3});
  Tensor faces = from_vector<int64_t>({0, 1, 2}, {1, 3});
  RenderOptions o = all_outputs();
  o.rgb = false;
  Render r = render(verts, faces, Tensor(), c, o);
  REQUIRE(r.pix_to_face.shape() == Shape{1, 8, 8});
  // Row 4 (just below the centre): columns 4.. are covered, 0..3 are not.
  for (int64_t x = 0; x < 8; ++x) CHECK(r.pix_to_face.at({0, 4, x}) == (x >= 4 ? 0 : -1));
  // Background fill is PyTorch3D's -1 (and 0 silhouette).
  CHECK(r.zbuf.at({0, 4, 0}) == -1);
  CHECK(r.dists.at({0, 4, 0}) == -1);
  CHECK(r.bary.at({0, 4, 0, 1}) == -1);
  CHECK(r.silhouette.at({0, 4, 0}) == 0);
  // The plane z = 0 seen from z = 2: depth 2 everywhere, barycentrics sum to one.
  CHECK(r.zbuf.at({0, 4, 5}) == Approx(2).epsilon(1e-12));
  CHECK(r.bary.at({0, 4, 5, 0}) + r.bary.at({0, 4, 5, 1}) + r.bary.at({0, 4, 5, 2}) == Approx(1).epsilon(1e-6));
  // Deep inside a large face the silhouette is 1, at a pixel centre near an edge about 1/2.
  CHECK(r.silhouette.at({0, 4, 6}) == Approx(1).margin(1e-6));
  // A face behind the camera, and a degenerate one, draw nothing.
  Tensor behind = from_vector<double>({0, -1, 3, 1, -1, 3, 0, 1, 3}, {3, 3});
  CHECK(count_diff(render(behind, faces, Tensor(), c, o).pix_to_face, full({1, 8, 8}, -1, DType::I64)) == 0);
  Tensor flat = from_vector<double>({0, 0, 0, 1, 1, 0, 2, 2, 0}, {3, 3});
  CHECK(count_diff(render(flat, faces, Tensor(), c, o).pix_to_face, full({1, 8, 8}, -1, DType::I64)) == 0);
  // Errors name the problem.
  CHECK_THROWS_WITH(render(verts, from_vector<int64_t>({0, 1, 3}, {1, 3}), Tensor(), c, o),
                    Catch::Contains("face 0 vertex index: got 3, expected in [0, 3)"));
  RenderOptions need_rgb;
  CHECK_THROWS_WITH(render(verts, faces, Tensor(), c, need_rgb), Catch::Contains("colors: undefined"));
}

TEST_CASE("anim.raster: golden renderer_small (PyTorch3D rasteriser, silhouette, Phong)") {
  REQUIRE_SHARED_OR_SKIP("fixtures/renderer_small");
  TensorMap in = test::load_fixture("renderer_small", "inputs.safetensors");
  TensorMap ex = test::load_fixture("renderer_small", "expected.safetensors");
  Camera cam = fixture_camera(64);
  Tensor verts = in.at("verts"), faces = in.at("faces"), colors = in.at("vertex_colors");
  CHECK_CLOSE("screen_xy_of_verts", project_points(cam, verts), ex.at("screen_xy_of_verts"), 1e-3, 0);

  Render r = render(verts, faces, colors, cam, all_outputs());
  Tensor p2f = select(r.pix_to_face, 0, 0), want = ex.at("pix_to_face");
  // pix_to_face is exact except where a pixel centre lies within 1e-4 px of an edge.
  int64_t mismatched = 0, excused = 0;
  for (int64_t y = 0; y < 64; ++y)
    for (int64_t x = 0; x < 64; ++x) {
      if (p2f.at({y, x}) == want.at({y, x})) continue;
      ++mismatched;
      const double d = std::abs(ex.at("dists").at({y, x}));
      if (std::sqrt(d) * 32 < 1e-4) ++excused;
    }
  CHECK(mismatched == excused);
  CHECK(count_diff(gt(p2f.to(DType::F32), -0.5).to(DType::I64), zeros({64, 64}, DType::I64)) == 2035);
  CHECK_CLOSE("zbuf", on_agreeing(select(r.zbuf, 0, 0), p2f, want), on_agreeing(ex.at("zbuf"), p2f, want), 1e-5, 0);
  CHECK_CLOSE("bary", on_agreeing(select(r.bary, 0, 0), p2f, want), on_agreeing(ex.at("bary_coords"), p2f, want),
              1e-5, 0);
  CHECK_CLOSE("dists", on_agreeing(select(r.dists, 0, 0), p2f, want), on_agreeing(ex.at("dists"), p2f, want), 1e-6, 0);
  CHECK_CLOSE("silhouette", select(r.silhouette, 0, 0), ex.at("silhouette"), 1e-4, 0);
  Tensor rgba = ex.at("phong_rgba");
  CHECK_CLOSE("phong rgb", select(r.rgb, 0, 0), slice(rgba, 2, 0, 3), 1e-4, 0);
  CHECK_CLOSE("phong alpha", select(r.silhouette, 0, 0), select(rgba, 2, 3), 1e-4, 0);

  // Gradients of sum(sil R) and sum(rgb R) with respect to the vertices.
  Tensor v = verts.clone().requires_grad_();
  RenderOptions sil_only;
  sil_only.rgb = false;
  Render rs = render(v, faces, Tensor(), cam, sil_only);
  sum(mul(select(rs.silhouette, 0, 0), in.at("sil_weight_R"))).backward();
  Tensor gs = ex.at("grad_sil_weighted_sum_wrt_verts");
  const double gs_scale = test::max_abs_diff(gs, zeros_like(gs));
  CHECK_CLOSE("grad_sil", v.grad(), gs, 1e-3 * gs_scale, 1e-3);
  v.zero_grad();
  RenderOptions rgb_only;
  rgb_only.silhouette = false;
  Render rr = render(v, faces, colors, cam, rgb_only);
  sum(mul(select(rr.rgb, 0, 0), in.at("rgb_weight_R"))).backward();
  Tensor gr = ex.at("grad_rgb_weighted_sum_wrt_verts");
  const double gr_scale = test::max_abs_diff(gr, zeros_like(gr));
  CHECK_CLOSE("grad_rgb", v.grad(), gr, 1e-3 * gr_scale, 1e-3);

  // The slow reference renderer gives the same image.
  Render ref = render_reference(verts, faces, colors, cam, all_outputs());
  CHECK(count_diff(ref.pix_to_face, r.pix_to_face) == 0);
  CHECK(test::max_abs_diff(ref.rgb, r.rgb) < 1e-5);  // f32 tensor ops vs the kernel's double
}

TEST_CASE("anim.raster: tiled renderer equals the per-pixel reference") {
  Threads serial(1);
  SmallMesh m = small_mesh(5, 9);
  // Three frames: the mesh, rotated, and shifted half out of the image.
  Tensor v0 = m.verts;
  Tensor rot = from_vector<double>({0.8, 0, 0.6, 0, 1, 0, -0.6, 0, 0.8}, {3, 3});
  Tensor v1 = matmul(v0, rot);
  Tensor v2 = add(v0, from_vector<double>({0.6, 0.2, 0}, {3}));
  Tensor verts = stack({v0, v1, v2}, 0);
  for (const char* view : {"front", "front_right", "back"}) {
    INFO(view);
    for (int64_t size : {37, 64}) {
      Camera c = named_view(view, size);
      for (int tile : {1, 16}) {
        RenderOptions o = all_outputs();
        o.raster.tile_size = tile;
        Render fast = render(verts, m.faces, m.colors, c, o);
        Render slow = render_reference(verts, m.faces, m.colors, c, o);
        CHECK(count_diff(fast.pix_to_face, slow.pix_to_face) == 0);
        CHECK(test::max_abs_diff(fast.zbuf, slow.zbuf) == 0);
        CHECK(test::max_abs_diff(fast.bary, slow.bary) == 0);
        CHECK(test::max_abs_diff(fast.dists, slow.dists) == 0);
        CHECK(test::max_abs_diff(fast.silhouette, slow.silhouette) < 1e-15);
        CHECK(test::max_abs_diff(fast.rgb, slow.rgb) < 1e-12);
      }
    }
  }
  // Many small faces with overdraw (the torus' far side) at a size where tiles matter.
  {
    SmallMesh t = torus(28);
    Camera c = named_view("front_right", 128);
    RenderOptions o = all_outputs();
    Render fast = render(t.verts, t.faces, t.colors, c, o), slow = render_reference(t.verts, t.faces, t.colors, c, o);
    CHECK(count_diff(fast.pix_to_face, slow.pix_to_face) == 0);
    CHECK(test::max_abs_diff(fast.zbuf, slow.zbuf) == 0);
    CHECK(test::max_abs_diff(fast.rgb, slow.rgb) < 1e-12);
    CHECK(count_diff(fast.pix_to_face, full({1, 128, 128}, -1, DType::I64)) > 3000);
  }
  // Blur: faces reach pixels outside them (with clipped barycentrics); culling drops back faces.
  Camera c = named_view("front", 32);
  RenderOptions o = all_outputs();
  o.raster.blur_radius = 2e-3;
  Render fb = render(verts, m.faces, m.colors, c, o), sb = render_reference(verts, m.faces, m.colors, c, o);
  CHECK(count_diff(fb.pix_to_face, sb.pix_to_face) == 0);
  CHECK(test::max_abs_diff(fb.rgb, sb.rgb) < 1e-12);
  o.raster.blur_radius = 0;
  Render plain = render(verts, m.faces, m.colors, c, o);
  CHECK(count_diff(fb.pix_to_face, plain.pix_to_face) > 0);
  // The fan faces one way: seen from the back instead of the front, culling removes it.
  int64_t culled = 0;
  for (const char* view : {"front", "back"}) {
    Camera cv = named_view(view, 32);
    o.raster.cull_backfaces = false;
    Render pl = render(verts, m.faces, m.colors, cv, o);
    o.raster.cull_backfaces = true;
    Render fc = render(verts, m.faces, m.colors, cv, o), sc = render_reference(verts, m.faces, m.colors, cv, o);
    CHECK(count_diff(fc.pix_to_face, sc.pix_to_face) == 0);
    culled += count_diff(fc.pix_to_face, pl.pix_to_face);
  }
  CHECK(culled > 0);
}

TEST_CASE("anim.raster: results do not depend on the thread count") {
  // Large enough for every parallel branch (tiles, pixels, backward bands).
  SmallMesh m = small_mesh(9, 12);
  Tensor verts = stack({m.verts, mul(m.verts, 0.9)}, 0);
  Camera c = named_view("front_left", 128);
  auto run = [&](int threads) {
    Threads scope(threads);
    Tensor v = verts.clone().requires_grad_();
    Tensor col = m.colors.clone().requires_grad_();
    RenderOptions o = all_outputs();
    Render r = render(v, m.faces, col, c, o);
    Generator g(3);
    Tensor loss = add(sum(mul(r.rgb, uniform(r.rgb.shape(), -1, 1, g, DType::F64))),
                      sum(mul(r.silhouette, uniform(r.silhouette.shape(), -1, 1, g, DType::F64))));
    loss.backward();
    return std::vector<Tensor>{r.rgb, r.silhouette, v.grad(), col.grad()};
  };
  auto one = run(1), two = run(2), three = run(3);
  for (size_t i = 0; i < one.size(); ++i) {
    CHECK(test::max_abs_diff(one[i], two[i]) == 0);
    CHECK(test::max_abs_diff(one[i], three[i]) == 0);
  }
}

TEST_CASE("anim.raster: finite-difference gradients on small meshes") {
  SmallMesh m = small_mesh(13, 6);
  const int64_t nv = m.verts.size(0);
  Camera c = named_view("front_right", 20);
  // Wider soft edges than the reference (sigma 1e-4) so most covered pixels carry a gradient.
  RenderOptions o = all_outputs();
  o.shading.sigma = 2e-3;
  // Vertices of two frames given as [V, T, 3] and transposed inside (non-contiguous input).
  Tensor vt = transpose(stack({m.verts, add(m.verts, from_vector<double>({0.05, -0.03, 0.02}, {3}))}, 0), 0, 1)
                  .contiguous()
                  .requires_grad_();
  auto field = [&](int which) {
    return [&, which](const V& x) {
      Render r = render(transpose(x[0], 0, 1), m.faces, m.colors, c, o);
      const Tensor outs[] = {r.silhouette, r.rgb, r.zbuf, r.bary, r.dists};
      return outs[which];
    };
  };
  SECTION("silhouette") { CHECK_GRAD(field(0), {vt}, 1e-6, 1e-6, 1e-4); }
  SECTION("rgb") { CHECK_GRAD(field(1), {vt}, 1e-6, 1e-6, 1e-4); }
  SECTION("zbuf") { CHECK_GRAD(field(2), {vt}, 1e-6, 1e-6, 1e-4); }
  SECTION("bary") { CHECK_GRAD(field(3), {vt}, 1e-6, 1e-6, 1e-4); }
  SECTION("dists") { CHECK_GRAD(field(4), {vt}, 1e-6, 1e-6, 1e-4); }
  SECTION("rgb with respect to the colours, one frame [V, 3]") {
    Tensor col = m.colors.clone().requires_grad_();
    Tensor v1 = m.verts.clone().requires_grad_();
    CHECK_GRAD([&](const V& x) { return render(x[0], m.faces, x[1], c, o).rgb; }, {v1, col}, 1e-6, 1e-6, 1e-4);
  }
  SECTION("reference sigma, blur with clipped barycentrics, a light off-axis") {
    RenderOptions b = all_outputs();
    b.raster.blur_radius = 1e-3;
    b.shading.light_location = {1.0, 2.0, 1.5};
    b.shading.sigma = 5e-3;
    Tensor v1 = m.verts.clone().requires_grad_();
    CHECK_GRAD([&](const V& x) { return render(x[0], m.faces, m.colors, c, b).rgb; }, {v1}, 1e-6, 1e-6, 1e-4);
    CHECK_GRAD([&](const V& x) { return render(x[0], m.faces, m.colors, c, b).silhouette; }, {v1}, 1e-6, 1e-6, 1e-4);
    CHECK_GRAD([&](const V& x) { return render(x[0], m.faces, m.colors, c, b).bary; }, {v1}, 1e-6, 1e-6, 1e-4);
    RenderOptions ref = all_outputs();
    CHECK_GRAD([&](const V& x) { return render(x[0], m.faces, m.colors, c, ref).rgb; }, {v1}, 1e-6, 1e-6, 1e-4);
  }
  (void)nv;
}

TEST_CASE("anim.raster: vertex normals match PyTorch3D's area weighting") {
  // A unit right triangle in z = 0 facing +z (counter-clockwise seen from +z) and a second one
  // folded up: the shared vertices' normals are the normalised sum of the two face normals.
  Tensor v = from_vector<double>({0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1}, {4, 3});
  Tensor f = from_vector<int64_t>({0, 1, 2, 0, 3, 1}, {2, 3});
  Tensor n = vertex_normals(v, f);
  const double s = 1 / std::sqrt(2.0);
  CHECK(n.at({2, 2}) == Approx(1));   // only the flat face
  CHECK(n.at({3, 1}) == Approx(1));   // only the upright face: (v2 - v1) x (v0 - v1) = +y
  CHECK(n.at({0, 1}) == Approx(s));
  CHECK(n.at({0, 2}) == Approx(s));
}

TEST_CASE("anim.raster: a workspace reuses buffers without changing results") {
  SmallMesh m = small_mesh(21, 10);
  Camera c = named_view("front_left", 48);
  auto frames = [&](double s) { return stack({m.verts, mul(m.verts, s)}, 0); };
  // Gradients of a fixed weighting of every output, with or without a workspace.
  auto run = [&](const Tensor& verts, const std::shared_ptr<RenderWorkspace>& ws, Render* keep) {
    Tensor v = verts.clone().requires_grad_();
    Tensor col = m.colors.clone().requires_grad_();
    RenderOptions o = all_outputs();
    o.workspace = ws;
    Render r = render(v, m.faces, col, c, o);
    Generator g(5);
    Tensor loss = add(add(sum(mul(r.rgb, uniform(r.rgb.shape(), -1, 1, g, DType::F64))),
                          sum(mul(r.silhouette, uniform(r.silhouette.shape(), -1, 1, g, DType::F64)))),
                      sum(mul(r.zbuf, uniform(r.zbuf.shape(), -1, 1, g, DType::F64))));
    loss.backward();
    if (keep) *keep = r;
    return std::vector<Tensor>{r.rgb.detach().clone(), r.silhouette.detach().clone(), r.pix_to_face.clone(),
                               v.grad(), col.grad()};
  };
  auto ws = make_render_workspace();
  auto fresh_a = run(frames(0.9), nullptr, nullptr), fresh_b = run(frames(1.1), nullptr, nullptr);
  Render held;
  auto a1 = run(frames(0.9), ws, &held);
  const Tensor held_rgb = held.rgb.detach().clone();
  // The first render's images are still held: the second must not write into them.
  auto b1 = run(frames(1.1), ws, nullptr);
  CHECK(test::max_abs_diff(held.rgb, held_rgb) == 0);
  held = Render();
  // Now nothing holds them: reused, and still the same values as fresh buffers.
  auto a2 = run(frames(0.9), ws, nullptr);
  auto b2 = run(frames(1.1), ws, nullptr);
  for (size_t i = 0; i < fresh_a.size(); ++i) {
    CHECK(test::max_abs_diff(a1[i], fresh_a[i]) == 0);
    CHECK(test::max_abs_diff(a2[i], fresh_a[i]) == 0);
    CHECK(test::max_abs_diff(b1[i], fresh_b[i]) == 0);
    CHECK(test::max_abs_diff(b2[i], fresh_b[i]) == 0);
  }
  CHECK(test::max_abs_diff(fresh_a[1], fresh_b[1]) > 0);  // the two poses differ
  // Without pix_to_face the other images are unchanged.
  RenderOptions o = all_outputs();
  o.pix_to_face = false;
  o.workspace = ws;
  Render r = render(frames(0.9), m.faces, m.colors, c, o);
  CHECK_FALSE(r.pix_to_face.defined());
  CHECK(test::max_abs_diff(r.rgb, fresh_a[0]) == 0);
  CHECK_FALSE(render_reference(frames(0.9), m.faces, m.colors, c, o).pix_to_face.defined());
}
