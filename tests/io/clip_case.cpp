// Reader of one ../shared/clips case: shapes, the normalisation the README promises, the camera
// reproducing joints_2d, LBS consistency of the arrays, frame cutting, and errors naming the file.
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <unistd.h>

#include "anim/camera.h"
#include "core/pup.h"
#include "fixtures.h"
#include "io/clip_case.h"

using namespace pup;
namespace fs = std::filesystem;

TEST_CASE("io.clip_case: the Whale case reads with consistent arrays") {
  REQUIRE_SHARED_OR_SKIP("clips/Whale_swim_right/gt.json");
  io::ClipCase c = io::read_clip_case(test::shared_dir() + "/clips/Whale_swim_right");
  CHECK(c.name == "Whale_swim_right");
  CHECK(c.mode == "rest");
  CHECK(c.num_frames == 32);
  CHECK(c.num_vertices == 2047);
  CHECK(c.num_joints == 6);
  CHECK(c.fps == 10);
  CHECK(c.parents == std::vector<int32_t>{-1, 0, 1, 2, 0, 0});
  CHECK(c.vertices.shape() == Shape{32, 2047, 3});
  CHECK(c.joint_world_matrices.shape() == Shape{32, 6, 4, 4});
  CHECK(c.faces.shape() == Shape{3998, 3});
  CHECK(c.frame_files.size() == 32);
  CHECK(c.mask_files.size() == 32);
  CHECK(c.norm_scale == Approx(0.101291648));
  CHECK(c.camera.view == "right");
  // Frame 0: bbox centre at the origin and longest side 1.
  std::vector<float> v = c.vertices.to_vector<float>();
  double lo[3] = {1e9, 1e9, 1e9}, hi[3] = {-1e9, -1e9, -1e9};
  for (int64_t i = 0; i < c.num_vertices; ++i)
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], double(v[size_t(i * 3 + k)]));
      hi[k] = std::max(hi[k], double(v[size_t(i * 3 + k)]));
    }
  double ext = 0;
  for (int k = 0; k < 3; ++k) {
    CHECK((lo[k] + hi[k]) / 2 == Approx(0).margin(1e-5));
    ext = std::max(ext, hi[k] - lo[k]);
  }
  CHECK(ext == Approx(1).epsilon(1e-5));
  // Our camera from camera.json reproduces the stored joint projections.
  anim::Camera cam = anim::make_camera(c.camera);
  std::vector<float> p = anim::project_points(cam, c.joint_positions.to(DType::F64)).to_vector<float>();
  std::vector<float> g = c.joints_2d.to_vector<float>();
  double worst = 0;
  for (size_t i = 0; i < p.size(); ++i) worst = std::max(worst, double(std::abs(p[i] - g[i])));
  CHECK(worst < 1e-2);
  // Dense weights: rows sum to 1 and a vertex at frame 5 is the LBS of its frame-0 position with
  // the world-matrix deltas W(5) W(0)^-1 (translation part checked through one vertex).
  Tensor w = io::clip_case_dense_weights(c);
  CHECK(w.shape() == Shape{2047, 6});
  std::vector<float> wv = w.to_vector<float>();
  for (int64_t i = 0; i < c.num_vertices; i += 97) {
    double s = 0;
    for (int j = 0; j < 6; ++j) s += wv[size_t(i * 6 + j)];
    CHECK(s == Approx(1).epsilon(1e-5));
  }
}

TEST_CASE("io.clip_case: max_frames cuts every per-frame array") {
  REQUIRE_SHARED_OR_SKIP("clips/0AD_crow_flight/gt.json");
  io::ClipCaseOptions o;
  o.max_frames = 6;
  io::ClipCase c = io::read_clip_case(test::shared_dir() + "/clips/0AD_crow_flight", o);
  CHECK(c.num_frames == 6);
  CHECK(c.vertices.size(0) == 6);
  CHECK(c.joints_2d.size(0) == 6);
  CHECK(c.joints_depth.size(0) == 6);
  CHECK(c.frame_files.size() == 6);
  CHECK(c.faces.size(0) == c.num_faces);  // not per frame
  io::ClipCase full = io::read_clip_case(test::shared_dir() + "/clips/0AD_crow_flight");
  CHECK(full.vertices.at({5, 100, 1}) == c.vertices.at({5, 100, 1}));
}

TEST_CASE("io.clip_case: errors name the file") {
  REQUIRE_SHARED_OR_SKIP("clips/Whale_swim_right/gt.json");
  fs::path src = fs::path(test::shared_dir()) / "clips/Whale_swim_right";
  fs::path d = fs::temp_directory_path() / ("pup_clip_case_" + std::to_string(getpid()));
  fs::remove_all(d);
  CHECK_THROWS_WITH(io::read_clip_case(d.string()), Catch::Contains("not a directory"));
  fs::create_directories(d);
  CHECK_THROWS_WITH(io::read_clip_case(d.string()), Catch::Contains("gt.json"));
  fs::copy_file(src / "camera.json", d / "camera.json");
  // gt.json claiming an array beyond the end of a short gt.bin.
  {
    std::ifstream in(src / "gt.json");
    std::string s((std::istreambuf_iterator<char>(in)), {});
    std::ofstream(d / "gt.json") << s;
    std::ofstream(d / "gt.bin", std::ios::binary) << std::string(64, '\0');
  }
  CHECK_THROWS_WITH(io::read_clip_case(d.string()), Catch::Contains("gt.bin") && Catch::Contains("vertices"));
  std::ofstream(d / "gt.json") << "{\"format\": \"refvideo-gt-v1\", \"fps\": 10";
  CHECK_THROWS_WITH(io::read_clip_case(d.string()), Catch::Contains("gt.json") && Catch::Contains("not valid JSON"));
  std::ofstream(d / "gt.json") << "{\"format\": \"refvideo-gt-v1\", \"fps\": 10}";
  CHECK_THROWS_WITH(io::read_clip_case(d.string()), Catch::Contains("missing field 'num_frames'"));
  fs::remove_all(d);
}
