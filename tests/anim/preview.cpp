#include <catch2/catch.hpp>

#include <cmath>

#include "anim/preview.h"
#include "core/tensor.h"

using namespace pup;
using namespace pup::anim;

namespace {

// A square of side 2s in the plane z, facing +Z (counter-clockwise seen from the front camera).
rig::Mesh quad(float cx, float cy, float z, float s) {
  rig::Mesh m;
  m.positions = {{cx - s, cy - s, z}, {cx + s, cy - s, z}, {cx + s, cy + s, z}, {cx - s, cy + s, z}};
  m.triangles = {{0, 1, 2}, {0, 2, 3}};
  return m;
}

rig::Skeleton two_joints(rig::Vec3 a, rig::Vec3 b) {
  rig::Skeleton s;
  s.names = {"root", "tip"};
  s.joints = {a, b};
  s.parents = {-1, 0};
  return s;
}

PreviewFrame identity_frame() { return PreviewFrame{}; }

}  // namespace

TEST_CASE("anim.preview: project_point agrees with the camera's differentiable projection") {
  Camera cam = named_view("front_right", 256);
  PreviewFrame f;
  f.center = {0.1, -0.2, 0.05};
  f.scale = 0.5;
  std::vector<rig::Vec3> pts = {{0.3f, 0.1f, -0.2f}, {-0.4f, 0.5f, 0.6f}, {0.0f, 0.0f, 0.0f}};
  std::vector<double> world;
  for (const auto& p : pts)
    for (double v : f.apply(p)) world.push_back(v);
  std::vector<double> uv = project_points(cam, from_vector<double>(world, {3, 3}, DType::F64)).to_vector<double>();
  for (size_t i = 0; i < pts.size(); ++i) {
    auto q = project_point(cam, f, pts[i]);
    CHECK(q[0] == Approx(uv[2 * i]).margin(1e-6));
    CHECK(q[1] == Approx(uv[2 * i + 1]).margin(1e-6));
    CHECK(q[2] > 0);
  }
  // The front camera looks down -Z from +Z: the origin lands in the image centre.
  auto c = project_point(named_view("front", 100), identity_frame(), {0, 0, 0});
  CHECK(c[0] == Approx(50));
  CHECK(c[1] == Approx(50));
  CHECK(c[2] == Approx(2));
  // World +X is image right (the camera's +X is left, it faces the other way) and +Y is up.
  auto r = project_point(named_view("front", 100), identity_frame(), {0.2f, 0.1f, 0});
  CHECK(r[0] > 50);
  CHECK(r[1] < 50);
}

TEST_CASE("anim.preview: preview_frame centres the box and fixes its diagonal") {
  std::vector<rig::Vec3> p = {{10, 20, 30}, {13, 24, 30}};
  PreviewFrame f = preview_frame(p);
  CHECK(f.center[0] == Approx(11.5));
  CHECK(f.center[1] == Approx(22));
  CHECK(f.scale == Approx(1.3 / 5.0));
  auto a = f.apply(p[0]), b = f.apply(p[1]);
  CHECK(std::hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]) == Approx(1.3));
}

TEST_CASE("anim.preview: joint discs, root and bones land at their projections") {
  Camera cam = named_view("front", 200);
  RgbImage img(200, 200);
  rig::Skeleton s = two_joints({-0.3f, 0, 0}, {0.3f, 0.2f, 0});
  SkeletonStyle st;
  draw_skeleton(img, s, cam, identity_frame(), st);
  auto pr = project_point(cam, identity_frame(), s.joints[0]);
  auto pt = project_point(cam, identity_frame(), s.joints[1]);
  auto at = [&](double u, double v) { return img.get(int(std::floor(v)), int(std::floor(u))); };
  CHECK(at(pr[0], pr[1]) == st.root);
  CHECK(at(pt[0], pt[1]) == st.joint);
  // The bone's midpoint, away from both discs.
  CHECK(at((pr[0] + pt[0]) / 2, (pr[1] + pt[1]) / 2) == st.bone);
  // The root ring is dark, just outside the root disc.
  Rgb ring = at(pr[0] + 1.5 * st.joint_radius + 1.5, pr[1]);
  CHECK(int(ring[0]) + ring[1] + ring[2] < 3 * 120);
  // Far from the skeleton the background is untouched.
  CHECK(img.get(5, 5) == Rgb{255, 255, 255});
  CHECK(img.get(190, 100) == Rgb{255, 255, 255});
  // Anti-aliasing: at a disc's edge the colour is a mix, neither the joint's nor white.
  Rgb edge = at(pt[0] + st.joint_radius, pt[1]);
  CHECK(edge != st.joint);
  CHECK(edge != Rgb{255, 255, 255});
}

TEST_CASE("anim.preview: render_mesh shades a facing quad and records its depth") {
  Camera cam = named_view("front", 64);
  rig::Mesh m = quad(0, 0, 0.25f, 0.3f);
  MeshImage mi = render_mesh(m, cam, identity_frame());
  Rgb centre = mi.image.get(32, 32);
  // Grey 0.78 lit head-on: ambient 0.45 + diffuse 0.55 -> 0.78, plus a little specular.
  CHECK(int(centre[0]) == int(centre[1]));
  CHECK(int(centre[1]) == int(centre[2]));
  CHECK(centre[0] >= 195);
  CHECK(centre[0] <= 225);
  CHECK(mi.image.get(1, 1) == Rgb{255, 255, 255});
  CHECK(mi.depth[32 * 64 + 32] == Approx(1.75).margin(1e-4));
  CHECK(mi.depth[1 * 64 + 1] == -1.0f);
}

TEST_CASE("anim.preview: a heat map is hot where the weight is 1 and cold where it is 0") {
  rig::Mesh m = quad(-0.3f, 0, 0, 0.2f), right = quad(0.3f, 0, 0, 0.2f);
  for (auto t : right.triangles) m.triangles.push_back({t[0] + 4, t[1] + 4, t[2] + 4});
  m.positions.insert(m.positions.end(), right.positions.begin(), right.positions.end());
  rig::SkinWeights w;
  w.num_vertices = 8;
  w.num_joints = 2;
  w.w.assign(16, 0.0f);
  for (int v = 0; v < 4; ++v) w.at(v, 0) = 1, w.at(v + 4, 1) = 1;
  Camera cam = named_view("front", 100);
  MeshImage mi = render_mesh(m, cam, identity_frame(), weight_colors(w, 0, Colormap::Turbo));
  auto l = project_point(cam, identity_frame(), {-0.3f, 0, 0}), r = project_point(cam, identity_frame(), {0.3f, 0, 0});
  Rgb hot = mi.image.get(int(l[1]), int(l[0])), cold = mi.image.get(int(r[1]), int(r[0]));
  INFO("hot " << int(hot[0]) << "," << int(hot[1]) << "," << int(hot[2]) << " cold " << int(cold[0]) << ","
              << int(cold[1]) << "," << int(cold[2]));
  CHECK(hot[0] > 2 * hot[2]);    // turbo(1) is dark red
  CHECK(int(cold[0]) + cold[1] + cold[2] < 150);  // turbo(0) is nearly black
  CHECK(int(hot[0]) > int(cold[0]) + 50);
  // The default map, viridis: yellow where hot, violet where cold.
  MeshImage vi = render_mesh(m, cam, identity_frame(), weight_colors(w, 0));
  Rgb vhot = vi.image.get(int(l[1]), int(l[0])), vcold = vi.image.get(int(r[1]), int(r[0]));
  CHECK(vhot[0] > 2 * vhot[2]);
  CHECK(vhot[1] > 2 * vhot[2]);
  CHECK(vcold[2] > vcold[1]);
  CHECK(vcold[0] > vcold[1]);
  CHECK_THROWS_WITH(weight_colors(w, 2), Catch::Contains("joint"));
}

TEST_CASE("anim.preview: colormaps match their published end points") {
  rig::Vec3 v0 = colormap(0, Colormap::Viridis), v1 = colormap(1, Colormap::Viridis), vh = colormap(0.5);
  CHECK(v0[0] == Approx(0.267).margin(2e-3));
  CHECK(v0[2] == Approx(0.329).margin(2e-3));
  CHECK(v1[0] == Approx(0.993).margin(2e-3));
  CHECK(v1[1] == Approx(0.906).margin(2e-3));
  CHECK(vh[1] == Approx(0.567).margin(2e-3));  // #21918c
  // Viridis gets brighter all the way (its point: perceptually ordered).
  double prev = -1;
  for (int i = 0; i <= 20; ++i) {
    rig::Vec3 c = colormap(i / 20.0);
    double y = 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
    CHECK(y > prev);
    prev = y;
  }
  rig::Vec3 t0 = colormap(0, Colormap::Turbo), t1 = colormap(1, Colormap::Turbo), tm = colormap(0.5, Colormap::Turbo);
  CHECK(t0[0] < 0.25f);  // the polynomial fit's dark end (the table's is (0.19, 0.07, 0.23))
  CHECK(t0[1] < 0.25f);
  CHECK(t0[2] < 0.25f);
  CHECK(t1[0] > 5 * t1[2]);
  CHECK(tm[1] > tm[0]);
  CHECK(tm[1] > tm[2]);
  CHECK(colormap(-3)[0] == v0[0]);  // clamped
  CHECK(colormap(7)[1] == v1[1]);
}

TEST_CASE("anim.preview: heat_joints ranks by total weight") {
  rig::SkinWeights w;
  w.num_vertices = 3;
  w.num_joints = 4;
  w.w = {0.1f, 0.9f, 0, 0, 0.5f, 0.5f, 0, 0, 0, 0.2f, 0.8f, 0};
  CHECK(heat_joints(w, 4) == std::vector<int32_t>{1, 2, 0});  // joint 3 carries nothing
  CHECK(heat_joints(w, 1) == std::vector<int32_t>{1});
}

TEST_CASE("anim.preview: depth-aware bones behind the surface are drawn faint") {
  Camera cam = named_view("front", 100);
  rig::Mesh wall = quad(0, 0, 0.3f, 0.25f);  // in front of the joint at z = 0 seen from +Z
  MeshImage mi = render_mesh(wall, cam, identity_frame());
  rig::Skeleton s = two_joints({0, 0, 0}, {0.6f, 0, 0});
  RgbImage top = mi.image, aware = mi.image;
  SkeletonStyle st;
  draw_skeleton(top, s, cam, identity_frame(), st);
  st.depth_aware = true;
  draw_skeleton(aware, s, cam, identity_frame(), st, &mi.depth);
  auto p = project_point(cam, identity_frame(), s.joints[0]);
  auto q = project_point(cam, identity_frame(), s.joints[1]);
  CHECK(top.get(int(p[1]), int(p[0])) == st.root);
  Rgb faint = aware.get(int(p[1]), int(p[0]));
  CHECK(faint != st.root);
  CHECK(faint != mi.image.get(int(p[1]), int(p[0])));
  CHECK(aware.get(int(q[1]), int(q[0])) == st.joint);  // the tip is out in the open
}

TEST_CASE("anim.preview: contact sheet lays frames out in a grid with labels") {
  std::vector<RgbImage> frames = {RgbImage(20, 10, {255, 0, 0}), RgbImage(20, 10, {0, 255, 0}),
                                  RgbImage(20, 10, {0, 0, 255})};
  RgbImage sheet = contact_sheet(frames, 2);
  CHECK(sheet.width == 2 + 2 * 22);
  CHECK(sheet.height == 2 + 2 * 12);
  CHECK(sheet.get(2 + 5, 2 + 10) == Rgb{255, 0, 0});
  CHECK(sheet.get(2 + 5, 24 + 10) == Rgb{0, 255, 0});
  CHECK(sheet.get(14 + 5, 2 + 10) == Rgb{0, 0, 255});
  CHECK(sheet.get(14 + 5, 24 + 10) == Rgb{255, 255, 255});  // no fourth frame
  CHECK(sheet.get(0, 0) == Rgb{255, 255, 255});            // gutter
  RgbImage labelled = contact_sheet(frames, 3, {"12"});
  CHECK(labelled.width == 2 + 3 * 22);
  int black = 0;
  for (int y = 2; y < 9; ++y)
    for (int x = 2; x < 12; ++x) black += labelled.get(y, x) == Rgb{0, 0, 0};
  CHECK(black >= 10);  // "1" and "2" in the 3x5 font
  CHECK(labelled.get(8, 20) == Rgb{255, 0, 0});  // the frame shows beside the label
  frames.push_back(RgbImage(5, 5));
  CHECK_THROWS_WITH(contact_sheet(frames), Catch::Contains("frame size"));
}
