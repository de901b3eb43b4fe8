#include <catch2/catch.hpp>

#include "io/mesh_io.h"
#include "io/io_test_util.h"

using namespace pup;

namespace {

// Five vertices; a quad (v/vt/vn), a triangle with negative v/vt indices and one with v//vn,
// two groups and two materials from an MTL library with a texture.
const char* kObj =
    "# hand-written\n"
    "mtllib mats.mtl\n"
    "o first\n"
    "v 0 0 0\n"
    "v 1 0 0\n"
    "v 1 1 0\n"
    "v 0 1 0\n"
    "v 0.5 0.5 1\n"
    "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
    "vn 0 0 1\n"
    "usemtl red\n"
    "f 1/1/1 2/2/1 3/3/1 4/4/1\n"
    "\n"
    "g second\n"
    "usemtl tex\n"
    "f -1/1 -4/2 -3/3\n"
    "f 5//1 3//1 \\\n 4//1\n";

const char* kMtl =
    "newmtl red\nKd 1 0 0\nd 0.5\n"
    "newmtl tex\nKd 1 1 1\nmap_Kd -s 1 1 1 tex.png\n";

}  // namespace

TEST_CASE("io.obj: n-gons, negative indices, v/vt/vn combinations, groups and MTL materials") {
  std::string dir = test::scratch_dir("obj_full");
  test::write_file(dir + "/m.obj", kObj);
  test::write_file(dir + "/mats.mtl", kMtl);
  test::write_file(dir + "/tex.png", test::tiny_png());
  rig::Mesh m = io::read_obj(dir + "/m.obj");
  // The five 'v' lines keep indices 0..4; corners that need another UV/normal get extra vertices.
  REQUIRE(m.num_vertices() == 10);
  CHECK(m.file_vertex == std::vector<int32_t>{0, 1, 2, 3, 4, 1, 2, 4, 2, 3});
  REQUIRE(m.num_triangles() == 4);
  CHECK(m.triangles[0] == rig::Tri{0, 1, 2});
  CHECK(m.triangles[1] == rig::Tri{0, 2, 3});
  CHECK(m.triangles[2] == rig::Tri{4, 5, 6});  // -1/1 -4/2 -3/3 = v5 v2 v3
  CHECK(m.triangles[3] == rig::Tri{7, 8, 9});  // joined across the backslash continuation
  CHECK(m.positions[5] == rig::Vec3{1, 0, 0});
  REQUIRE(m.uvs.size() == 10);
  CHECK(m.uvs[2] == rig::Vec2{1, 0});  // vt 1 1 with v flipped to glTF's top-left origin
  CHECK(m.uvs[5] == rig::Vec2{1, 1});  // vt 2 = (1, 0)
  CHECK(m.normals.empty());            // not every corner has a normal
  REQUIRE(m.parts.size() == 2);
  CHECK(m.parts[0].name == "first");
  CHECK(m.parts[0].triangle_count == 2);
  CHECK(m.parts[1].name == "second");
  REQUIRE(m.materials.size() == 2);
  CHECK(m.materials[size_t(m.parts[0].material)].name == "red");
  const rig::Material& red = m.materials[size_t(m.parts[0].material)];
  CHECK(red.base_color == std::array<float, 4>{1, 0, 0, 0.5f});
  CHECK(red.alpha_mode == "BLEND");
  CHECK(red.metallic == 0.0f);
  const rig::Material& tex = m.materials[size_t(m.parts[1].material)];
  REQUIRE(tex.base_color_texture == 0);
  REQUIRE(m.images.size() == 1);
  CHECK(m.images[0].mime_type == "image/png");
  CHECK(m.images[0].bytes.size() == test::tiny_png().size());
  CHECK(m.warnings.empty());
}

TEST_CASE("io.obj: normals kept when every corner has one, missing libraries and textures are warnings") {
  std::string dir = test::scratch_dir("obj_normals");
  test::write_file(dir + "/n.obj",
                   "mtllib absent.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 0 0 -1\nusemtl nowhere\n"
                   "f 1//1 2//1 3//1\nf 1//2 3//2 2//2\n");
  rig::Mesh m = io::read_obj(dir + "/n.obj");
  CHECK(m.num_vertices() == 6);  // the back face needs its own copies for the other normal
  REQUIRE(m.normals.size() == 6);
  CHECK(m.normals[3] == rig::Vec3{0, 0, -1});
  CHECK(m.uvs.empty());
  CHECK(m.warnings.size() == 2);
  REQUIRE(m.materials.size() == 1);
  CHECK(m.materials[0].name == "nowhere");
}

TEST_CASE("io.obj: malformed files give errors with the line number") {
  std::string dir = test::scratch_dir("obj_bad");
  auto err = [&](const std::string& text, const std::string& what) {
    test::write_file(dir + "/bad.obj", text);
    CHECK_THROWS_WITH(io::read_obj(dir + "/bad.obj"), Catch::Contains("bad.obj") && Catch::Contains(what));
  };
  const std::string tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
  err(tri + "f 0 1 2\n", "line 4: face vertex index: got 0");
  err(tri + "f 1 2 9\n", "line 4: face vertex index: got 9, expected in [1, 3] or [-3, -1]");
  err(tri + "f 1 2 -4\n", "got -4");
  err(tri + "f 1 2\n", "line 4: face has 2 corners");
  err("v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n", "line 2: vertex 1 has a non-finite coordinate");
  err("v 0 0 0\nv 1 zero 0\n", "line 2: vertex y: got 'zero'");
  err(tri + "f 1/5 2 3\n", "face texture index: got 5, but no 'vt' line comes before it");
  err(tri, "no faces");
  CHECK_THROWS_WITH(io::read_obj(dir + "/missing.obj"), Catch::Contains("missing.obj") && Catch::Contains("cannot open"));
}
