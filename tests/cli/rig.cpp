#include <catch2/catch.hpp>

#include "cli_util.h"

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "io/gltf.h"

namespace fs = std::filesystem;

namespace {

using pup::test::puppeteer;
using pup::test::Run;

fs::path scratch(const std::string& name) { return pup::test::scratch("cli", name); }

const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";

}  // namespace

TEST_CASE("cli.rig: rigs the bundled sample into a GLB that reads back with a skin") {
  fs::path out = scratch("crow_rigged.glb"), txt = scratch("crow_rig.txt");
  Run r = puppeteer("rig '" + kCrow + "' -o '" + out.string() + "' --rig-txt '" + txt.string() + "' --quiet");
  INFO(r.out);
  REQUIRE(r.code == 0);
  pup::io::GltfModel m = pup::io::read_gltf(out.string());
  CHECK(m.skeleton.num_joints() >= 5);
  CHECK(m.weights.num_vertices == m.mesh.num_vertices());
  for (int64_t v = 0; v < m.weights.num_vertices; ++v) {
    double s = 0;
    for (int32_t j = 0; j < m.weights.num_joints; ++j) s += m.weights.at(v, j);
    CHECK(s == Approx(1.0).margin(1e-5));
  }
  std::ifstream t(txt);
  std::string first;
  std::getline(t, first);
  CHECK(first.rfind("joints ", 0) == 0);
}

TEST_CASE("cli.rig: same input gives the same bytes") {
  fs::path a = scratch("a.glb"), b = scratch("b.glb");
  REQUIRE(puppeteer("rig '" + kCrow + "' -o '" + a.string() + "' --quiet").code == 0);
  REQUIRE(puppeteer("rig '" + kCrow + "' -o '" + b.string() + "' --quiet --threads 1").code == 0);
  std::ifstream fa(a, std::ios::binary), fb(b, std::ios::binary);
  std::string sa((std::istreambuf_iterator<char>(fa)), {}), sb((std::istreambuf_iterator<char>(fb)), {});
  CHECK(!sa.empty());
  CHECK(sa == sb);
}

TEST_CASE("cli.rig: usage errors exit 1, bad input exits 2, the input is never overwritten") {
  CHECK(puppeteer("rig").code == 1);
  CHECK(puppeteer("rig '" + kCrow + "'").code == 1);  // no -o
  CHECK(puppeteer("rig '" + kCrow + "' -o x.glb --detail huge").code == 1);
  CHECK(puppeteer("nonsense").code == 1);
  Run missing = puppeteer("rig /nonexistent/mesh.obj -o '" + scratch("m.glb").string() + "'");
  CHECK(missing.code == 2);
  CHECK(missing.out.find("/nonexistent/mesh.obj") != std::string::npos);
  fs::path copy = scratch("input.glb");
  fs::copy_file(kCrow, copy, fs::copy_options::overwrite_existing);
  auto size = fs::file_size(copy);
  Run self = puppeteer("rig '" + copy.string() + "' -o '" + copy.string() + "' --quiet");
  CHECK(self.code == 2);
  CHECK(fs::file_size(copy) == size);
  fs::path bad = scratch("broken.obj");
  std::ofstream(bad) << "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n";
  Run nan = puppeteer("rig '" + bad.string() + "' -o '" + scratch("n.glb").string() + "'");
  CHECK(nan.code == 2);
  INFO(nan.out);
  CHECK(nan.out.find("broken.obj") != std::string::npos);
}

TEST_CASE("cli.demo: the engine demo trains and exits 0") {
  Run r = puppeteer("demo --engine --steps 60");
  INFO(r.out);
  CHECK(r.code == 0);
  CHECK(r.out.find("loss") != std::string::npos);
}
