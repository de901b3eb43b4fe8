#include <catch2/catch.hpp>

#include "cli_util.h"
#include "fixtures.h"

#include <filesystem>
#include <fstream>
#include <string>

#include "io/gltf.h"
#include "io/rig_txt.h"

namespace fs = std::filesystem;

namespace {

using pup::test::puppeteer;
using pup::test::Run;

fs::path scratch(const std::string& name) { return pup::test::scratch("cli_eval", name); }
const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";
bool has(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

double number_after(const std::string& s, const std::string& key) {
  size_t p = s.find("\"" + key + "\":");
  REQUIRE(p != std::string::npos);
  return std::stod(s.substr(p + key.size() + 3));
}

}  // namespace

TEST_CASE("cli.eval: the artist rig against itself scores perfectly, from GLB and from rig txt") {
  Run r = puppeteer("eval '" + kCrow + "' --ref '" + kCrow + "' --json");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(number_after(r.out, "cd_j2j") == Approx(0).margin(1e-9));
  CHECK(number_after(r.out, "cd_b2b") == Approx(0).margin(1e-9));
  CHECK(number_after(r.out, "precision") == Approx(100));
  CHECK(number_after(r.out, "recall") == Approx(100));
  CHECK(number_after(r.out, "l1") == Approx(0).margin(1e-6));
  CHECK(number_after(r.out, "deformation_error") == Approx(0).margin(1e-6));

  pup::io::GltfModel g = pup::io::read_gltf(kCrow);
  fs::path txt = scratch("crow.txt");
  pup::io::write_rig_txt(txt.string(), g.skeleton, &g.weights);
  Run t = puppeteer("eval '" + txt.string() + "' --ref '" + kCrow + "' --json");
  INFO(t.out);
  REQUIRE(t.code == 0);
  CHECK(number_after(t.out, "cd_j2j") == Approx(0).margin(1e-6));  // joints printed with 8 decimals
  CHECK(number_after(t.out, "l1") < 1e-4);                          // weights with 6

  // Moving a joint and swapping the weights of two joints shows up in the numbers.
  pup::rig::Skeleton s = g.skeleton;
  s.joints[1][1] += 0.3f;
  pup::rig::SkinWeights w = g.weights;
  for (int64_t v = 0; v < w.num_vertices; ++v) std::swap(w.at(v, 0), w.at(v, 1));
  fs::path bad = scratch("crow_bad.txt");
  pup::io::write_rig_txt(bad.string(), s, &w);
  Run b = puppeteer("eval '" + bad.string() + "' --ref '" + kCrow + "'");
  INFO(b.out);
  REQUIRE(b.code == 0);
  CHECK(has(b.out, "CD-J2J"));
  CHECK(!has(b.out, "CD-J2J 0.000 "));
  CHECK(!has(b.out, "L1 0.0000"));
}

TEST_CASE("cli.eval: predicted vertices in another order are matched by position") {
  pup::io::GltfModel g = pup::io::read_gltf(kCrow);
  const int64_t V = g.mesh.num_vertices();
  pup::rig::Mesh m;
  m.positions.resize(size_t(V));
  pup::rig::SkinWeights w = g.weights;
  for (int64_t v = 0; v < V; ++v) {  // reversed
    m.positions[size_t(V - 1 - v)] = g.mesh.positions[size_t(v)];
    for (int32_t j = 0; j < w.num_joints; ++j) w.at(V - 1 - v, j) = g.weights.at(v, j);
  }
  for (const auto& t : g.mesh.triangles)
    m.triangles.push_back({int32_t(V - 1 - t[0]), int32_t(V - 1 - t[1]), int32_t(V - 1 - t[2])});
  m.triangles.pop_back();  // a different triangle count too
  fs::path out = scratch("reversed.glb");
  pup::io::write_glb(out.string(), m, g.skeleton, w);
  Run r = puppeteer("eval '" + out.string() + "' --ref '" + kCrow + "' --json");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(has(r.out, "\"skin\":{\"valid\":true"));
  // Seam duplicates share a position and, in this rig, their weights; GLB stores 4 influences.
  CHECK(number_after(r.out, "l1") < 0.02);
  CHECK(number_after(r.out, "precision") > 98);
}

TEST_CASE("cli.eval: our geometric rig against the sample's artist rig") {
  fs::path out = scratch("ours.glb");
  REQUIRE(puppeteer("rig '" + kCrow + "' -o '" + out.string() + "' --quiet").code == 0);
  Run r = puppeteer("eval '" + out.string() + "' --ref '" + kCrow + "' --json");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(has(r.out, "\"skeleton\":{\"valid\":true"));
  double cd = number_after(r.out, "cd_j2j");
  CHECK(cd > 0.5);
  CHECK(cd < 12);
  // Our joints are not the artist's: the skin is reported as not comparable, not as a score.
  CHECK(has(r.out, "\"skin\":{\"valid\":false,\"reason\":\"skin metrics need the reference's joints"));
}

TEST_CASE("cli.eval: usage errors and bad input") {
  CHECK(puppeteer("eval").code == 1);
  CHECK(puppeteer("eval '" + kCrow + "'").code == 1);  // no --ref
  CHECK(puppeteer("eval --geometric-table . --ref x.glb").code == 1);
  CHECK(puppeteer("eval '" + kCrow + "' --ref '" + kCrow + "' --rotations 3").code == 1);
  CHECK(puppeteer("eval --geometric-table . --rotations x").code == 1);
  Run missing = puppeteer("eval /nonexistent.glb --ref '" + kCrow + "'");
  CHECK(missing.code == 2);
  CHECK(has(missing.out, "/nonexistent.glb"));
  CHECK(puppeteer("eval --geometric-table /nonexistent_dir").code == 2);
  fs::path obj = scratch("plain.obj");
  std::ofstream(obj) << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
  Run noskin = puppeteer("eval '" + kCrow + "' --ref '" + obj.string() + "'");
  CHECK(noskin.code == 2);
  CHECK(has(noskin.out, "plain.obj"));
}

TEST_CASE("cli.eval: geometric table and rotation check on shared assets") {
  REQUIRE_SHARED_OR_SKIP("assets/Fox/Fox.glb");
  Run r = puppeteer("eval --geometric-table '" + pup::test::shared_dir() + "/assets' --assets Fox,0AD_crow --rotations 2");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(has(r.out, "| asset | verts |"));
  CHECK(has(r.out, "| Fox | 1728 | 24 (22) |"));
  CHECK(has(r.out, "| 0AD_crow | 527 |"));
  CHECK(has(r.out, "| **mean** (2 assets)"));
  CHECK(has(r.out, "under 2 random rotations"));
  Run j = puppeteer("eval --geometric-table '" + pup::test::shared_dir() + "/assets' --assets Fox --json");
  INFO(j.out);
  REQUIRE(j.code == 0);
  CHECK(number_after(j.out, "cd_j2j") < 6.0);  // Pinocchio's published range starts at 6.9
  CHECK(number_after(j.out, "l1") < 0.518);    // Blender's bone heat on Fox (baselines.md)
}
