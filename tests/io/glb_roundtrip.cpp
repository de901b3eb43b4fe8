// read -> write GLB -> read must give the model back: positions and triangles exactly, UVs,
// top-4 weights, joints within 1e-5, and clips that pose the mesh the same way.
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>

#include "fixtures.h"
#include "io/gltf.h"
#include "io/io_test_util.h"
#include "io/mesh_io.h"

using namespace pup;

namespace {

void check_same_mesh(const rig::Mesh& a, const rig::Mesh& b) {
  REQUIRE(a.num_vertices() == b.num_vertices());
  REQUIRE(a.num_triangles() == b.num_triangles());
  CHECK(a.positions == b.positions);
  CHECK(a.triangles == b.triangles);
  CHECK(a.uvs == b.uvs);
  REQUIRE(a.normals.size() == b.normals.size());
  for (size_t v = 0; v < a.normals.size(); ++v) {
    double d = 0, la = 0;
    for (int k = 0; k < 3; ++k) {
      d += double(a.normals[v][size_t(k)]) * b.normals[v][size_t(k)];
      la += double(a.normals[v][size_t(k)]) * a.normals[v][size_t(k)];
    }
    if (la > 0.5) CHECK(d == Approx(1).margin(1e-5));  // zero normals were replaced on write
  }
  REQUIRE(a.materials.size() == b.materials.size());
  for (size_t m = 0; m < a.materials.size(); ++m) {
    CHECK(a.materials[m].base_color == b.materials[m].base_color);
    CHECK(a.materials[m].name == b.materials[m].name);
    CHECK((a.materials[m].base_color_texture >= 0) == (b.materials[m].base_color_texture >= 0));
  }
  REQUIRE(a.images.size() == b.images.size());
  for (size_t i = 0; i < a.images.size(); ++i) CHECK(a.images[i].bytes == b.images[i].bytes);
}

void check_round_trip(const io::GltfModel& a, const std::string& out) {
  io::GlbWriteOptions o;
  o.animations = a.animations;
  io::write_glb(out, a.mesh, a.skeleton, a.weights, o);
  io::GltfModel b = io::read_gltf(out);
  check_same_mesh(a.mesh, b.mesh);
  REQUIRE(b.skeleton.num_joints() == a.skeleton.num_joints());
  CHECK(b.skeleton.names == a.skeleton.names);
  CHECK(b.skeleton.parents == a.skeleton.parents);
  for (int32_t j = 0; j < a.skeleton.num_joints(); ++j)
    for (int k = 0; k < 3; ++k)
      CHECK(b.skeleton.joints[size_t(j)][size_t(k)] == Approx(a.skeleton.joints[size_t(j)][size_t(k)]).margin(1e-5));
  rig::SkinWeights top4 = rig::keep_top_k(a.weights, 4);
  float worst = 0;
  for (size_t i = 0; i < top4.w.size(); ++i) worst = std::max(worst, std::fabs(top4.w[i] - b.weights.w[i]));
  CHECK(worst < 1e-6f);
  // Clips: same times, and every frame poses the mesh to the same place.
  REQUIRE(b.animations.size() == a.animations.size());
  float ext = rig::bounds(a.mesh.positions).max_extent();
  for (size_t c = 0; c < a.animations.size(); ++c) {
    const rig::AnimationClip &ca = a.animations[c], &cb = b.animations[c];
    CHECK(cb.name == ca.name);
    REQUIRE(cb.times == ca.times);
    float dev = 0;
    for (int32_t t = 0; t < ca.num_frames(); t += std::max(1, ca.num_frames() / 7)) {
      auto pa = rig::skin_vertices(a.mesh.positions, top4, rig::skinning_matrices(a.skeleton, ca, t));
      auto pb = rig::skin_vertices(b.mesh.positions, b.weights, rig::skinning_matrices(b.skeleton, cb, t));
      for (size_t v = 0; v < pa.size(); ++v)
        for (int k = 0; k < 3; ++k) dev = std::max(dev, std::fabs(pa[v][size_t(k)] - pb[v][size_t(k)]));
    }
    INFO(a.mesh.source << " clip " << ca.name);
    CHECK(dev <= 1e-4f * ext);
  }
}

rig::Mesh tetra() {
  rig::Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  m.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  m.source = "tetra.obj";
  return m;
}

}  // namespace

TEST_CASE("io.glb_roundtrip: the bundled sample survives read, write, read with its clips") {
  std::string dir = test::scratch_dir("rt_sample");
  io::GltfModel a = io::read_gltf(std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb");
  check_round_trip(a, dir + "/crow.glb");
}

TEST_CASE("io.glb_roundtrip: every shared asset survives read, write, read") {
  REQUIRE_SHARED_OR_SKIP("assets");
  std::string dir = test::scratch_dir("rt_assets");
  for (const auto& d : std::filesystem::directory_iterator(test::shared_dir() + "/assets")) {
    if (!d.is_directory()) continue;
    for (const auto& f : std::filesystem::directory_iterator(d.path())) {
      std::string e = f.path().extension().string();
      if (e != ".glb" && e != ".gltf") continue;
      INFO(f.path().string());
      check_round_trip(io::read_gltf(f.path().string()), dir + "/" + f.path().stem().string() + ".glb");
    }
  }
}

TEST_CASE("io.glb_roundtrip: 8 influences go to two JOINTS/WEIGHTS sets, 4 keep the strongest renormalised") {
  std::string dir = test::scratch_dir("rt_sets");
  rig::Mesh m = tetra();
  rig::Skeleton s;
  for (int j = 0; j < 6; ++j) {
    s.names.push_back(std::string("j") + std::to_string(j));
    s.joints.push_back({0.1f * float(j), 0, 0});
    s.parents.push_back(j - 1);
  }
  rig::SkinWeights w;
  w.num_vertices = 4;
  w.num_joints = 6;
  w.w.assign(24, 0.0f);
  for (int j = 0; j < 6; ++j) w.at(0, j) = float(j + 1) / 21.0f;  // six influences
  w.at(1, 2) = 1;
  w.at(2, 0) = 0.5f;
  w.at(2, 5) = 0.5f;
  // vertex 3 has no weight: it is bound to its nearest joint (j0 at the origin).
  io::GlbWriteOptions o;
  o.influences = 8;
  io::write_glb(dir + "/eight.glb", m, s, w, o);
  io::GltfModel b = io::read_gltf(dir + "/eight.glb");
  for (int j = 0; j < 6; ++j) CHECK(b.weights.at(0, j) == Approx(w.at(0, j)).epsilon(1e-6));
  CHECK(b.weights.at(3, 0) == 1.0f);
  o.influences = 4;
  io::write_glb(dir + "/four.glb", m, s, w, o);
  io::GltfModel c = io::read_gltf(dir + "/four.glb");
  CHECK(c.weights.at(0, 0) == 0.0f);
  CHECK(c.weights.at(0, 1) == 0.0f);
  CHECK(c.weights.at(0, 5) == Approx(6.0 / 18.0).epsilon(1e-6));  // 3+4+5+6 = 18 kept
  CHECK(c.weights.at(2, 5) == Approx(0.5));
  o.influences = 6;
  CHECK_THROWS_WITH(io::encode_glb(m, s, w, o), Catch::Contains("influences: got 6"));
}

TEST_CASE("io.glb_roundtrip: OBJ materials and textures survive the conversion to GLB") {
  std::string dir = test::scratch_dir("rt_obj");
  test::write_file(dir + "/t.mtl", "newmtl skin\nKd 0.8 0.6 0.4\nmap_Kd t.png\n");
  test::write_file(dir + "/t.png", test::tiny_png());
  test::write_file(dir + "/t.obj",
                   "mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                   "usemtl skin\nf 1/1 2/2 3/3 4/4\n");
  rig::Mesh m = io::read_obj(dir + "/t.obj");
  io::write_glb(dir + "/t.glb", m, {}, {});
  io::GltfModel g = io::read_gltf(dir + "/t.glb");
  CHECK_FALSE(g.has_skin());
  check_same_mesh(m, g.mesh);
  CHECK(g.mesh.images[0].mime_type == "image/png");
  CHECK(g.mesh.materials[0].metallic == 0.0f);
}

TEST_CASE("io.glb_roundtrip: the writer refuses to replace its input and leaves it intact") {
  std::string dir = test::scratch_dir("rt_protect");
  rig::Mesh m = tetra();
  test::write_file(dir + "/in.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  m = io::read_obj(dir + "/in.obj");
  CHECK_THROWS(io::write_glb(dir + "/in.obj", m, {}, {}));
  CHECK(test::read_file(dir + "/in.obj") == "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  io::GlbWriteOptions o;
  o.inputs = {dir + "/other.glb"};
  test::write_file(dir + "/other.glb", "keep");
  CHECK_THROWS(io::write_glb(dir + "/other.glb", m, {}, {}, o));
  CHECK(test::read_file(dir + "/other.glb") == "keep");
  io::write_glb(dir + "/out.glb", m, {}, {});
  CHECK(io::read_mesh(dir + "/out.glb").num_triangles() == 1);
}

TEST_CASE("io.glb_roundtrip: a clip made on our skeleton plays back the same after writing") {
  std::string dir = test::scratch_dir("rt_clip");
  rig::Mesh m = tetra();
  rig::Skeleton s;
  s.names = {"root", "t\xffp"};  // not UTF-8: replaced in the JSON rather than fatal
  s.joints = {{0, 0, 0}, {0, 1, 0}};
  s.parents = {-1, 0};
  rig::SkinWeights w;
  w.num_vertices = 4;
  w.num_joints = 2;
  w.w = {1, 0, 1, 0, 0, 1, 0.5f, 0.5f};
  rig::AnimationClip c = rig::rest_clip(s, {0, 0.5f, 1}, "wave");
  const float h = float(std::sqrt(0.5));
  c.rotation(1, 1) = {0, 0, h, h};
  c.rotation(2, 1) = {0, 0, 1, 0};
  c.translation(2, 0) = {0, 0, 2};  // root motion
  io::GlbWriteOptions o;
  o.animations = {c};
  io::write_glb(dir + "/clip.glb", m, s, w, o);
  io::GltfModel g = io::read_gltf(dir + "/clip.glb");
  REQUIRE(g.animations.size() == 1);
  CHECK(g.skeleton.names[1] == "t\xEF\xBF\xBDp");
  const rig::AnimationClip& r = g.animations[0];
  CHECK(r.times == c.times);
  // Vertex 2 (0,1,0) sits on the tip: turned 90 degrees about z around the tip it stays put;
  // vertex 1 (1,0,0) on the root moves with the root motion only.
  auto p1 = rig::skin_vertices(g.mesh.positions, g.weights, rig::skinning_matrices(g.skeleton, r, 2));
  CHECK(p1[1][2] == Approx(2));
  CHECK(p1[1][0] == Approx(1));
  rig::Vec3 off = rig::root_offset(r, g.skeleton, 2);
  CHECK(off[2] == Approx(2));
  for (int t = 0; t < 3; ++t)
    for (int j = 0; j < 2; ++j) {
      double d = 0;
      for (int k = 0; k < 4; ++k) d += double(r.rotation(t, j)[size_t(k)]) * c.rotation(t, j)[size_t(k)];
      CHECK(std::fabs(d) == Approx(1).margin(1e-6));
    }
}
