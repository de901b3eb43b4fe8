// `puppeteer demo`: the bundled crow rigged, its clip rendered as a video, and the rig animated
// from it, all written into one folder that opens in any viewer.
#include <catch2/catch.hpp>

#include <filesystem>

#include "cli/cli_util.h"
#include "io/gltf.h"
#include "io/image.h"

namespace fs = std::filesystem;
using namespace pup;

TEST_CASE("cli.demo: rigs and animates the bundled crow into one folder") {
  const fs::path dir = test::scratch("demo", "out");
  fs::remove_all(dir);
  auto r = test::puppeteer("demo --frames 5 --size 64 --iters 20 --quiet -o " + dir.string());
  INFO(r.out);
  REQUIRE(r.code == 0);
  for (const char* f : {"rigged.glb", "rig.txt", "previews/front.png", "previews/side.png", "video/frame_0000.png",
                        "video/frame_0004.png", "animated.glb", "anim_previews/compare.png", "anim_previews/frames.png"})
    CHECK(fs::exists(dir / f));
  CHECK(!fs::exists(dir / "video/frame_0005.png"));
  io::Image frame = io::read_image((dir / "video/frame_0002.png").string());
  CHECK(frame.width == 64);
  int64_t dark = 0;  // the rendered crow, grey on white
  for (size_t i = 0; i < frame.pixels.size(); i += 3) dark += frame.pixels[i] < 200;
  CHECK(dark > 20);
  io::GltfModel g = io::read_gltf((dir / "animated.glb").string());
  REQUIRE(g.animations.size() == 1);
  CHECK(g.animations[0].num_frames() == 5);
  CHECK(g.skeleton.num_joints() == io::read_gltf((dir / "rigged.glb").string()).skeleton.num_joints());
}

TEST_CASE("cli.demo: usage errors exit 1") {
  CHECK(test::puppeteer("demo --frames 1").code == 1);
  CHECK(test::puppeteer("demo stray").code == 1);
  CHECK(test::puppeteer("demo --help").code == 0);
}
