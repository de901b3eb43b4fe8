#include <catch2/catch.hpp>

#include "rig/mesh.h"

using namespace pup::rig;

namespace {
// Two triangles of a quad with the shared edge's vertices duplicated, as a UV seam leaves them.
Mesh seamed_quad() {
  Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 0, 0}, {1, 1, 0}, {0, 1, 0}};
  m.triangles = {{0, 1, 2}, {3, 4, 5}};
  m.source = "quad.obj";
  return m;
}
}  // namespace

TEST_CASE("io.mesh: weld merges duplicated positions and keeps the map back") {
  Mesh m = seamed_quad();
  WeldedMesh w = weld(m);
  CHECK(w.positions.size() == 4);
  CHECK(w.triangles.size() == 2);
  CHECK(w.from_original[3] == w.from_original[0]);
  CHECK(w.from_original[4] == w.from_original[2]);
  for (size_t v = 0; v < w.to_original.size(); ++v)
    CHECK(w.from_original[size_t(w.to_original[v])] == int32_t(v));
}

TEST_CASE("io.mesh: weld with a tolerance merges near-duplicates and drops collapsed faces") {
  Mesh m = seamed_quad();
  m.positions[3] = {1e-6f, 0, 0};
  CHECK(weld(m).positions.size() == 5);
  CHECK(weld(m, 1e-4f).positions.size() == 4);
  m.positions[5] = {1e-6f, 1e-6f, 0};  // second triangle collapses onto the first's vertices
  WeldedMesh w = weld(m, 1e-4f);
  CHECK(w.triangles.size() == 1);
}

TEST_CASE("io.mesh: validate names the bad vertex and the bad face") {
  Mesh m = seamed_quad();
  validate(m);
  m.positions[4][1] = NAN;
  CHECK_THROWS_WITH(validate(m), Catch::Contains("[quad.obj] vertex 4 has a non-finite"));
  m = seamed_quad();
  m.triangles[1][2] = 9;
  CHECK_THROWS_WITH(validate(m), Catch::Contains("triangle 1 vertex index: got 9"));
}
