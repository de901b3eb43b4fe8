// Without a checkpoint, `skeleton` runs the geometric skeleton and `skin` runs bone heat on the
// given skeleton (keeping its joint names and order), so both work on a fresh machine.
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>

#include "cli/cli_util.h"
#include "io/gltf.h"
#include "io/rig_txt.h"

namespace fs = std::filesystem;
using namespace pup;

namespace {
const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";
}

TEST_CASE("cli.geometric: skeleton without weights is the geometric skeleton") {
  const fs::path txt = test::scratch("geometric", "crow_skeleton.txt");
  auto r = test::puppeteer("skeleton " + kCrow + " -o " + txt.string() + " --detail low --json");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("\"method\":\"geometric\"") != std::string::npos);
  io::RigTxt rig = io::read_rig_txt(txt.string());
  CHECK(rig.skeleton.num_joints() >= 5);
  auto more = test::puppeteer("skeleton " + kCrow + " -o " + test::scratch("geometric", "high.txt").string() +
                              " --detail high --quiet");
  REQUIRE(more.code == 0);
  CHECK(io::read_rig_txt(test::scratch("geometric", "high.txt").string()).skeleton.num_joints() >=
        rig.skeleton.num_joints());
}

TEST_CASE("cli.geometric: skin without weights runs bone heat on the user's skeleton, names and order kept") {
  const fs::path out = test::scratch("geometric", "crow_heat.glb");
  auto r = test::puppeteer("skin " + kCrow + " --skeleton " + kCrow + " -o " + out.string() + " --json");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("\"method\":\"geometric\"") != std::string::npos);
  io::GltfReadOptions ro;
  ro.animations = false;
  io::GltfModel artist = io::read_gltf(kCrow, ro), ours = io::read_gltf(out.string(), ro);
  REQUIRE(ours.skeleton.num_joints() == artist.skeleton.num_joints());
  for (int32_t j = 0; j < artist.skeleton.num_joints(); ++j) {
    CHECK(ours.skeleton.names[size_t(j)] == artist.skeleton.names[size_t(j)]);
    CHECK(ours.skeleton.parents[size_t(j)] == artist.skeleton.parents[size_t(j)]);
  }
  // Every vertex weighted, rows summing to 1, and the weights are not the artist's copied through.
  double worst = 0, diff = 0;
  for (int64_t v = 0; v < ours.weights.num_vertices; ++v) {
    double sum = 0;
    for (int32_t j = 0; j < ours.weights.num_joints; ++j) {
      sum += ours.weights.at(v, j);
      diff += std::abs(ours.weights.at(v, j) - artist.weights.at(v, j));
    }
    worst = std::max(worst, std::abs(sum - 1));
  }
  CHECK(worst < 1e-3);
  CHECK(diff > 1.0);
}
