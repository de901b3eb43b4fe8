// glTF reading on small hand-assembled files: every feature is exercised by a file whose expected
// content is known by construction, and every malformation by a file that has exactly that flaw.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "core/error.h"
#include "io/gltf.h"
#include "io/io_test_util.h"

using namespace pup;
using pup::test::Blob;

namespace {

std::string view(size_t off, size_t len, int stride = 0) {
  std::string s = "{\"buffer\":0,\"byteOffset\":" + std::to_string(off) + ",\"byteLength\":" + std::to_string(len);
  if (stride) s += ",\"byteStride\":" + std::to_string(stride);
  return s + "}";
}

std::string doc(const std::string& body, size_t bin_len, const std::string& buffer_extra = "") {
  return "{\"asset\":{\"version\":\"2.0\"},\"buffers\":[{\"byteLength\":" + std::to_string(bin_len) + buffer_extra +
         "}]," + body + "}";
}

// A quad with interleaved position+normal (stride 24), normalized uint16 UVs and uint8 indices.
struct Quad {
  std::string json, bin;
};
Quad quad_file(const std::string& buffer_extra = "") {
  Blob b;
  std::vector<float> inter = {0, 0, 0, 0, 0, 2, 1, 0, 0, 0, 0, 2, 1, 1, 0, 0, 0, 2, 0, 1, 0, 0, 0, 2};
  std::vector<uint16_t> uv = {0, 0, 65535, 0, 65535, 65535, 0, 32768};
  std::vector<uint8_t> idx = {0, 1, 2, 0, 2, 3};
  size_t o0 = b.add(inter), o1 = b.add(uv), o2 = b.add(idx);
  b.pad();
  std::string body =
      "\"bufferViews\":[" + view(o0, 96, 24) + "," + view(o1, 16) + "," + view(o2, 6) +
      "],\"accessors\":["
      "{\"bufferView\":0,\"componentType\":5126,\"count\":4,\"type\":\"VEC3\",\"min\":[0,0,0],\"max\":[1,1,0]},"
      "{\"bufferView\":0,\"byteOffset\":12,\"componentType\":5126,\"count\":4,\"type\":\"VEC3\"},"
      "{\"bufferView\":1,\"componentType\":5123,\"normalized\":true,\"count\":4,\"type\":\"VEC2\"},"
      "{\"bufferView\":2,\"componentType\":5121,\"count\":6,\"type\":\"SCALAR\"}],"
      "\"meshes\":[{\"primitives\":[{\"attributes\":{\"POSITION\":0,\"NORMAL\":1,\"TEXCOORD_0\":2},\"indices\":3}]}],"
      "\"nodes\":[{\"mesh\":0,\"name\":\"quad\"}],\"scenes\":[{\"nodes\":[0]}],\"scene\":0";
  return {doc(body, b.bytes.size(), buffer_extra), b.bytes};
}

void check_quad(const rig::Mesh& m) {
  REQUIRE(m.num_vertices() == 4);
  REQUIRE(m.num_triangles() == 2);
  CHECK(m.positions[2] == rig::Vec3{1, 1, 0});
  CHECK(m.positions[3] == rig::Vec3{0, 1, 0});
  CHECK(m.triangles[1] == rig::Tri{0, 2, 3});
  REQUIRE(m.normals.size() == 4);
  CHECK(m.normals[1][2] == Approx(1.0f));  // stored as (0,0,2): normalised
  REQUIRE(m.uvs.size() == 4);
  CHECK(m.uvs[1][0] == 1.0f);
  CHECK(m.uvs[3][1] == Approx(32768.0 / 65535.0).epsilon(1e-7));
}

std::string write_glb(const std::string& dir, const std::string& name, const std::string& json, const std::string& bin) {
  std::string p = dir + "/" + name;
  test::write_file(p, test::glb(json, bin));
  return p;
}

}  // namespace

TEST_CASE("io.gltf_read: interleaved byteStride view, normalized uint16 UVs, uint8 indices") {
  std::string dir = test::scratch_dir("gltf_quad");
  Quad q = quad_file();
  io::GltfModel g = io::read_gltf(write_glb(dir, "quad.glb", q.json, q.bin));
  check_quad(g.mesh);
  CHECK_FALSE(g.has_skin());
  CHECK(g.mesh.parts.size() == 1);
  CHECK(g.mesh.parts[0].name == "quad");
}

TEST_CASE("io.gltf_read: .gltf with a data-URI buffer and with an external .bin read the same") {
  std::string dir = test::scratch_dir("gltf_uri");
  Quad plain = quad_file();
  Quad q1 = quad_file(",\"uri\":\"data:application/octet-stream;base64," + test::base64(plain.bin) + "\"");
  test::write_file(dir + "/embedded.gltf", q1.json);
  check_quad(io::read_gltf(dir + "/embedded.gltf").mesh);
  Quad q2 = quad_file(",\"uri\":\"quad data.bin\"");
  test::write_file(dir + "/external.gltf", q2.json);
  test::write_file(dir + "/quad data.bin", plain.bin);
  check_quad(io::read_gltf(dir + "/external.gltf").mesh);
  // The external file missing is an error naming the file.
  std::filesystem::remove(dir + "/quad data.bin");
  CHECK_THROWS_WITH(io::read_gltf(dir + "/external.gltf"), Catch::Contains("external.gltf"));
}

TEST_CASE("io.gltf_read: strips and fans become triangles, primitives sharing vertices share them") {
  std::string dir = test::scratch_dir("gltf_strip");
  Blob b;
  std::vector<float> pos = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
  std::vector<uint16_t> strip = {0, 1, 2, 3}, fan = {0, 1, 2, 3};
  size_t o0 = b.add(pos), o1 = b.add(strip), o2 = b.add(fan);
  std::string body =
      "\"bufferViews\":[" + view(o0, 48) + "," + view(o1, 8) + "," + view(o2, 8) +
      "],\"accessors\":["
      "{\"bufferView\":0,\"componentType\":5126,\"count\":4,\"type\":\"VEC3\",\"min\":[0,0,0],\"max\":[1,1,0]},"
      "{\"bufferView\":1,\"componentType\":5123,\"count\":4,\"type\":\"SCALAR\"},"
      "{\"bufferView\":2,\"componentType\":5123,\"count\":4,\"type\":\"SCALAR\"}],"
      "\"meshes\":[{\"primitives\":[{\"attributes\":{\"POSITION\":0},\"indices\":1,\"mode\":5},"
      "{\"attributes\":{\"POSITION\":0},\"indices\":2,\"mode\":6}]}],"
      "\"nodes\":[{\"mesh\":0}],\"scenes\":[{\"nodes\":[0]}]";
  rig::Mesh m = io::read_gltf(write_glb(dir, "s.glb", doc(body, b.bytes.size()), b.bytes)).mesh;
  CHECK(m.num_vertices() == 4);
  REQUIRE(m.num_triangles() == 4);
  // Strip: (0,1,2) then (1,3,2) (odd triangles swap to keep the winding). Fan: (0,1,2), (0,2,3).
  CHECK(m.triangles[0] == rig::Tri{0, 1, 2});
  CHECK(m.triangles[1] == rig::Tri{1, 3, 2});
  CHECK(m.triangles[2] == rig::Tri{0, 1, 2});
  CHECK(m.triangles[3] == rig::Tri{0, 2, 3});
  REQUIRE(m.parts.size() == 2);
  CHECK(m.parts[1].first_triangle == 2);
}

TEST_CASE("io.gltf_read: node transforms are baked, an instanced mesh is copied, mirrors flip the winding") {
  std::string dir = test::scratch_dir("gltf_inst");
  Blob b;
  std::vector<float> pos = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  size_t o0 = b.add(pos);
  std::string body =
      "\"bufferViews\":[" + view(o0, 36) + "],\"accessors\":["
      "{\"bufferView\":0,\"componentType\":5126,\"count\":3,\"type\":\"VEC3\",\"min\":[0,0,0],\"max\":[1,1,0]}],"
      "\"meshes\":[{\"primitives\":[{\"attributes\":{\"POSITION\":0}}]}],"
      "\"nodes\":[{\"mesh\":0,\"translation\":[10,0,0]},{\"mesh\":0,\"scale\":[-1,1,1]},"
      "{\"children\":[3],\"matrix\":[2,0,0,0,0,2,0,0,0,0,2,0,0,0,5,1]},"
      "{\"mesh\":0,\"rotation\":[0,0,0.7071067811865476,0.7071067811865476]}],"
      "\"scenes\":[{\"nodes\":[0,1,2]}],\"scene\":0";
  rig::Mesh m = io::read_gltf(write_glb(dir, "i.glb", doc(body, b.bytes.size()), b.bytes)).mesh;
  REQUIRE(m.num_vertices() == 9);
  REQUIRE(m.num_triangles() == 3);
  CHECK(m.positions[1] == rig::Vec3{11, 0, 0});
  CHECK(m.positions[4] == rig::Vec3{-1, 0, 0});
  CHECK(m.triangles[0] == rig::Tri{0, 1, 2});
  CHECK(m.triangles[1] == rig::Tri{3, 5, 4});  // mirrored copy keeps facing outwards
  // Third copy: rotated 90 degrees about z, then scaled by 2 and moved to z = 5.
  CHECK(m.positions[7][0] == Approx(0).margin(1e-6));
  CHECK(m.positions[7][1] == Approx(2));
  CHECK(m.positions[7][2] == Approx(5));
  CHECK(m.positions[8][0] == Approx(-2));
}

TEST_CASE("io.gltf_read: sparse accessors substitute their values, non-indexed primitives use vertex order") {
  std::string dir = test::scratch_dir("gltf_sparse");
  Blob b;
  std::vector<float> pos = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  std::vector<uint8_t> sidx = {1};
  std::vector<float> sval = {5, 5, 5};
  size_t o0 = b.add(pos), o1 = b.add(sidx), o2 = b.add(sval);
  std::string body =
      "\"bufferViews\":[" + view(o0, 36) + "," + view(o1, 1) + "," + view(o2, 12) + "],\"accessors\":["
      "{\"bufferView\":0,\"componentType\":5126,\"count\":3,\"type\":\"VEC3\",\"min\":[0,0,0],\"max\":[5,5,5],"
      "\"sparse\":{\"count\":1,\"indices\":{\"bufferView\":1,\"componentType\":5121},\"values\":{\"bufferView\":2}}}],"
      "\"meshes\":[{\"primitives\":[{\"attributes\":{\"POSITION\":0}}]}],"
      "\"nodes\":[{\"mesh\":0}],\"scenes\":[{\"nodes\":[0]}]";
  rig::Mesh m = io::read_gltf(write_glb(dir, "sp.glb", doc(body, b.bytes.size()), b.bytes)).mesh;
  REQUIRE(m.num_vertices() == 3);
  CHECK(m.positions[0] == rig::Vec3{0, 0, 0});
  CHECK(m.positions[1] == rig::Vec3{5, 5, 5});
  CHECK(m.triangles[0] == rig::Tri{0, 1, 2});
}

namespace {

// Two joints: hip at (0,1,0) rotated 90 degrees about z, knee one unit along the hip's x (world
// (0,2,0)). The skin lists the knee first, so the reader has to reorder parents first. The
// armature node above the hip shifts the rest pose by z = 3 while the inverse bind matrices
// were made without it, so the bind pose sits at z = 3 in the scene.
// Animations: 0 rotates the knee 90 degrees about z (LINEAR), 1 moves the hip up by 2 (STEP),
// 2 is animation 0 as CUBICSPLINE with zero tangents.
std::string skinned_file(const std::string& dir) {
  const float s = float(std::sqrt(0.5));
  char sq[32];
  std::snprintf(sq, sizeof sq, "%.9g", double(s));
  rig::Mat4 w_hip = rig::compose_trs({0, 1, 0}, {0, 0, s, s}, {1, 1, 1});
  rig::Mat4 w_knee = rig::mat4_mul(w_hip, rig::mat4_translation({1, 0, 0}));
  rig::Mat4 ibm_knee = rig::mat4_inverse(w_knee), ibm_hip = rig::mat4_inverse(w_hip);
  Blob b;
  std::vector<float> pos = {0, 1, 0, 0, 2, 0, 1, 3, 0};
  std::vector<uint8_t> j0 = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0}, j1 = {0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0};
  std::vector<float> w0 = {1, 0, 0, 0, 0.5f, 0.5f, 0, 0, 0.6f, 0, 0, 0}, w1 = {0, 0, 0, 0, 0, 0, 0, 0, 0.2f, 0, 0, 0};
  std::vector<float> ibm(ibm_knee.begin(), ibm_knee.end());
  ibm.insert(ibm.end(), ibm_hip.begin(), ibm_hip.end());
  std::vector<float> times = {0, 1};
  std::vector<float> rot = {0, 0, 0, 1, 0, 0, s, s};
  std::vector<float> tr = {0, 1, 0, 0, 3, 0};
  std::vector<float> cubic = {0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, s, s, 0, 0, 0, 0};
  size_t o[10] = {b.add(pos), b.add(j0), b.add(w0), b.add(j1), b.add(w1), b.add(ibm), b.add(times), b.add(rot),
                  b.add(tr), b.add(cubic)};
  size_t len[10] = {36, 12, 48, 12, 48, 128, 8, 32, 24, 96};
  std::string views;
  for (int i = 0; i < 10; ++i) {
    if (i) views += ',';
    views += view(o[i], len[i]);
  }
  auto acc = [](int v, int ct, int n, const char* t, const std::string& extra = "") {
    return "{\"bufferView\":" + std::to_string(v) + ",\"componentType\":" + std::to_string(ct) +
           ",\"count\":" + std::to_string(n) + ",\"type\":\"" + t + "\"" + extra + "}";
  };
  std::string accs = acc(0, 5126, 3, "VEC3", ",\"min\":[0,1,0],\"max\":[1,3,0]") + "," + acc(1, 5121, 3, "VEC4") +
                     "," + acc(2, 5126, 3, "VEC4") + "," + acc(3, 5121, 3, "VEC4") + "," + acc(4, 5126, 3, "VEC4") +
                     "," + acc(5, 5126, 2, "MAT4") + "," + acc(6, 5126, 2, "SCALAR", ",\"min\":[0],\"max\":[1]") +
                     "," + acc(7, 5126, 2, "VEC4") + "," + acc(8, 5126, 2, "VEC3") + "," + acc(9, 5126, 6, "VEC4");
  std::string body =
      "\"bufferViews\":[" + views + "],\"accessors\":[" + accs +
      "],\"meshes\":[{\"primitives\":[{\"attributes\":{\"POSITION\":0,\"JOINTS_0\":1,\"WEIGHTS_0\":2,"
      "\"JOINTS_1\":3,\"WEIGHTS_1\":4}}]}],"
      "\"skins\":[{\"joints\":[2,1],\"inverseBindMatrices\":5}],"
      "\"nodes\":[{\"mesh\":0,\"skin\":0,\"name\":\"body\"},"
      "{\"name\":\"hip\",\"translation\":[0,1,0],\"rotation\":[0,0," + sq + "," + sq +
      "],\"children\":[2]},{\"name\":\"knee\",\"translation\":[1,0,0]},"
      "{\"name\":\"armature\",\"translation\":[0,0,3],\"children\":[1]}],"
      "\"scenes\":[{\"nodes\":[0,3]}],"
      "\"animations\":["
      "{\"name\":\"bend\",\"samplers\":[{\"input\":6,\"output\":7}],\"channels\":[{\"sampler\":0,\"target\":{\"node\":2,\"path\":\"rotation\"}}]},"
      "{\"name\":\"hop\",\"samplers\":[{\"input\":6,\"output\":8,\"interpolation\":\"STEP\"}],\"channels\":[{\"sampler\":0,\"target\":{\"node\":1,\"path\":\"translation\"}}]},"
      "{\"name\":\"bend_cubic\",\"samplers\":[{\"input\":6,\"output\":9,\"interpolation\":\"CUBICSPLINE\"}],\"channels\":[{\"sampler\":0,\"target\":{\"node\":2,\"path\":\"rotation\"}}]}]";
  return write_glb(dir, "skin.glb", doc(body, b.bytes.size()), b.bytes);
}

rig::Vec3 posed(const io::GltfModel& g, int clip, int frame, int vertex) {
  auto m = rig::skinning_matrices(g.skeleton, g.animations[size_t(clip)], frame);
  return rig::skin_vertices(g.mesh.positions, g.weights, m)[size_t(vertex)];
}

void check_vec(const rig::Vec3& a, const rig::Vec3& b) {
  for (int k = 0; k < 3; ++k) CHECK(a[size_t(k)] == Approx(b[size_t(k)]).margin(1e-5));
}

}  // namespace

TEST_CASE("io.gltf_read: skin joints reordered parents first, weights of all sets renormalised, IBM joints") {
  std::string dir = test::scratch_dir("gltf_skin");
  io::GltfModel g = io::read_gltf(skinned_file(dir));
  REQUIRE(g.skeleton.num_joints() == 2);
  CHECK(g.skeleton.names == std::vector<std::string>{"hip", "knee"});
  CHECK(g.skeleton.parents == std::vector<int32_t>{-1, 0});
  CHECK(g.joint_node == std::vector<int32_t>{1, 2});
  // Bind pose placed where the scene's rest pose puts it: the armature's z = 3.
  check_vec(g.skeleton.joints[0], {0, 1, 3});
  check_vec(g.skeleton.joints[1], {0, 2, 3});
  check_vec(g.mesh.positions[2], {1, 3, 3});
  REQUIRE(g.weights.num_vertices == 3);
  CHECK(g.weights.at(0, 0) == 1.0f);
  CHECK(g.weights.at(1, 0) == Approx(0.5));
  CHECK(g.weights.at(1, 1) == Approx(0.5));
  CHECK(g.weights.at(2, 1) == Approx(0.75));  // 0.6 (set 0) and 0.2 (set 1), renormalised
  CHECK(g.weights.at(2, 0) == Approx(0.25));
  // inverse_bind re-based: the joint is the translation of its inverse.
  rig::Mat4 inv = rig::mat4_inverse(g.inverse_bind[1]);
  check_vec({inv[12], inv[13], inv[14]}, g.skeleton.joints[1]);
}

TEST_CASE("io.gltf_read: animations sampled per joint reproduce the file's skinning (LINEAR, STEP, CUBICSPLINE)") {
  std::string dir = test::scratch_dir("gltf_anim");
  std::string path = skinned_file(dir);
  io::GltfModel g = io::read_gltf(path);
  REQUIRE(g.animations.size() == 3);
  const rig::AnimationClip& bend = g.animations[0];
  CHECK(bend.name == "bend");
  REQUIRE(bend.times == std::vector<float>{0, 1});
  // Frame 0 is the bind pose: nothing moves.
  for (int v = 0; v < 3; ++v) check_vec(posed(g, 0, 0, v), g.mesh.positions[size_t(v)]);
  // Knee turned 90 degrees about z: vertex 2 sits at offset (1,1) from the knee, so its knee part
  // goes to (-1, 3); weighted 0.75 knee + 0.25 hip (unmoved at (1, 3)).
  check_vec(posed(g, 0, 1, 2), {0.75f * -1 + 0.25f * 1, 3, 3});
  check_vec(posed(g, 0, 1, 0), {0, 1, 3});
  // STEP translation of the hip by +2 in y moves everything.
  CHECK(g.animations[1].interpolation == "STEP");
  check_vec(posed(g, 1, 1, 0), {0, 3, 3});
  check_vec(posed(g, 1, 1, 2), {1, 5, 3});
  // Resampled at 4 fps, t = 0.5 is a 45 degree bend for both LINEAR (slerp) and the zero-tangent
  // Hermite spline.
  io::GltfReadOptions o;
  o.animation_fps = 4;
  io::GltfModel r = io::read_gltf(path, o);
  REQUIRE(r.animations[0].num_frames() == 5);
  CHECK(r.animations[2].times[2] == Approx(0.5));
  float h = float(std::sqrt(2.0));
  rig::Vec3 expect{0.75f * 0 + 0.25f * 1, 0.75f * (2 + h) + 0.25f * 3, 3};
  check_vec(posed(r, 0, 2, 2), expect);
  check_vec(posed(r, 2, 2, 2), expect);
}

TEST_CASE("io.gltf_read: malformed files give errors naming the file and the problem") {
  std::string dir = test::scratch_dir("gltf_bad");
  Quad q = quad_file();
  std::string good = test::glb(q.json, q.bin);
  auto expect_error = [&](const std::string& name, const std::string& bytes, const std::string& what) {
    std::string p = dir + "/" + name;
    test::write_file(p, bytes);
    CHECK_THROWS_WITH(io::read_gltf(p), Catch::Contains(name) && Catch::Contains(what));
  };
  expect_error("truncated.glb", good.substr(0, good.size() - 40), "truncated");
  expect_error("short.glb", good.substr(0, 10), "truncated");
  auto patched = [&](const std::string& from, const std::string& to) {
    return test::glb(test::replaced(q.json, from, to), q.bin);
  };
  expect_error("bad_index.glb", patched("\"POSITION\":0", "\"POSITION\":7"), "accessor index: got 7, expected < 4");
  expect_error("bad_type.glb", patched("\"POSITION\":0", "\"POSITION\":3"), "type: got SCALAR, expected VEC3");
  expect_error("bad_count.glb", patched("\"normalized\":true,\"count\":4", "\"normalized\":true,\"count\":3"),
               "TEXCOORD_0 count: got 3, expected 4");
  expect_error("past_view.glb", patched("\"count\":6", "\"count\":600"), "past the end of bufferView 2");
  expect_error("past_buffer.glb", patched(view(0, 96, 24), view(0, 9600, 24)), "past the end of buffer 0");
  expect_error("bad_stride.glb", patched("\"byteStride\":24", "\"byteStride\":8"), "byteStride: got 8");
  // An index beyond the vertex count.
  {
    std::string bin = q.bin;
    bin[112 + 2] = 9;  // the indices start at byte 112 (after 96 interleaved + 16 UV bytes)
    std::string p = dir + "/bad_vertex_index.glb";
    test::write_file(p, test::glb(q.json, bin));
    CHECK_THROWS_WITH(io::read_gltf(p), Catch::Contains("index 2: got 9, expected < 4"));
  }
  // A NaN coordinate.
  {
    std::string bin = q.bin;
    float nan = std::nanf("");
    std::memcpy(&bin[24 + 4], &nan, 4);  // vertex 1, y
    std::string p = dir + "/nan.glb";
    test::write_file(p, test::glb(q.json, bin));
    CHECK_THROWS_WITH(io::read_gltf(p), Catch::Contains("vertex 1") && Catch::Contains("non-finite"));
  }
  // A node cycle.
  expect_error("cycle.glb", patched("\"nodes\":[{\"mesh\":0,\"name\":\"quad\"}]",
                                    "\"nodes\":[{\"mesh\":0,\"children\":[1]},{\"children\":[0]}]"),
               "cycle");
  expect_error("draco.glb", patched("\"asset\":{\"version\":\"2.0\"}",
                                    "\"asset\":{\"version\":\"2.0\"},\"extensionsUsed\":[\"KHR_draco_mesh_compression\"],"
                                    "\"extensionsRequired\":[\"KHR_draco_mesh_compression\"]"),
               "KHR_draco_mesh_compression");
  expect_error("not_gltf.gltf", "this is not json", "not a valid glTF");
}

TEST_CASE("io.gltf_read: a joint index beyond the skin's joints is an error naming the vertex") {
  std::string dir = test::scratch_dir("gltf_badjoint");
  std::string p = skinned_file(dir);
  std::string bytes = test::read_file(p);
  // JOINTS_0 of vertex 0 starts right after the 36 position bytes (plus the GLB headers).
  uint32_t json_len;
  std::memcpy(&json_len, bytes.data() + 12, 4);
  size_t bin_start = 20 + json_len + 8;
  bytes[bin_start + 36] = 7;
  test::write_file(p, bytes);
  CHECK_THROWS_WITH(io::read_gltf(p), Catch::Contains("JOINTS_0 vertex 0: got joint 7, expected < 2"));
}

TEST_CASE("io.gltf_read: truncated or corrupted copies of the sample fail with pup::Error or read") {
  // Not a fuzzer (issue 10 has that), a cheap guard: every damaged file must either read or throw
  // our error type; anything else (a crash, a foreign exception) fails the test.
  std::string dir = test::scratch_dir("gltf_damage");
  std::string s = test::read_file(std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb");
  REQUIRE(s.size() > 1000);
  uint32_t json_len;
  std::memcpy(&json_len, s.data() + 12, 4);
  std::mt19937 rng(7);
  int errors = 0;
  for (int it = 0; it < 150; ++it) {
    std::string t = s;
    if (it % 3 == 0) {
      t = t.substr(0, rng() % t.size());
    } else if (it % 3 == 1) {
      for (int k = 0; k < 8; ++k) t[rng() % t.size()] ^= char(1 << (rng() % 8));
    } else {
      for (int k = 0; k < 3; ++k) t[20 + rng() % json_len] = "0123456789-,:{}[]\"e."[rng() % 20];
    }
    test::write_file(dir + "/d.glb", t);
    try {
      io::read_gltf(dir + "/d.glb");
    } catch (const pup::Error& e) {
      ++errors;
      INFO(e.what());
      CHECK(std::string(e.what()).find("d.glb") != std::string::npos);
    }
  }
  CHECK(errors > 50);
}
