// The animation setup shared by `puppeteer animate` and the embedding API: frames decoded in
// memory become exactly what read_frames makes of the files, and the rig conversion binds
// unweighted vertices and normalises the model as the optimiser expects.
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>

#include <unistd.h>

#include "fixtures.h"
#include "io/animate_job.h"
#include "io/frames.h"
#include "io/image.h"

using namespace pup;
namespace fs = std::filesystem;

namespace {

std::vector<io::Image> read_all(const std::vector<std::string>& files, int channels) {
  std::vector<io::Image> out;
  for (const std::string& f : files) out.push_back(io::convert_channels(io::read_image(f), channels));
  return out;
}

void check_same(const io::VideoFrames& a, const io::VideoFrames& b) {
  REQUIRE(a.rgb.shape() == b.rgb.shape());
  CHECK(a.rgb.to_vector<float>() == b.rgb.to_vector<float>());
  CHECK(a.mask.to_vector<float>() == b.mask.to_vector<float>());
  CHECK(a.mask_source == b.mask_source);
  CHECK(a.already_over_white == b.already_over_white);
  CHECK(a.scale == b.scale);
  CHECK(a.pad_x == b.pad_x);
  CHECK(a.pad_y == b.pad_y);
}

}  // namespace

TEST_CASE("io.animate_job: frames in memory give what read_frames gives for the files") {
  REQUIRE_SHARED_OR_SKIP("clips/Fox_Walk/frames");
  const std::string dir = test::shared_dir() + "/clips/Fox_Walk";
  fs::path tmp = fs::temp_directory_path() / ("pup_animate_job_" + std::to_string(::getpid()));
  fs::create_directories(tmp / "frames");
  fs::create_directories(tmp / "masks");
  // Three frames, cropped to a non-square size so that padding is exercised, and RGB (no alpha)
  // so that the white keying runs; the masks folder as masks.
  io::FrameOptions fo;
  fo.size = 40;
  io::VideoFrames full = io::read_frames(dir + "/frames", fo);
  std::vector<std::string> names;
  for (int t = 0; t < 3; ++t) {
    io::Image im = io::convert_channels(io::read_image(full.files[size_t(t)]), 3), crop = io::make_image(im.width, im.height / 2 + 7, 3);
    for (int y = 0; y < crop.height; ++y)
      for (int x = 0; x < crop.width; ++x)
        for (int c = 0; c < 3; ++c) crop.at(y, x, c) = im.at(y + im.height / 4, x, c);
    const std::string f = (tmp / "frames" / ("f" + std::to_string(t) + ".png")).string();
    io::write_png(f, crop);
    names.push_back(f);
    io::Image m = io::make_image(crop.width, crop.height, 1, 0);
    for (int y = 0; y < m.height; ++y)
      for (int x = m.width / 3; x < m.width / 2; ++x) m.at(y, x, 0) = 255;
    io::write_png((tmp / "masks" / ("m" + std::to_string(t) + ".png")).string(), m);
  }
  io::VideoFrames files = io::read_frames((tmp / "frames").string(), fo);
  io::VideoFrames mem = io::frames_from_images(read_all(files.files, 3), {}, fo, names);
  CHECK(files.mask_source == "white");
  CHECK(files.pad_y > 0);
  check_same(files, mem);
  CHECK(mem.files == names);
  // The same pixels as RGBA (what the API holds) change nothing.
  check_same(files, io::frames_from_images(read_all(files.files, 4), {}, fo));

  io::FrameOptions fm = fo;
  fm.masks_dir = (tmp / "masks").string();
  io::VideoFrames files_m = io::read_frames((tmp / "frames").string(), fm);
  std::vector<std::string> mask_files;
  for (const auto& e : fs::directory_iterator(tmp / "masks")) mask_files.push_back(e.path().string());
  std::sort(mask_files.begin(), mask_files.end());
  check_same(files_m, io::frames_from_images(read_all(files.files, 4), read_all(mask_files, 4), fo));

  // The clip's own RGBA frames (alpha keying, already over white).
  io::FrameOptions f3;
  f3.size = 32;
  f3.max_frames = 100;
  std::vector<std::string> first(full.files.begin(), full.files.begin() + 2);
  io::VideoFrames mem_alpha = io::frames_from_images(read_all(first, 4), {}, f3);
  io::VideoFrames all = io::read_frames(dir + "/frames", f3);
  io::keep_frames(all, 2);
  CHECK(all.mask_source == mem_alpha.mask_source);
  CHECK(all.rgb.to_vector<float>() == mem_alpha.rgb.to_vector<float>());
  CHECK(all.mask.to_vector<float>() == mem_alpha.mask.to_vector<float>());
  fs::remove_all(tmp);
}

TEST_CASE("io.animate_job: bad frames are refused with the frame named") {
  io::Image a = io::make_image(8, 6, 4, 255), b = io::make_image(6, 8, 4, 255);
  CHECK_THROWS_WITH(io::frames_from_images({}, {}, {}), Catch::Contains("frames: got 0"));
  CHECK_THROWS_WITH(io::frames_from_images({a, b}, {}, {}, {"one.png", "two.png"}),
                    Catch::Contains("'two.png' is 6x8, expected 8x6"));
  io::Image broken = a;
  broken.pixels.resize(5);
  CHECK_THROWS_WITH(io::frames_from_images({a, broken}, {}, {}), Catch::Contains("pixels: got 5 bytes"));
  CHECK_THROWS_WITH(io::frames_from_images({a, a}, {a}, {}), Catch::Contains("masks: got 1"));
  io::VideoFrames v = io::frames_from_images({a, a}, {}, {});
  CHECK_THROWS_WITH(io::keep_frames(v, 3), Catch::Contains("frames: got 3, expected 1..2"));
}

TEST_CASE("io.animate_job: the rig is normalised and unweighted vertices follow their nearest joint") {
  rig::Mesh m;
  m.positions = {{0, 0, 0}, {2, 0, 0}, {0, 4, 0}, {2, 4, 0}};
  m.triangles = {{0, 1, 2}, {1, 3, 2}};
  rig::Skeleton s;
  s.names = {"root", "top"};
  s.joints = {{1, 0, 0}, {1, 4, 0}};
  s.parents = {-1, 0};
  rig::SkinWeights w;
  w.num_vertices = 4;
  w.num_joints = 2;
  w.w = {2, 2, 0, 0, 0, 0, 0, 0};  // vertex 0 unnormalised, the rest unweighted
  io::AnimationRig r = io::animation_rig(m, s, w);
  CHECK(r.norm.scale == Approx(0.25));
  CHECK(r.norm.center[1] == Approx(2.0));
  CHECK(r.rm.weights.to_vector<float>() == std::vector<float>{0.5f, 0.5f, 1, 0, 0, 1, 0, 1});
  std::vector<float> v = r.rm.vertices.to_vector<float>();
  CHECK(v[1] == Approx(-0.5f));  // (0 - 2) * 0.25
  CHECK(v[10] == Approx(0.5f));
  CHECK(r.rm.kin.rest_joints[4] == Approx(0.5));  // joint 1's y
  CHECK(r.weights.w == w.w);                       // the GLB keeps the caller's weights
  CHECK(r.order == std::vector<int32_t>{0, 1});
  // Grey default albedo without materials.
  CHECK(r.rm.colors.to_vector<float>()[0] == Approx(0.8f));
}
