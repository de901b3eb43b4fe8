// RigNet rig files at the edges: one joint and 200 joints read and skin (bone heat gives every
// vertex a full unit of weight); a cycle or two roots are refused by `puppeteer skin` before it
// loads anything else, naming the file and the line.
#include <catch2/catch.hpp>

#include <cmath>
#include <fstream>
#include <string>

#include "io/rig_txt.h"
#include "rel_mesh.h"
#include "rel_util.h"
#include "rig/bone_heat.h"

namespace fs = std::filesystem;

namespace {

fs::path dir() {
  static fs::path d = pup::test::fresh_dir("rigtxt");
  return d;
}

void write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

pup::rig::Mesh sheet() {
  pup::test::SimpleMesh g = pup::test::grid_mesh(16, 16);
  pup::rig::Mesh m;
  for (size_t i = 0; i < g.v.size(); i += 3) m.positions.push_back({g.v[i], g.v[i + 1], g.v[i + 2]});
  for (size_t t = 0; t < g.f.size(); t += 3) m.triangles.push_back({g.f[t], g.f[t + 1], g.f[t + 2]});
  return m;
}

void check_unit_rows(const pup::rig::SkinWeights& w, int64_t vertices, int32_t joints) {
  REQUIRE(w.num_vertices == vertices);
  REQUIRE(w.num_joints == joints);
  int bad = 0;
  for (int64_t v = 0; v < vertices; ++v) {
    double s = 0;
    for (int32_t j = 0; j < joints; ++j) {
      if (!std::isfinite(w.at(v, j)) || w.at(v, j) < 0) ++bad;
      s += w.at(v, j);
    }
    if (std::abs(s - 1) > 1e-4) ++bad;
  }
  CHECK(bad == 0);
}

}  // namespace

TEST_CASE("reliability.rig_txt: a skeleton of one joint reads and skins every vertex to it") {
  fs::path p = dir() / "one.txt";
  write(p, "joints only 0.5 0.5 0\nroot only\n");
  pup::io::RigTxt r = pup::io::read_rig_txt(p.string());
  REQUIRE(r.skeleton.num_joints() == 1);
  CHECK(r.skeleton.parents[0] == -1);
  pup::rig::Mesh m = sheet();
  pup::rig::SkinWeights w = pup::rig::bone_heat(m, r.skeleton);
  check_unit_rows(w, m.num_vertices(), 1);
  // Without a root line the single parentless joint is the root.
  write(p, "joints only 0.5 0.5 0\n");
  CHECK(pup::io::read_rig_txt(p.string()).skeleton.num_joints() == 1);
}

TEST_CASE("reliability.rig_txt: 200 joints in a branching tree read parents first and skin") {
  fs::path p = dir() / "many.txt";
  std::string s;
  // Written children before parents (the reader must reorder): joint k's parent is (k - 1) / 3.
  for (int k = 199; k >= 0; --k) {
    double a = 0.1 * k;
    s += "joints j" + std::to_string(k) + " " + std::to_string(0.5 + 0.4 * std::cos(a) * k / 200) + " " +
         std::to_string(0.5 + 0.4 * std::sin(a) * k / 200) + " 0\n";
  }
  s += "root j0\n";
  for (int k = 199; k >= 1; --k) s += "hier j" + std::to_string((k - 1) / 3) + " j" + std::to_string(k) + "\n";
  write(p, s);
  pup::io::RigTxt r = pup::io::read_rig_txt(p.string());
  REQUIRE(r.skeleton.num_joints() == 200);
  for (int32_t j = 0; j < 200; ++j) CHECK(r.skeleton.parents[size_t(j)] < j);
  CHECK(r.skeleton.names[0] == "j0");
  pup::rig::Mesh m = sheet();
  check_unit_rows(pup::rig::bone_heat(m, r.skeleton), m.num_vertices(), 200);
}

TEST_CASE("reliability.rig_txt: a cycle or two roots is refused by puppeteer skin, naming the line") {
  fs::path mesh = dir() / "tri.obj";
  write(mesh, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  auto skin = [&](const std::string& text) {
    fs::path p = dir() / "bad_rig.txt";
    write(p, text);
    return pup::test::run_puppeteer({"skin", mesh.string(), "--skeleton", p.string(), "--weights",
                                     (dir() / "no_such_checkpoint.safetensors").string(), "-o",
                                     (dir() / "out.glb").string(), "--quiet"},
                                    dir() / "log.txt");
  };
  const std::string abc = "joints a 0 0 0\njoints b 1 0 0\njoints c 2 0 0\n";
  struct Case {
    std::string text, message;
  } cases[] = {
      {abc + "root a\nhier a b\nhier b c\nhier c b\n", "line 7: joint 'b' gets a second parent"},
      {abc + "hier b c\nhier c b\nhier a b\n", "line 5: 'hier c b' closes a cycle"},
      {abc + "hier a b\nhier b c\nhier c a\n", "closes a cycle"},
      {abc + "root a\nhier a b\n", "line 3: joint 'c' has no parent, a second root besides 'a'"},
      {abc + "root a\nroot b\nhier a b\nhier a c\n", "line 5: second root 'b'"},
  };
  for (const Case& c : cases) {
    pup::test::ChildResult r = skin(c.text);
    INFO(c.text << "\n" << r.out);
    CHECK(r.exited);
    CHECK(r.code == 2);
    CHECK(r.out.find("bad_rig.txt") != std::string::npos);
    CHECK(r.out.find(c.message) != std::string::npos);
  }
}
