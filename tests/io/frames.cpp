#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include "core/pup.h"
#include "fixtures.h"
#include "io/frames.h"
#include "io/image.h"
#include "io_test_util.h"

using namespace pup;
using pup::io::FrameOptions;
using pup::io::Image;
using pup::io::VideoFrames;
namespace fs = std::filesystem;

namespace {

// A w x h frame, white, with an opaque colour block [x0, x1) x [y0, y1).
Image block_frame(int w, int h, int channels, int x0, int y0, int x1, int y1, uint8_t r, uint8_t g, uint8_t b) {
  Image img = io::make_image(w, h, channels, 255);
  for (int y = y0; y < y1; ++y)
    for (int x = x0; x < x1; ++x) {
      img.at(y, x, 0) = r;
      if (channels >= 3) {
        img.at(y, x, 1) = g;
        img.at(y, x, 2) = b;
      }
    }
  return img;
}

std::string frame_path(const std::string& dir, int i) {
  char name[32];
  std::snprintf(name, sizeof name, "frame_%04d.png", i);
  return dir + "/" + name;
}

std::string error_of(const std::string& dir, const FrameOptions& o = {}) {
  try {
    io::read_frames(dir, o);
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

}  // namespace

TEST_CASE("io.frames: white-background RGB frames are sorted by name and keyed like the reference") {
  const std::string dir = test::scratch_dir("frames_white");
  // Written out of order; a text file in the folder is ignored.
  io::write_png(frame_path(dir, 1), block_frame(6, 6, 3, 0, 0, 3, 3, 10, 20, 30));
  io::write_png(frame_path(dir, 0), block_frame(6, 6, 3, 3, 3, 6, 6, 200, 100, 0));
  test::write_file(dir + "/notes.txt", "not a frame");
  // Keying is per pixel on every channel: 243/255 > 0.95 is background, 242/255 is not, and a
  // pixel with one channel below the threshold is foreground.
  Image f2 = io::make_image(6, 6, 3, 255);
  for (int c = 0; c < 3; ++c) f2.at(0, 0, c) = 243, f2.at(0, 1, c) = 242;
  f2.at(0, 2, 1) = 200;
  io::write_png(frame_path(dir, 2), f2);

  VideoFrames v = io::read_frames(dir);
  REQUIRE(v.files.size() == 3);
  CHECK(fs::path(v.files[0]).filename() == "frame_0000.png");
  CHECK(fs::path(v.files[2]).filename() == "frame_0002.png");
  CHECK(v.mask_source == "white");
  REQUIRE(v.rgb.shape() == Shape{3, 6, 6, 3});
  REQUIRE(v.mask.shape() == Shape{3, 6, 6});
  CHECK(v.rgb.dtype() == DType::F32);
  CHECK(v.rgb.at({0, 4, 4, 0}) == Approx(200 / 255.0));
  CHECK(v.rgb.at({0, 4, 4, 1}) == Approx(100 / 255.0));
  CHECK(v.rgb.at({1, 1, 2, 2}) == Approx(30 / 255.0));
  CHECK(v.rgb.at({1, 5, 5, 0}) == 1.0);
  CHECK(v.mask.at({0, 4, 4}) == 1.0);
  CHECK(v.mask.at({0, 1, 1}) == 0.0);
  CHECK(v.mask.at({1, 1, 1}) == 1.0);
  CHECK(v.mask.at({1, 4, 4}) == 0.0);
  CHECK(v.mask.at({2, 0, 0}) == 0.0);
  CHECK(v.mask.at({2, 0, 1}) == 1.0);
  CHECK(v.mask.at({2, 0, 2}) == 1.0);
  CHECK(v.mask.at({2, 0, 3}) == 0.0);
  CHECK(v.source_width == 6);
  CHECK(v.scale == 1.0);
  // A lower threshold moves the 242 pixel to the background.
  FrameOptions o;
  o.white_threshold = 0.9;
  CHECK(io::read_frames(dir, o).mask.at({2, 0, 1}) == 0.0);
}

TEST_CASE("io.frames: alpha gives the mask and RGB is composited over white") {
  const std::string dir = test::scratch_dir("frames_alpha");
  for (int t = 0; t < 2; ++t) {
    Image img = io::make_image(4, 4, 4, 0);  // transparent black background
    img.at(1, 1, 3) = 255;                   // opaque black
    img.at(1, 2, 3) = 128;                   // half-covered black
    img.at(2, 2, 0) = 255, img.at(2, 2, 1) = 255, img.at(2, 2, 2) = 255, img.at(2, 2, 3) = 255;  // opaque white
    io::write_png(frame_path(dir, t), img);
  }
  VideoFrames v = io::read_frames(dir);
  CHECK(v.mask_source == "alpha");
  CHECK(v.rgb.at({0, 0, 0, 0}) == 1.0);  // transparent black shows the white behind it
  CHECK(v.rgb.at({0, 1, 1, 0}) == 0.0);
  CHECK(v.rgb.at({0, 1, 2, 1}) == Approx(127 / 255.0));
  CHECK(v.mask.at({0, 0, 0}) == 0.0);
  CHECK(v.mask.at({0, 1, 1}) == 1.0);
  CHECK(v.mask.at({0, 1, 2}) == 1.0);  // alpha 128 counts as covered
  // An opaque white pixel is foreground by alpha although white keying would drop it.
  CHECK(v.mask.at({1, 2, 2}) == 1.0);

  CHECK_FALSE(v.already_over_white);  // transparent pixels are black: composite
  // Transparent pixels all white: the RGB is already over white and a half-covered dark pixel
  // keeps its colour (it already is the blend), while the mask still comes from alpha.
  const std::string d1 = test::scratch_dir("frames_over_white");
  Image ow = io::make_image(4, 4, 4, 255);
  for (size_t i = 3; i < ow.pixels.size(); i += 4) ow.pixels[i] = 0;
  ow.at(1, 1, 0) = 100, ow.at(1, 1, 1) = 100, ow.at(1, 1, 2) = 100, ow.at(1, 1, 3) = 128;
  io::write_png(frame_path(d1, 0), ow);
  VideoFrames o = io::read_frames(d1);
  CHECK(o.already_over_white);
  CHECK(o.mask_source == "alpha");
  CHECK(o.rgb.at({0, 1, 1, 0}) == Approx(100 / 255.0));
  CHECK(o.mask.at({0, 1, 1}) == 1.0);
  CHECK(o.mask.at({0, 0, 0}) == 0.0);

  // Opaque RGBA frames have a trivial alpha: the mask falls back to white keying.
  const std::string d2 = test::scratch_dir("frames_opaque_rgba");
  io::write_png(frame_path(d2, 0), block_frame(4, 4, 4, 0, 0, 2, 2, 0, 0, 0));
  VideoFrames w = io::read_frames(d2);
  CHECK(w.mask_source == "white");
  CHECK(w.mask.at({0, 0, 0}) == 1.0);
  CHECK(w.mask.at({0, 3, 3}) == 0.0);
  // Grey frames are read as RGB.
  const std::string d3 = test::scratch_dir("frames_gray");
  io::write_png(frame_path(d3, 0), block_frame(4, 4, 1, 0, 0, 2, 2, 51, 0, 0));
  VideoFrames g = io::read_frames(d3);
  CHECK(g.rgb.at({0, 0, 0, 2}) == Approx(0.2));
  CHECK(g.mask.at({0, 0, 0}) == 1.0);
}

TEST_CASE("io.frames: masks from a folder replace keying") {
  const std::string dir = test::scratch_dir("frames_masks");
  const std::string md = test::scratch_dir("frames_masks_m");
  for (int t = 0; t < 2; ++t) {
    io::write_png(frame_path(dir, t), io::make_image(4, 4, 3, 255));
    Image m = io::make_image(4, 4, 1, 0);
    m.at(t, t, 0) = 255;
    m.at(3, 0, 0) = 100;  // below half: background
    io::write_png(md + "/mask_" + std::to_string(t) + ".png", m);
  }
  FrameOptions o;
  o.masks_dir = md;
  VideoFrames v = io::read_frames(dir, o);
  CHECK(v.mask_source == "masks");
  CHECK(v.mask.at({0, 0, 0}) == 1.0);
  CHECK(v.mask.at({0, 1, 1}) == 0.0);
  CHECK(v.mask.at({1, 1, 1}) == 1.0);
  CHECK(v.mask.at({1, 3, 0}) == 0.0);
  CHECK(v.mask.at({0, 2, 2}) == 0.0);

  io::write_png(md + "/mask_2.png", io::make_image(4, 4, 1, 0));
  CHECK_THROWS_WITH(io::read_frames(dir, o), Catch::Contains("got 3 masks") && Catch::Contains("(2)"));
  fs::remove(md + "/mask_2.png");
  io::write_png(md + "/mask_1.png", io::make_image(5, 4, 1, 0));
  CHECK_THROWS_WITH(io::read_frames(dir, o), Catch::Contains("mask_1.png") && Catch::Contains("5x4"));
  o.masks_dir = md + "/missing";
  CHECK_THROWS_WITH(io::read_frames(dir, o), Catch::Contains("is not a folder"));
}

TEST_CASE("io.frames: non-square frames are padded white and centred, then resized") {
  const std::string dir = test::scratch_dir("frames_pad");
  // 8 wide, 4 high, all black: padded to 8x8 with two white rows above and below.
  io::write_png(frame_path(dir, 0), block_frame(8, 4, 3, 0, 0, 8, 4, 0, 0, 0));
  VideoFrames v = io::read_frames(dir);
  REQUIRE(v.rgb.shape() == Shape{1, 8, 8, 3});
  CHECK(v.pad_x == 0);
  CHECK(v.pad_y == 2);
  CHECK(v.source_width == 8);
  CHECK(v.source_height == 4);
  for (int y = 0; y < 8; ++y) {
    const bool inside = y >= 2 && y < 6;
    CHECK(v.rgb.at({0, y, 3, 1}) == (inside ? 0.0 : 1.0));
    CHECK(v.mask.at({0, y, 3}) == (inside ? 1.0 : 0.0));
  }
  // Resized to 4: each working pixel averages a 2x2 block; the map back is src = work * 2 - pad.
  FrameOptions o;
  o.size = 4;
  VideoFrames s = io::read_frames(dir, o);
  REQUIRE(s.rgb.shape() == Shape{1, 4, 4, 3});
  CHECK(s.scale == 2.0);
  CHECK(s.rgb.at({0, 0, 0, 0}) == 1.0);
  CHECK(s.rgb.at({0, 1, 0, 0}) == 0.0);
  CHECK(s.mask.at({0, 1, 2}) == 1.0);
  CHECK(s.mask.at({0, 3, 2}) == 0.0);

  // Tall frames pad left and right; transparent RGBA padding is background under alpha too.
  const std::string d2 = test::scratch_dir("frames_pad_tall");
  Image tall = io::make_image(2, 6, 4, 0);
  for (int y = 0; y < 6; ++y) tall.at(y, 0, 3) = 255;
  io::write_png(frame_path(d2, 0), tall);
  VideoFrames t = io::read_frames(d2);
  CHECK(t.mask_source == "alpha");
  CHECK(t.pad_x == 2);
  CHECK(t.mask.at({0, 3, 2}) == 1.0);
  CHECK(t.mask.at({0, 3, 3}) == 0.0);
  CHECK(t.mask.at({0, 3, 0}) == 0.0);
  CHECK(t.rgb.at({0, 3, 0, 0}) == 1.0);

  // Enlarging works too (bilinear): a 2x2 frame to 6x6.
  const std::string d3 = test::scratch_dir("frames_up");
  io::write_png(frame_path(d3, 0), block_frame(2, 2, 3, 0, 0, 1, 2, 0, 0, 0));
  o.size = 6;
  VideoFrames u = io::read_frames(d3, o);
  CHECK(u.rgb.shape() == Shape{1, 6, 6, 3});
  CHECK(u.rgb.at({0, 2, 0, 0}) == 0.0);
  CHECK(u.rgb.at({0, 2, 5, 0}) == 1.0);
  CHECK(u.mask.at({0, 2, 0}) == 1.0);
  CHECK(u.mask.at({0, 2, 5}) == 0.0);
}

TEST_CASE("io.frames: every error names the folder or the file") {
  const std::string empty_dir = test::scratch_dir("frames_empty");
  test::write_file(empty_dir + "/readme.txt", "x");
  CHECK_THAT(error_of(empty_dir), Catch::Contains("holds no PNG or JPEG images") && Catch::Contains("frames_empty"));
  CHECK_THAT(error_of(empty_dir + "/nope"), Catch::Contains("is not a folder"));

  const std::string dir = test::scratch_dir("frames_bad");
  io::write_png(frame_path(dir, 0), io::make_image(4, 4, 3, 255));
  io::write_png(frame_path(dir, 1), io::make_image(4, 5, 3, 255));
  CHECK_THAT(error_of(dir), Catch::Contains("frame_0001.png") && Catch::Contains("4x5") &&
                                Catch::Contains("expected 4x4"));
  io::write_png(frame_path(dir, 1), io::make_image(4, 4, 3, 255));
  test::write_file(frame_path(dir, 2), "garbage, not a png");
  CHECK_THAT(error_of(dir), Catch::Contains("frame_0002.png"));
  fs::remove(frame_path(dir, 2));
  CHECK(error_of(dir) == "no error");

  FrameOptions o;
  o.max_frames = 1;
  CHECK_THAT(error_of(dir, o), Catch::Contains("got 2 frames") && Catch::Contains("at most 1"));
  o = {};
  o.size = -3;
  CHECK_THAT(error_of(dir, o), Catch::Contains("size: got -3"));
  o = {};
  o.white_threshold = 1.5;
  CHECK_THAT(error_of(dir, o), Catch::Contains("white_threshold"));

  // One frame is a valid video.
  const std::string one = test::scratch_dir("frames_one");
  io::write_png(frame_path(one, 7), io::make_image(3, 3, 3, 0));
  VideoFrames v = io::read_frames(one);
  CHECK(v.rgb.shape() == Shape{1, 3, 3, 3});
  CHECK(v.mask.at({0, 1, 1}) == 1.0);
}

TEST_CASE("io.frames: a reference clip reads with alpha masks close to the shipped masks") {
  REQUIRE_SHARED_OR_SKIP("clips/Fox_Walk");
  const std::string dir = test::shared_dir() + "/clips/Fox_Walk";
  VideoFrames a = io::read_frames(dir + "/frames");
  FrameOptions o;
  o.masks_dir = dir + "/masks";
  VideoFrames m = io::read_frames(dir + "/frames", o);
  CHECK(a.mask_source == "alpha");
  CHECK(m.mask_source == "masks");
  REQUIRE(a.mask.shape() == Shape{32, 512, 512});
  CHECK(a.rgb.to_vector<float>() == m.rgb.to_vector<float>());
  // The alpha (MSAA coverage >= 1/2) and the pixel-centre masks differ only on boundary pixels.
  std::vector<float> ma = a.mask.to_vector<float>(), mm = m.mask.to_vector<float>();
  double inter = 0, uni = 0;
  for (size_t i = 0; i < ma.size(); ++i) {
    inter += ma[i] * mm[i];
    uni += std::max(ma[i], mm[i]);
  }
  std::printf("io.frames Fox_Walk: alpha mask IoU vs masks/ %.4f\n", inter / uni);
  // The clip's RGB is already over white (transparent pixels are white), so it is used as is:
  // compositing its MSAA edge pixels again would lighten them.
  CHECK(a.already_over_white);
  Image raw = io::read_image(a.files[0]);
  REQUIRE(raw.channels == 4);
  int64_t partial = 0, changed = 0;
  for (int y = 0; y < 512; ++y)
    for (int x = 0; x < 512; ++x) {
      partial += raw.at(y, x, 3) > 0 && raw.at(y, x, 3) < 255;
      for (int k = 0; k < 3; ++k) changed += a.rgb.at({0, y, x, k}) != float(raw.at(y, x, k)) / 255.f;
    }
  CHECK(partial > 100);
  CHECK(changed == 0);
  CHECK(inter / uni > 0.98);
  // Resized to 256 the clip keeps its foreground share.
  o.size = 256;
  VideoFrames h = io::read_frames(dir + "/frames", o);
  CHECK(h.scale == 2.0);
  double fa = 0, fh = 0;
  for (float x : mm) fa += x;
  for (float x : h.mask.to_vector<float>()) fh += x;
  CHECK(fh * 4 == Approx(fa).epsilon(0.05));
}
