#include <catch2/catch.hpp>

#include <cmath>

#include "io/io_test_util.h"
#include "io/mesh_io.h"

using namespace pup;

namespace {

// The same PLY (4 vertices with normals, UVs and uchar colours; a quad and a triangle) in the
// three encodings.
const char* kHeaderTail =
    "element vertex 4\n"
    "property float x\nproperty float y\nproperty float z\n"
    "property float nx\nproperty float ny\nproperty float nz\n"
    "property float s\nproperty float t\n"
    "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    "element face 2\n"
    "property list uchar int vertex_indices\n"
    "end_header\n";

struct V {
  float p[3], n[3], uv[2];
  uint8_t c[3];
};
const V kVerts[4] = {{{0, 0, 0}, {0, 0, 1}, {0, 0}, {255, 0, 0}},
                     {{1, 0, 0}, {0, 0, 1}, {1, 0}, {0, 255, 0}},
                     {{1, 1, 0}, {0, 0, 1}, {1, 1}, {0, 0, 255}},
                     {{0, 1, 0.5f}, {0, 0, 1}, {0, 0.25f}, {51, 51, 51}}};
const std::vector<std::vector<int32_t>> kFaces = {{0, 1, 2, 3}, {0, 3, 1}};

std::string ascii_ply() {
  std::string s = "ply\nformat ascii 1.0\ncomment made by hand\n";
  s += kHeaderTail;
  char buf[256];
  for (const V& v : kVerts) {
    std::snprintf(buf, sizeof buf, "%g %g %g %g %g %g %g %g %d %d %d\n", v.p[0], v.p[1], v.p[2], v.n[0], v.n[1],
                  v.n[2], v.uv[0], v.uv[1], v.c[0], v.c[1], v.c[2]);
    s += buf;
  }
  for (const auto& f : kFaces) {
    s += std::to_string(f.size());
    for (int32_t i : f) {
      s += ' ';
      s += std::to_string(i);
    }
    s += "\n";
  }
  return s;
}

template <class T>
void put(std::string& s, T x, bool big) {
  char b[sizeof(T)];
  std::memcpy(b, &x, sizeof(T));
  if (big) std::reverse(b, b + sizeof(T));
  s.append(b, sizeof(T));
}

std::string binary_ply(bool big) {
  std::string s = std::string("ply\nformat ") + (big ? "binary_big_endian" : "binary_little_endian") + " 1.0\n";
  s += kHeaderTail;
  for (const V& v : kVerts) {
    for (float x : v.p) put(s, x, big);
    for (float x : v.n) put(s, x, big);
    for (float x : v.uv) put(s, x, big);
    for (uint8_t x : v.c) put(s, x, big);
  }
  for (const auto& f : kFaces) {
    put(s, uint8_t(f.size()), big);
    for (int32_t i : f) put(s, i, big);
  }
  return s;
}

void check_ply(const rig::Mesh& m) {
  REQUIRE(m.num_vertices() == 4);
  REQUIRE(m.num_triangles() == 3);
  CHECK(m.triangles[0] == rig::Tri{0, 1, 2});
  CHECK(m.triangles[1] == rig::Tri{0, 2, 3});
  CHECK(m.triangles[2] == rig::Tri{0, 3, 1});
  CHECK(m.positions[3] == rig::Vec3{0, 1, 0.5f});
  REQUIRE(m.normals.size() == 4);
  CHECK(m.normals[2] == rig::Vec3{0, 0, 1});
  REQUIRE(m.uvs.size() == 4);
  CHECK(m.uvs[3][1] == Approx(0.75f));  // t = 0.25 flipped to glTF's top-left origin
  REQUIRE(m.colors.size() == 4);
  CHECK(m.colors[1] == std::array<float, 4>{0, 1, 0, 1});
  CHECK(m.colors[3][0] == Approx(0.2f));
  // No materials in PLY: one matte default, so a GLB of it does not render as metal.
  REQUIRE(m.materials.size() == 1);
  CHECK(m.materials[0].metallic == 0.0f);
  REQUIRE(m.parts.size() == 1);
  CHECK(m.parts[0].material == 0);
  CHECK(m.parts[0].triangle_count == 3);
}

std::string stl_binary(const std::string& header80, const std::vector<std::array<float, 12>>& facets) {
  std::string s = header80;
  s.resize(80, ' ');
  put(s, uint32_t(facets.size()), false);
  for (const auto& f : facets) {
    for (float x : f) put(s, x, false);
    put(s, uint16_t(0), false);
  }
  return s;
}

}  // namespace

TEST_CASE("io.ply: ascii, binary little endian and binary big endian give the same mesh") {
  std::string dir = test::scratch_dir("ply");
  test::write_file(dir + "/a.ply", ascii_ply());
  test::write_file(dir + "/le.ply", binary_ply(false));
  test::write_file(dir + "/be.ply", binary_ply(true));
  check_ply(io::read_ply(dir + "/a.ply"));
  check_ply(io::read_ply(dir + "/le.ply"));
  check_ply(io::read_ply(dir + "/be.ply"));
  // read_mesh finds PLY by its magic whatever the extension says.
  test::write_file(dir + "/disguised.stl", binary_ply(true));
  check_ply(io::read_mesh(dir + "/disguised.stl"));
}

TEST_CASE("io.ply: malformed files give clear errors") {
  std::string dir = test::scratch_dir("ply_bad");
  auto err = [&](const std::string& bytes, const std::string& what) {
    test::write_file(dir + "/bad.ply", bytes);
    CHECK_THROWS_WITH(io::read_ply(dir + "/bad.ply"), Catch::Contains("bad.ply") && Catch::Contains(what));
  };
  std::string good = binary_ply(false);
  err(good.substr(0, good.size() - 3), "truncated");
  err(test::replaced(good, "vertex 4", "vertex 1000000000"), "element 'vertex' count: got 1000000000");
  std::string a = ascii_ply();
  err(test::replaced(a, "3 0 3 1", "3 0 3 7", true), "face 1 vertex index: got 7, expected in [0, 4)");
  err(test::replaced(a, "\n1 1 0 ", "\n1 nan 0 "), "vertex 2 has a non-finite coordinate");
  err(test::replaced(a, "\n1 1 0 ", "\n1 x 0 "), "line 21: element value: got 'x'");
  err("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "no end_header");
  err("plyx\n", "first line");
}

TEST_CASE("io.stl: ascii and binary, a binary file starting with 'solid' is still binary") {
  std::string dir = test::scratch_dir("stl");
  test::write_file(dir + "/a.stl",
                   "solid thing\n"
                   "  facet normal 0 0 1\n    outer loop\n      vertex 0 0 0\n      vertex 1 0 0\n      vertex 0 1 0\n"
                   "    endloop\n  endfacet\n"
                   "  facet normal 0 0 0\n    outer loop\n      vertex 1 0 0\n      vertex 1 1 0\n      vertex 0 1 0\n"
                   "    endloop\n  endfacet\n"
                   "endsolid thing\n");
  rig::Mesh a = io::read_stl(dir + "/a.stl");
  REQUIRE(a.num_vertices() == 6);
  REQUIRE(a.num_triangles() == 2);
  CHECK(a.positions[4] == rig::Vec3{1, 1, 0});
  CHECK(a.normals[4] == rig::Vec3{0, 0, 1});  // the zero facet normal is recomputed
  REQUIRE(a.parts.size() == 1);
  CHECK(a.parts[0].name == "thing");

  std::vector<std::array<float, 12>> facets = {{0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1, 0}};
  test::write_file(dir + "/b.stl", stl_binary("solid but actually binary", facets));
  rig::Mesh b = io::read_stl(dir + "/b.stl");
  REQUIRE(b.num_triangles() == 2);
  CHECK(b.positions[4] == rig::Vec3{1, 1, 0});
  CHECK(io::detect_mesh_format(dir + "/b.stl") == io::MeshFormat::Stl);
  CHECK(io::read_mesh(dir + "/b.stl").num_vertices() == 6);
}

TEST_CASE("io.stl: malformed files give clear errors") {
  std::string dir = test::scratch_dir("stl_bad");
  std::vector<std::array<float, 12>> facets = {{0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0}};
  std::string bin = stl_binary("binary", facets);
  test::write_file(dir + "/t.stl", bin.substr(0, bin.size() - 10));
  CHECK_THROWS_WITH(io::read_stl(dir + "/t.stl"), Catch::Contains("t.stl") && Catch::Contains("truncated"));
  facets[0][4] = std::nanf("");
  test::write_file(dir + "/n.stl", stl_binary("binary", facets));
  CHECK_THROWS_WITH(io::read_stl(dir + "/n.stl"), Catch::Contains("vertex 0 (facet 0) has a non-finite"));
  test::write_file(dir + "/open.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n");
  CHECK_THROWS_WITH(io::read_stl(dir + "/open.stl"), Catch::Contains("truncated"));
  test::write_file(dir + "/kw.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertx 0 0 0\n");
  CHECK_THROWS_WITH(io::read_stl(dir + "/kw.stl"), Catch::Contains("line 4: unknown keyword 'vertx'"));
  test::write_file(dir + "/what.xyz", "hello");
  CHECK_THROWS_WITH(io::read_mesh(dir + "/what.xyz"), Catch::Contains("unsupported format"));
}
