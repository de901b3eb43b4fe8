// Same inputs, seed and thread count: the same bytes. `puppeteer rig` on the bundled crow, twice
// with 2 threads and once with 1: the GLB and the rig txt are byte-identical across all three (the
// parallel loops write disjoint outputs and reduce in fixed chunks, so nothing may differ).
#include <catch2/catch.hpp>

#include <string>

#include "rel_util.h"

namespace fs = std::filesystem;

TEST_CASE("reliability.determinism: rig on the crow, twice and with 1 vs 2 threads, byte-identical") {
  const std::string crow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";
  fs::path d = pup::test::fresh_dir("determinism");
  std::string glb[3], txt[3];
  const char* threads[3] = {"2", "2", "1"};
  for (int k = 0; k < 3; ++k) {
    fs::path out = d / ("crow" + std::to_string(k) + ".glb"), rig = d / ("crow" + std::to_string(k) + ".txt");
    pup::test::ChildResult r = pup::test::run_puppeteer(
        {"rig", crow, "-o", out.string(), "--rig-txt", rig.string(), "--threads", threads[k], "--quiet"}, d / "log.txt");
    INFO(r.out);
    REQUIRE(r.code == 0);
    glb[k] = pup::test::slurp(out);
    txt[k] = pup::test::slurp(rig);
  }
  REQUIRE(glb[0].size() > 1000);
  REQUIRE(txt[0].find("joints ") == 0);
  CHECK(glb[0] == glb[1]);
  CHECK(txt[0] == txt[1]);
  CHECK(glb[0] == glb[2]);
  CHECK(txt[0] == txt[2]);
}
