#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/pup.h"
#include "fixtures.h"
#include "io/safetensors.h"
#include "rig/skin_input.h"
#include "test_util.h"

using namespace pup;
using pup::test::max_abs_diff;

namespace {

const char* kFixture = "fixtures/skinning_tiny";

std::string fixture_path(const std::string& file) { return test::shared_dir() + "/" + kFixture + "/" + file; }

std::string read_text(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  REQUIRE(f.good());
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// Max |a - b| with inf == inf counted as equal and any other non-finite mismatch as inf.


std::vector<rig::Vec3d> rows3(const Tensor& t) {
  auto v = t.to_vector<double>();
  std::vector<rig::Vec3d> out(size_t(t.size(0)));
  for (size_t i = 0; i < out.size(); ++i) out[i] = {v[i * 3], v[i * 3 + 1], v[i * 3 + 2]};
  return out;
}

Tensor tensor3(const std::vector<rig::Vec3d>& p) {
  std::vector<double> v;
  for (const auto& x : p) v.insert(v.end(), x.begin(), x.end());
  return from_vector<double>(v, {int64_t(p.size()), 3});
}

// The fixture stores the reference's float64 intermediates as float32.
Tensor tensor3_f32(const std::vector<rig::Vec3d>& p) { return tensor3(p).to(DType::F32); }

// Edge pairs as a sorted list: the reference's edge order is a Python set's iteration order.
std::vector<std::array<int64_t, 2>> sorted_pairs(const Tensor& e) {
  auto v = e.to_vector<int64_t>();
  std::vector<std::array<int64_t, 2>> out;
  for (size_t i = 0; i + 1 < v.size(); i += 2) out.push_back({v[i], v[i + 1]});
  std::sort(out.begin(), out.end());
  return out;
}

struct Fixture {
  TensorMap in;
  std::string obj_text, rig_text;
  Fixture() {
    in = io::read_safetensors(fixture_path("inputs.safetensors")).tensors;
    obj_text = read_text(fixture_path("input_mesh.obj"));
    rig_text = read_text(fixture_path("input_rig.txt"));
  }
  rig::SkinStageData stage() const {
    rig::SkinStageData d;
    d.cloud = in.at("raw_pc_w_norm_fp16");
    d.vertices = rows3(in.at("raw_vertices_unit_cube"));
    d.joints = rows3(in.at("raw_rig_joints_norm"));
    auto b = in.at("raw_rig_bones").to_vector<int64_t>();
    for (size_t i = 0; i < b.size(); i += 2) d.bones.push_back({int32_t(b[i]), int32_t(b[i + 1])});
    d.root = int32_t(in.at("raw_rig_root_index").item());
    auto e = in.at("raw_edges").to_vector<int64_t>();
    for (size_t i = 0; i < e.size(); i += 2) d.edges.push_back({e[i], e[i + 1]});
    return d;
  }
};

// Every tensor the reference's _process_data hands the network, compared with the fixture.
void check_against_fixture(const rig::SkinInputs& s, const TensorMap& in) {
  // Rows 0..3 of the fixture's queries were overwritten with half-voxel points after the fact.
  CHECK_CLOSE("query_points_normal", narrow(s.query_points_normal, 0, 4, 252),
              narrow(in.at("query_points_normal"), 0, 4, 252), 0.0);
  CHECK_CLOSE("pc_w_norm", s.pc_w_norm, in.at("pc_w_norm"), 0.0);
  CHECK_CLOSE("bone_coor", s.bone_coor, in.at("bone_coor"), 1e-7);
  CHECK(s.valid_mask.dtype() == DType::Bool);
  CHECK(s.valid_mask.to_vector<int64_t>() == in.at("valid_joints_mask").to_vector<int64_t>());
  CHECK_CLOSE("graph_dist", s.graph_dist, in.at("graph_dist"), 0.0);
  CHECK_CLOSE("vertices", s.vertices, in.at("vertices"), 1e-7);
  CHECK(sorted_pairs(s.edges) == sorted_pairs(in.at("edges")));
  CHECK(s.num_joints == 9);
}

}  // namespace

// -------------------------------------------------------------- hand-made cases

TEST_CASE("skin.input: OBJ polygons keep the raw order, fan-triangulate and give unique sorted edges") {
  std::string obj =
      "# comment\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0.5 0.5\nv 2 0 0\n"
      "f 1/1 2/1 3/1 4/1\nf 2 5 3\n";
  rig::ReferenceObj o = rig::parse_reference_obj(obj);
  REQUIRE(o.vertices.size() == 5);
  CHECK(o.vertices[4] == rig::Vec3d{2, 0, 0});
  REQUIRE(o.faces.size() == 2);
  CHECK(o.faces[0] == std::vector<int32_t>{0, 1, 2, 3});
  auto tris = rig::triangulate_fans(o.faces);
  CHECK(tris == std::vector<rig::Tri>{{0, 1, 2}, {0, 2, 3}, {1, 4, 2}});
  auto edges = rig::polygon_edges(o.faces);  // the quad's diagonal is not an edge
  CHECK(edges == std::vector<std::array<int64_t, 2>>{{0, 1}, {0, 3}, {1, 2}, {1, 4}, {2, 3}, {2, 4}});
  CHECK(rig::triangulate_fans({{0, 1, 2, 3, 4}}) == std::vector<rig::Tri>{{0, 1, 2}, {0, 2, 3}, {0, 3, 4}});
  CHECK_THROWS_WITH(rig::parse_reference_obj("v 0 0 0\nf 1 2 3\n", "m.obj"),
                    Catch::Contains("'m.obj' line 2: vertex index 2, expected <= 1"));
  CHECK_THROWS_WITH(rig::parse_reference_obj("v 0 0\n", "m.obj"), Catch::Contains("line 1: got 2 coordinates"));
  CHECK_THROWS_WITH(rig::parse_reference_obj("v 0 0 0\nf -1 1 1\n"), Catch::Contains("positive 1-based index"));
}

TEST_CASE("skin.input: BFS hop counts with a disconnected joint and first-parent bone coordinates") {
  // 0 - 1 - 2, 3 alone; the root is listed last.
  std::string rig = "joints a 0 0 0\njoints b 1 0 0\n\njoints c 2 0 0\njoints d 0 5 0\nhier a b\nhier b c\nroot a\n";
  rig::SkinRig r = rig::parse_skin_rig(rig);
  CHECK(r.names == std::vector<std::string>{"a", "b", "c", "d"});
  CHECK(r.root == 0);
  auto d = rig::bone_graph_distances(4, r.bones);
  const float inf = std::numeric_limits<float>::infinity();
  CHECK(d == std::vector<float>{0, 1, 2, inf, 1, 0, 1, inf, 2, 1, 0, inf, inf, inf, inf, 0});
  CHECK_THROWS_WITH(rig::parse_skin_rig("joints a 0 0 0\nhier a z\nroot a\n", "r.txt"),
                    Catch::Contains("'r.txt' line 2: unknown joint 'z'"));
  CHECK_THROWS_WITH(rig::parse_skin_rig("joints a 0 0 0\n", "r.txt"), Catch::Contains("no 'root' line"));
  CHECK_THROWS_WITH(rig::parse_skin_rig("joints a 0 0 0\njoints a 1 0 0\nroot a\n"), Catch::Contains("defined twice"));

  // A cloud whose bbox is [-1, 1]^3 in float16: centre 0, extent 2 (+1e-5).
  std::vector<float> cloud;
  for (int i = 0; i < 8; ++i) {
    float p[3] = {float(i & 1 ? 1 : -1), float(i & 2 ? 1 : -1), float(i & 4 ? 1 : -1)};
    cloud.insert(cloud.end(), {p[0], p[1], p[2], 0.0f, 0.0f, 2.0f});
  }
  rig::SkinStageData sd;
  sd.cloud = from_vector<float>(cloud, {8, 6});
  sd.joints = {{0, 0, 0}, {0.5, 0, 0}, {2, 0, 0}, {0, 0.25, 0}};
  sd.vertices = {{1, 1, 1}};
  sd.bones = r.bones;
  sd.root = r.root;
  sd.edges = {};
  rig::SkinInputs s = rig::process_skin_data(sd, from_vector<int64_t>({7, 0}, {2}), 5);
  const double sc = 2.0 + 1e-5;
  // [parent | self]: root its own parent, 'd' has no parent (zeros), 'c' clipped to 0.5.
  std::vector<double> want_bc = {0, 0, 0, 0, 0, 0,
                                 0, 0, 0, 0.5 / sc, 0, 0,
                                 0.5 / sc, 0, 0, 0.5, 0, 0,
                                 0, 0, 0, 0, 0.25 / sc, 0,
                                 0, 0, 0, 0, 0, 0};
  CHECK(max_abs_diff(s.bone_coor, from_vector<double>(want_bc, {5, 6})) < 1e-7);
  CHECK(s.valid_mask.to_vector<int64_t>() == std::vector<int64_t>{1, 1, 1, 1, 0});
  CHECK(s.graph_dist.at({0, 2}) == 2);
  CHECK(s.graph_dist.at({0, 3}) == inf);
  CHECK(s.graph_dist.at({4, 4}) == 999);
  CHECK(s.graph_dist.at({1, 4}) == 999);
  // Queries: rows 7 and 0 of the cloud, xyz = +-1 / 2 in float16 (0.5 exactly), raw normals.
  CHECK(s.query_points_normal.to_vector<float>() == std::vector<float>{0.5f, 0.5f, 0.5f, 0, 0, 2, -0.5f, -0.5f, -0.5f, 0, 0, 2});
  // Michelangelo gets the points scaled to max |.| = 0.9995 (in float16) and unit normals.
  CHECK(s.pc_w_norm.at({0, 0}) == Approx(-0.99951171875).epsilon(0));
  CHECK(s.pc_w_norm.at({0, 5}) == 1.0);
  CHECK(s.vertices.at({0, 2}) == Approx(1.0 / sc).margin(1e-7));
  CHECK_THROWS_WITH(rig::process_skin_data(sd, from_vector<int64_t>({8}, {1}), 5), Catch::Contains("query_index[0]: got 8"));
  CHECK_THROWS_WITH(rig::process_skin_data(sd, from_vector<int64_t>({0}, {1}), 3),
                    Catch::Contains("joints: got 4, expected at most max_joints = 3"));
}

TEST_CASE("skin.input: a parents-first skeleton converts to the reference's rig view") {
  rig::Skeleton sk;
  sk.names = {"root", "a", "b"};
  sk.joints = {{0, 0, 0}, {0, 1, 0}, {0, 2, 0}};
  sk.parents = {-1, 0, 1};
  rig::SkinRig r = rig::skin_rig_from_skeleton(sk);
  CHECK(r.root == 0);
  CHECK(r.bones == std::vector<std::array<int32_t, 2>>{{0, 1}, {1, 2}});
  CHECK(r.joints[2] == rig::Vec3d{0, 2, 0});
}

TEST_CASE("skin.input: the float16 cloud format of process_mesh_to_pc") {
  std::vector<rig::Vec3d> p = {{0, 0, 0}, {2, 1, 0}, {1, 3, 4}}, n = {{0, 0, 1}, {0.1, 0.2, 0.3}, {1, 0, 0}};
  Tensor c = rig::reference_cloud_fp16(p, n);
  REQUIRE(c.shape() == Shape{3, 6});
  // Centre (1, 1.5, 2), max |x - c| = 2 -> scale 0.9995 / 2, then float16.
  CHECK(c.at({2, 2}) == double(f16_to_f32(f32_to_f16(float(2 * 0.9995 / 2)))));
  CHECK(c.at({1, 4}) == double(f16_to_f32(f32_to_f16(0.2f))));
  for (float v : c.to_vector<float>()) CHECK(v == f16_to_f32(f32_to_f16(v)));
}

// -------------------------------------------------------------- golden: skinning_tiny

TEST_CASE("skin.input: OBJ and rig loaders equal the reference's (skinning_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Fixture f;
  rig::ReferenceObj o = rig::parse_reference_obj(f.obj_text, "input_mesh.obj");
  CHECK_CLOSE("raw_obj_vertices", tensor3_f32(o.vertices), f.in.at("raw_obj_vertices"), 0.0);
  std::vector<int64_t> tris;
  for (const auto& t : rig::triangulate_fans(o.faces)) tris.insert(tris.end(), t.begin(), t.end());
  CHECK(tris == f.in.at("raw_triangles").to_vector<int64_t>());
  auto edges = rig::polygon_edges(o.faces);
  CHECK(std::is_sorted(edges.begin(), edges.end()));
  CHECK(edges == sorted_pairs(f.in.at("raw_edges")));
  CHECK(edges == sorted_pairs(f.in.at("edges")));

  rig::SkinRig r = rig::parse_skin_rig(f.rig_text, "input_rig.txt");
  CHECK(r.root == f.in.at("raw_rig_root_index").item());
  std::vector<int64_t> bones;
  for (const auto& b : r.bones) bones.insert(bones.end(), b.begin(), b.end());
  CHECK(bones == f.in.at("raw_rig_bones").to_vector<int64_t>());
  auto gd = rig::bone_graph_distances(r.num_joints(), r.bones);
  CHECK_CLOSE("raw_graph_dist_raw", from_vector<float>(gd, {9, 9}), f.in.at("raw_graph_dist_raw"), 0.0);

  rig::Affine cube = rig::skin_vertex_cube(o.vertices);
  std::vector<rig::Vec3d> vc, jc;
  for (const auto& v : o.vertices) vc.push_back(cube.apply(v));
  for (const auto& j : r.joints) jc.push_back(cube.apply(j));
  CHECK_CLOSE("raw_vertices_unit_cube", tensor3_f32(vc), f.in.at("raw_vertices_unit_cube"), 0.0);
  CHECK_CLOSE("raw_rig_joints_norm", tensor3_f32(jc), f.in.at("raw_rig_joints_norm"), 0.0);
}

TEST_CASE("skin.input: _process_data outputs equal the reference's (skinning_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Fixture f;
  SECTION("from the reference's loader outputs") {
    check_against_fixture(rig::process_skin_data(f.stage(), f.in.at("query_index")), f.in);
  }
  SECTION("the whole preparation from the OBJ and rig text") {
    rig::SkinInputs s = rig::prepare_skin_inputs(rig::parse_reference_obj(f.obj_text),
                                                 rig::parse_skin_rig(f.rig_text), f.in.at("raw_pc_w_norm_fp16"),
                                                 f.in.at("query_index"));
    check_against_fixture(s, f.in);
  }
  SECTION("float16 storage of the cloud gives the same") {
    rig::SkinStageData d = f.stage();
    d.cloud = d.cloud.to(DType::F16);
    check_against_fixture(rig::process_skin_data(d, f.in.at("query_index")), f.in);
  }
}
