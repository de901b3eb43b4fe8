#include <catch2/catch.hpp>

#include <cmath>
#include <fstream>
#include <iterator>

#include <nlohmann/json.hpp>

#include "anim/camera.h"
#include "anim_test_util.h"
#include "core/pup.h"
#include "gradcheck.h"
#include "io/camera_json.h"

using namespace pup;
using namespace pup::anim;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {

// The reference's front.json and left.json camera files (Blender matrix_world and x_fov only).
const char* kFrontJson = R"({"matrix_world": [[1.0, 0.0, 0.0, 0.0], [0.0, -4.371138828673793e-08, -1.0, -2.0],
  [0.0, 1.0, -4.371138828673793e-08, 0.0], [0.0, 0.0, 0.0, 1.0]], "x_fov": 0.6911112070083618})";
const char* kLeftJson = R"({"matrix_world": [[7.549790126404332e-08, 7.549790126404332e-08, -1.0, -2.0],
  [-1.0, 5.6999328827277325e-15, -7.549790126404332e-08, 0.0], [0.0, 1.0, 7.549790126404332e-08, 0.0],
  [0.0, 0.0, 0.0, 1.0]], "x_fov": 0.6911112070083618})";

double max_diff(const std::array<double, 9>& a, const std::array<double, 9>& b) {
  double m = 0;
  for (size_t i = 0; i < 9; ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

}  // namespace

TEST_CASE("anim.camera: the front view maps world (0.3,0,0) to u = 680 at S = 960") {
  Camera c = named_view("front", 960);
  Tensor uv = project_points(c, from_vector<double>({0.3, 0, 0}, {1, 3}));
  CHECK(uv.at({0, 0}) == Approx(680).margin(1e-9));
  CHECK(uv.at({0, 1}) == Approx(480).margin(1e-9));
  CHECK(c.focal() == Approx(2.7777777).epsilon(1e-6));
  // World up is image up: +y lands above the centre row.
  CHECK(project_points(c, from_vector<double>({0, 0.3, 0}, {1, 3})).at({0, 1}) == Approx(280).margin(1e-9));
  CHECK_THROWS_WITH(named_view("top"), Catch::Contains("view: got 'top', expected one of front, back"));
}

TEST_CASE("anim.camera: the eight named views match the spec's rotation table") {
  const double h = 0.70710678;
  struct Row {
    const char* name;
    std::array<double, 9> R;
    std::array<double, 3> c;
  };
  const Row table[] = {
      {"front", {-1, 0, 0, 0, 1, 0, 0, 0, -1}, {0, 0, 2}},
      {"back", {1, 0, 0, 0, 1, 0, 0, 0, 1}, {0, 0, -2}},
      {"left", {0, 0, -1, 0, 1, 0, 1, 0, 0}, {-2, 0, 0}},
      {"right", {0, 0, 1, 0, 1, 0, -1, 0, 0}, {2, 0, 0}},
      {"front_left", {-h, 0, -h, 0, 1, 0, h, 0, -h}, {-1.41421356, 0, 1.41421356}},
      {"front_right", {-h, 0, h, 0, 1, 0, -h, 0, -h}, {1.41421356, 0, 1.41421356}},
      {"back_left", {h, 0, -h, 0, 1, 0, h, 0, h}, {-1.41421356, 0, -1.41421356}},
      {"back_right", {h, 0, h, 0, 1, 0, -h, 0, h}, {1.41421356, 0, -1.41421356}},
  };
  CHECK(view_names().size() == 8);
  for (const Row& r : table) {
    INFO(r.name);
    Camera c = named_view(r.name);
    CHECK(max_diff(c.R, r.R) < 1e-8);
    for (int k = 0; k < 3; ++k) {
      CHECK(c.center()[size_t(k)] == Approx(r.c[size_t(k)]).margin(1e-8));
      CHECK(c.T[size_t(k)] == Approx(k == 2 ? 2.0 : 0.0).margin(1e-12));
    }
    // Every view looks at the origin: it projects to the image centre at depth 2.
    Tensor o = transform_points_screen(c, zeros({1, 3}, DType::F64));
    CHECK(o.at({0, 0}) == Approx(256).margin(1e-9));
    CHECK(o.at({0, 1}) == Approx(256).margin(1e-9));
  }
}

TEST_CASE("anim.camera: the reference's Blender camera files") {
  Camera front = make_camera(io::parse_camera_json(kFrontJson, "front.json"));
  CHECK(max_diff(front.R, named_view("front").R) < 1e-7);
  CHECK(front.fov_deg == Approx(39.597755).epsilon(1e-7));
  Camera left = make_camera(io::parse_camera_json(kLeftJson, "left.json"));
  CHECK(max_diff(left.R, named_view("left").R) < 1e-7);
  CHECK(left.center()[0] == Approx(-2).margin(1e-6));
  CHECK_THROWS_WITH(io::parse_camera_json(R"({"matrix_world": [[1, 0], [0, 1]], "x_fov": 0.7})", "bad.json"),
                    Catch::Contains("matrix_world: got [[1,0],[0,1]], expected 4 rows of 4 numbers"));
  CHECK_THROWS_WITH(io::parse_camera_json(R"({"view": 3})", "bad.json"),
                    Catch::Contains("[io.camera_json bad.json] view: got number, expected a string"));
  CHECK_THROWS_WITH(make_camera(io::parse_camera_json("{}", "empty.json")), Catch::Contains("got no rotation"));
  // The clips' GL matrix, position and P3D R/T all describe the same camera.
  CameraDesc gl;
  gl.world_to_camera_gl = std::array<double, 16>{0, 0, -1, 0, 0, 1, 0, 0, 1, 0, 0, -2, 0, 0, 0, 1};
  CHECK(max_diff(make_camera(gl).R, named_view("right").R) < 1e-12);
  CameraDesc pos;
  pos.position = std::array<double, 3>{2, 0, 0};
  CHECK(max_diff(make_camera(pos).R, named_view("right").R) < 1e-12);
}

TEST_CASE("anim.camera: golden projections of animation_small") {
  REQUIRE_SHARED_OR_SKIP("fixtures/animation_small");
  TensorMap ex = test::load_fixture("animation_small", "expected.safetensors");
  Camera c = make_camera(io::parse_camera_json(kFrontJson, "front.json"));
  c.width = c.height = 960;
  // The fixture's R is PyTorch3D's row-vector matrix, our R transposed.
  std::array<double, 9> Rt;
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) Rt[size_t(3 * r + k)] = c.R[size_t(3 * k + r)];
  auto cam_R = ex.at("cam_R").to_vector<double>(), cam_T = ex.at("cam_T").to_vector<double>();
  for (size_t i = 0; i < 9; ++i) CHECK(Rt[i] == Approx(cam_R[i]).margin(1e-7));
  for (size_t i = 0; i < 3; ++i) CHECK(c.T[i] == Approx(cam_T[i]).margin(1e-7));
  auto full = c.full_projection_rowvec();
  Tensor full_t = from_vector<double>(std::vector<double>(full.begin(), full.end()), {4, 4});
  CHECK_CLOSE("cam_full_transform", full_t, ex.at("cam_full_transform"), 1e-5, 0);
  Tensor pw = ex.at("proj_points_world");
  Tensor screen = transform_points_screen(c, pw);
  CHECK_CLOSE("proj_points_screen u,v", slice(screen, 1, 0, 2), slice(ex.at("proj_points_screen"), 1, 0, 2), 1e-2, 0);
  CHECK_CLOSE("proj_points_screen z", select(screen, 1, 2), select(ex.at("proj_points_screen"), 1, 2), 1e-5, 0);
  CHECK_CLOSE("proj_points_project_points", project_points(c, pw), ex.at("proj_points_project_points"), 1e-2, 0);
  // The named front view (no Blender rounding) agrees to well below the tolerance.
  CHECK(test::max_abs_diff(project_points(named_view("front", 960), pw), ex.at("proj_points_project_points")) < 1e-3);
  // The fixture's reprojection loss of the animated joints (tracks and visibility are inputs):
  // per frame sum_j vis_j |proj - track|^2 / sum vis, averaged over frames.
  Tensor vis = ex.at("reproj_vis");
  Tensor d2 = sum(square(sub(project_points(c, ex.at("joint_positions")), ex.at("reproj_tracks"))), {-1});
  Tensor loss = mean(div(sum(mul(d2, vis), {1}), sum(vis)));
  CHECK(loss.item() == Approx(ex.at("reproj_loss").item()).epsilon(1e-5));
  // NDC is the screen mapping undone.
  Tensor ndc = transform_points_ndc(c, pw);
  CHECK(test::max_abs_diff(mul(rsub(1.0, select(ndc, 1, 0)), 480.0), select(screen, 1, 0)) < 1e-3);
}

TEST_CASE("anim.camera: clip cameras reproduce the ground-truth joint tracks") {
  REQUIRE_SHARED_OR_SKIP("clips/Fox_Run_right");
  for (const char* name : {"Fox_Walk", "Fox_Run_right", "Whale_swim_right", "RobotExpressive_Dance_clipstart"}) {
    INFO(name);
    const std::string dir = test::shared_dir() + "/clips/" + name;
    CameraDesc d = io::read_camera_json(dir + "/camera.json");
    Camera c = make_camera(d);
    CHECK(c.width == 512);
    CHECK(d.light_position.has_value());
    auto gt = nlohmann::json::parse(std::ifstream(dir + "/gt.json"));
    std::ifstream f(dir + "/gt.bin", std::ios::binary);
    std::vector<char> bin((std::istreambuf_iterator<char>(f)), {});
    auto array = [&](const char* a, const Shape& s) {
      const float* p = reinterpret_cast<const float*>(bin.data() + gt["arrays"][a]["offset"].get<size_t>());
      return from_vector<float>(std::vector<float>(p, p + shape_numel(s)), s);
    };
    const int64_t T = gt["num_frames"], J = gt["num_joints"];
    Tensor joints = array("joint_positions", {T, J, 3}), uv = array("joints_2d", {T, J, 2});
    CHECK_CLOSE("joints_2d", project_points(c, joints), uv, 2e-3, 0);
    // The same camera through the named view (the json says which).
    CHECK(test::max_abs_diff(project_points(named_view(d.view, 512), joints), uv) < 2e-3);
  }
}

TEST_CASE("anim.camera: gradient checks of the projections") {
  Camera c = named_view("front_left", 64);
  c.fov_deg = 50;
  c.aspect = 1.25;
  // Points in front of the camera; given [3, N] and transposed inside (non-contiguous).
  Tensor p = rand64({3, 5}, 41, -0.5, 0.5);
  CHECK_GRAD([&](const V& x) { return transform_points_view(c, t(x[0])); }, {p});
  CHECK_GRAD([&](const V& x) { return transform_points_ndc(c, t(x[0])); }, {p});
  CHECK_GRAD([&](const V& x) { return transform_points_screen(c, t(x[0])); }, {p});
  CHECK_GRAD([&](const V& x) { return project_points(c, t(x[0])); }, {p});
  // Broadcast in through expand: the gradient sums over the copies.
  Tensor one = rand64({1, 3}, 42, -0.3, 0.3);
  CHECK_GRAD([&](const V& x) { return project_points(c, expand(x[0], {4, 3})); }, {one});
}
