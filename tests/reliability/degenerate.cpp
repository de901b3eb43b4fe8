// Degenerate geometry through `puppeteer rig`: every case is either rigged into a GLB that reads
// back with finite joints and normalised weights on every vertex, or refused with exit 2 and a
// message saying why; never a crash (exit 3 or a signal) or a NaN in the output.
#include <catch2/catch.hpp>

#include <cmath>
#include <fstream>
#include <string>

#include "io/gltf.h"
#include "rel_mesh.h"
#include "rel_util.h"

namespace fs = std::filesystem;
using pup::test::ChildResult;

namespace {

fs::path dir() {
  static fs::path d = pup::test::fresh_dir("degenerate");
  return d;
}

ChildResult rig(const fs::path& in, const std::string& out_name = "out.glb") {
  fs::remove(dir() / out_name);
  return pup::test::run_puppeteer({"rig", in.string(), "-o", (dir() / out_name).string(), "--quiet"},
                                  dir() / "log.txt");
}

// The output reads back as a skinned GLB of the input's vertex count with sane numbers.
void check_rigged(const ChildResult& r, int64_t vertices, const std::string& out_name = "out.glb") {
  INFO(r.out);
  REQUIRE(r.exited);
  REQUIRE(r.code == 0);
  pup::io::GltfModel m = pup::io::read_gltf((dir() / out_name).string());
  CHECK(m.mesh.num_vertices() == vertices);
  REQUIRE(m.skeleton.num_joints() >= 1);
  for (const auto& j : m.skeleton.joints)
    for (float c : j) CHECK(std::isfinite(c));
  REQUIRE(m.weights.num_vertices == vertices);
  int bad = 0;
  for (int64_t v = 0; v < vertices; ++v) {
    double s = 0;
    for (int32_t j = 0; j < m.weights.num_joints; ++j) {
      float w = m.weights.at(v, j);
      if (!std::isfinite(w) || w < 0) ++bad;
      s += w;
    }
    if (std::abs(s - 1.0) > 1e-4) ++bad;
  }
  CHECK(bad == 0);
}

void write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

// A closed box (8 vertices, 12 triangles), the base the defects are added to.
const std::string kBox =
    "v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n"
    "f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";

}  // namespace

TEST_CASE("reliability.degenerate: a single triangle") {
  fs::path p = dir() / "one.obj";
  write(p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  check_rigged(rig(p), 3);
}

TEST_CASE("reliability.degenerate: zero-area faces, duplicate and isolated vertices") {
  fs::path p = dir() / "defects.obj";
  // Vertex 9 duplicates vertex 1, vertex 10 is used by no face, faces 13-14 have zero area
  // (a repeated corner and three collinear corners).
  write(p, kBox + "v -1 -1 -1\nv 5 5 5\nv 0 -1 -1\nf 1 9 2\nf 1 2 2\nf 1 11 2\n");
  check_rigged(rig(p), 11);
}

TEST_CASE("reliability.degenerate: non-manifold edges (three faces on one edge, two boxes on a vertex)") {
  fs::path p = dir() / "nonmanifold.obj";
  // A fin on edge 1-2 (a third face there), and a second box touching the first at one corner.
  std::string s = kBox + "v 0 -3 -1\nf 1 2 9\n";
  for (int i = 0; i < 8; ++i) {
    int x = (i == 1 || i == 2 || i == 5 || i == 6) ? 3 : 1, y = (i == 2 || i == 3 || i == 6 || i == 7) ? 3 : 1,
        z = i >= 4 ? 3 : 1;
    s += "v " + std::to_string(x) + " " + std::to_string(y) + " " + std::to_string(z) + "\n";
  }
  const int q[12][3] = {{1, 3, 2}, {1, 4, 3}, {5, 6, 7}, {5, 7, 8}, {1, 2, 6}, {1, 6, 5},
                        {2, 3, 7}, {2, 7, 6}, {3, 4, 8}, {3, 8, 7}, {4, 1, 5}, {4, 5, 8}};
  for (const auto& f : q) s += "f " + std::to_string(f[0] + 9) + " " + std::to_string(f[1] + 9) + " " + std::to_string(f[2] + 9) + "\n";
  write(p, s);
  check_rigged(rig(p), 17);
}

TEST_CASE("reliability.degenerate: coordinates of 1e6 and of 1e-6") {
  for (float scale : {1e6f, 1e-6f}) {
    INFO("scale " << scale);
    fs::path p = dir() / "scaled.obj";
    pup::test::write_obj(p, pup::test::grid_mesh(12, 12, scale));
    check_rigged(rig(p), 169);
  }
}

TEST_CASE("reliability.degenerate: NaN and Inf vertices are refused naming the vertex, exit 2") {
  for (const char* bad : {"nan", "inf", "-inf"}) {
    INFO(bad);
    fs::path p = dir() / "nonfinite.obj";
    write(p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 " + std::string(bad) + " 1\nf 1 2 3\nf 1 2 4\n");
    ChildResult r = rig(p);
    INFO(r.out);
    CHECK(r.exited);
    CHECK(r.code == 2);
    CHECK(r.out.find("nonfinite.obj") != std::string::npos);
    CHECK(r.out.find("vertex 3 ") != std::string::npos);  // 0-based: the fourth 'v' line
    CHECK(!fs::exists(dir() / "out.glb"));
  }
  // The same through the binary PLY reader, where the value is a raw float.
  pup::test::SimpleMesh m = pup::test::grid_mesh(3, 3);
  m.v[3 * 5 + 1] = std::nanf("");
  fs::path p = dir() / "nonfinite.ply";
  pup::test::write_binary_ply(p, m);
  ChildResult r = rig(p);
  INFO(r.out);
  CHECK(r.code == 2);
  CHECK(r.out.find("vertex 5 ") != std::string::npos);
}
