#include <catch2/catch.hpp>

#include "cli_util.h"

#include <filesystem>
#include <string>

#include "fixtures.h"
#include "io/image.h"

namespace fs = std::filesystem;

namespace {

using pup::test::puppeteer;
using pup::test::Run;

fs::path scratch(const std::string& name) { return pup::test::scratch("cli_preview", name); }
const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";
bool has(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// Pixels of exactly this colour.
int count(const pup::io::Image& img, int r, int g, int b) {
  int n = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x)
      n += img.at(y, x, 0) == r && img.at(y, x, 1) == g && img.at(y, x, 2) == b;
  return n;
}

}  // namespace

TEST_CASE("cli.preview: rig --preview writes front, side and heat maps with the skeleton drawn") {
  fs::path dir = scratch("p");
  fs::remove_all(dir);
  Run r = puppeteer("rig '" + kCrow + "' -o '" + scratch("crow.glb").string() + "' --preview '" + dir.string() +
                    "' --json --quiet");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(has(r.out, "front.png"));
  int heat = 0;
  for (const auto& e : fs::directory_iterator(dir)) heat += e.path().filename().string().rfind("heat_", 0) == 0;
  CHECK(heat == 4);  // the 4 joints with the most weight by default
  for (const char* name : {"front.png", "side.png"}) {
    INFO(name);
    pup::io::Image img = pup::io::read_image((dir / name).string());
    CHECK(img.width == 512);
    CHECK(img.height == 512);
    CHECK(img.channels == 3);
    CHECK(count(img, 255, 140, 0) > 20);  // bone orange
    CHECK(count(img, 20, 90, 230) > 20);  // joint discs
    CHECK(count(img, 220, 20, 60) > 5);   // the root
    CHECK(count(img, 255, 255, 255) > 512 * 512 / 2);  // background around the bird
  }
}

TEST_CASE("cli.preview: chosen heat-map joints, and an unknown one is bad input") {
  fs::path dir = scratch("q");
  fs::remove_all(dir);
  Run r = puppeteer("rig '" + kCrow + "' -o '" + scratch("crow2.glb").string() + "' --preview '" + dir.string() +
                    "' --preview-joints root --quiet");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(fs::exists(dir / "heat_root.png"));
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir)) files += 1 + 0 * int(e.path().empty());
  CHECK(files == 3);
  Run bad = puppeteer("rig '" + kCrow + "' -o '" + scratch("crow3.glb").string() + "' --preview '" +
                      scratch("z").string() + "' --preview-joints nosuchjoint --quiet");
  CHECK(bad.code == 2);
  CHECK(has(bad.out, "nosuchjoint"));
}

TEST_CASE("cli.preview: shared options parse the same in every command") {
  // Missing values and bad integers are usage errors naming the command and the option.
  Run a = puppeteer("rig '" + kCrow + "' -o x.glb --threads");
  CHECK(a.code == 1);
  CHECK(has(a.out, "[rig] --threads needs a value"));
  Run b = puppeteer("skeleton '" + kCrow + "' -o x.txt --weights w --seed minus");
  CHECK(b.code == 1);
  CHECK(has(b.out, "[skeleton] --seed: got 'minus', expected an integer"));
  Run c = puppeteer("skin '" + kCrow + "' --joints 3");
  CHECK(c.code == 1);
  CHECK(has(c.out, "[skin] unknown option: got '--joints'"));
  Run d = puppeteer("rig '" + kCrow + "' -o x.glb --joints 0");
  CHECK(d.code == 1);
  CHECK(has(d.out, "--joints: got 0, expected 1..100000"));
  Run e = puppeteer("rig '" + kCrow + "' '" + kCrow + "' -o x.glb");
  CHECK(e.code == 1);
  CHECK(has(e.out, "expected one input mesh"));
  for (const char* cmd : {"rig", "skeleton", "skin", "inspect", "eval", "batch"}) {
    Run h = puppeteer(std::string(cmd) + " --help");
    INFO(cmd);
    CHECK(h.code == 0);
    CHECK(has(h.out, std::string("usage: puppeteer ") + cmd));
  }
}

TEST_CASE("cli.preview: neural skeleton and skin with --precision and --preview") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skeleton_tiny");
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  const std::string skel = pup::test::shared_dir() + "/fixtures/skeleton_tiny/weights.safetensors";
  const std::string skin = pup::test::shared_dir() + "/fixtures/skinning_tiny/weights.safetensors";
  const std::string fast = " --points 512 --resolution 48 --threads 1 --quiet --json";
  fs::path txt = scratch("n.txt"), glb = scratch("n.glb"), pd = scratch("np"), kd = scratch("kp");
  fs::remove_all(pd);
  fs::remove_all(kd);
  Run s = puppeteer("skeleton '" + kCrow + "' --weights '" + skel + "' -o '" + txt.string() + "' --precision bf16 --preview '" +
                    pd.string() + "'" + fast);
  INFO(s.out);
  REQUIRE(s.code == 0);
  CHECK(has(s.out, "\"precision\":\"bf16\""));
  CHECK(fs::exists(pd / "front.png"));
  CHECK(fs::exists(pd / "side.png"));
  CHECK(!fs::exists(pd / "heat_root.png"));  // no weights at this stage
  Run k = puppeteer("skin '" + kCrow + "' --skeleton '" + txt.string() + "' --weights '" + skin + "' -o '" + glb.string() +
                    "' --precision int8 --preview '" + kd.string() + "'" + fast);
  INFO(k.out);
  REQUIRE(k.code == 0);
  CHECK(has(k.out, "\"precision\":\"int8\""));
  int heat = 0;
  for (const auto& e : fs::directory_iterator(kd)) heat += e.path().filename().string().rfind("heat_", 0) == 0;
  CHECK(heat >= 1);
  CHECK(heat <= 4);
  Run bad = puppeteer("skeleton '" + kCrow + "' --weights '" + skel + "' -o '" + txt.string() + "' --precision f8");
  CHECK(bad.code == 1);
  CHECK(has(bad.out, "--precision: got 'f8', expected f32, bf16 or int8"));
}
