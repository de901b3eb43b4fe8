#include <catch2/catch.hpp>

#include "io/io_test_util.h"
#include "io/rig_txt.h"

using namespace pup;

namespace {

rig::Skeleton three_joints() {
  rig::Skeleton s;
  s.names = {"hips", "left leg", "spine"};
  s.joints = {{0, 1, 0}, {0.1f, 0.5f, 0}, {0, 1.5f, -0.25f}};
  s.parents = {-1, 0, 0};
  return s;
}

}  // namespace

TEST_CASE("io.rig_txt: the writer's exact text (%.8f joints, %.6f weights, whitespace-free names)") {
  rig::Skeleton s = three_joints();
  rig::SkinWeights w;
  w.num_vertices = 3;
  w.num_joints = 3;
  w.w = {1, 0, 0, 0.25f, 0.75f, 0, 0, 0, 0};  // vertex 2 has no weight: no skin line
  std::string expect =
      "joints hips 0.00000000 1.00000000 0.00000000\n"
      "joints left_leg 0.10000000 0.50000000 0.00000000\n"
      "joints spine 0.00000000 1.50000000 -0.25000000\n"
      "root hips\n"
      "hier hips left_leg\n"
      "hier hips spine\n"
      "skin 0 hips 1.000000\n"
      "skin 1 hips 0.250000 left_leg 0.750000\n";
  CHECK(io::format_rig_txt(s, &w) == expect);
}

TEST_CASE("io.rig_txt: reading orders joints parents first, keeps the file's numbering, tolerates blank lines") {
  std::string dir = test::scratch_dir("rig_read");
  test::write_file(dir + "/r.txt",
                   "# a comment\n"
                   "joints hand 2 1 0\n"
                   "\n"
                   "joints arm 1 1 0\n"
                   "joints root 0 0 0\r\n"
                   "root root\n"
                   "   \n"
                   "hier arm hand\n"
                   "hier root arm\n"
                   "skin 0 hand 0.5 arm 0.5\n"
                   "skin 3 root 1.0\n");
  io::RigTxt r = io::read_rig_txt(dir + "/r.txt");
  CHECK(r.skeleton.names == std::vector<std::string>{"root", "arm", "hand"});
  CHECK(r.skeleton.parents == std::vector<int32_t>{-1, 0, 1});
  CHECK(r.file_joint == std::vector<int32_t>{2, 1, 0});
  CHECK(r.skeleton.joints[2] == rig::Vec3{2, 1, 0});
  REQUIRE(r.has_skin());
  CHECK(r.weights.num_vertices == 4);  // largest index + 1
  CHECK(r.weights.at(0, 2) == 0.5f);
  CHECK(r.weights.at(0, 1) == 0.5f);
  CHECK(r.weights.at(3, 0) == 1.0f);
  CHECK(r.weights.at(1, 0) == 0.0f);
  CHECK(io::read_rig_txt(dir + "/r.txt", 10).weights.num_vertices == 10);
  CHECK_THROWS_WITH(io::read_rig_txt(dir + "/r.txt", 3), Catch::Contains("line 11: vertex index: got 3, expected < 3"));
}

TEST_CASE("io.rig_txt: write then read gives the skeleton and weights back") {
  std::string dir = test::scratch_dir("rig_rt");
  rig::Skeleton s = three_joints();
  rig::SkinWeights w;
  w.num_vertices = 2;
  w.num_joints = 3;
  w.w = {0.2f, 0.3f, 0.5f, 0, 0, 1};
  io::write_rig_txt(dir + "/o.txt", s, &w);
  io::RigTxt r = io::read_rig_txt(dir + "/o.txt", 2);
  REQUIRE(r.skeleton.num_joints() == 3);
  CHECK(r.skeleton.names[1] == "left_leg");
  for (int j = 0; j < 3; ++j)
    for (int a = 0; a < 3; ++a) CHECK(r.skeleton.joints[size_t(j)][size_t(a)] == Approx(s.joints[size_t(j)][size_t(a)]).margin(1e-8));
  for (int v = 0; v < 2; ++v)
    for (int j = 0; j < 3; ++j) CHECK(r.weights.at(v, j) == Approx(w.at(v, j)).margin(1e-6));
  // Skeleton only.
  io::write_rig_txt(dir + "/s.txt", s, nullptr);
  CHECK_FALSE(io::read_rig_txt(dir + "/s.txt").has_skin());
  // Never onto an input.
  io::RigTxtWriteOptions o;
  o.inputs = {dir + "/s.txt"};
  CHECK_THROWS(io::write_rig_txt(dir + "/s.txt", s, nullptr, o));
}

TEST_CASE("io.rig_txt: cycles, two roots and unknown names are errors naming the line") {
  std::string dir = test::scratch_dir("rig_bad");
  auto err = [&](const std::string& text, const std::string& what) {
    test::write_file(dir + "/bad.txt", text);
    CHECK_THROWS_WITH(io::read_rig_txt(dir + "/bad.txt"), Catch::Contains("bad.txt") && Catch::Contains(what));
  };
  const std::string abc = "joints a 0 0 0\njoints b 1 0 0\njoints c 2 0 0\n";
  err(abc + "root a\nhier a b\nhier b c\nhier c b\n", "line 7: joint 'b' gets a second parent");
  err(abc + "hier b c\nhier c b\nhier a b\n", "line 5: 'hier c b' closes a cycle");
  err(abc + "root a\nhier a b\n", "line 3: joint 'c' has no parent, a second root besides 'a' (line 4)");
  err(abc + "root a\nroot b\n", "line 5: second root 'b'");
  err(abc + "root a\nhier a d\n", "line 5: unknown joint 'd'");
  err(abc + "root a\nhier c a\n", "line 5: root 'a' (line 4) given a parent");
  err(abc + "joints a 3 3 3\n", "line 4: joint 'a' already defined on line 1");
  err("joints a 0 x 0\n", "line 1: joint 'a' coordinate: got 'x'");
  err(abc + "root a\nhier a b\nhier a c\nskin 0 a\n", "line 7: got 2 fields after 'skin'");
  err(abc + "root a\nhier a b\nhier a c\nskin 0 a -1\n", "line 7: weight of 'a': got '-1'");
  err(abc + "bones a b\n", "line 4: unknown keyword 'bones'");
  err("\n\n", "no 'joints' lines");
}

TEST_CASE("io.rig_txt: weights follow the file's vertex numbering when the reader split vertices") {
  rig::Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 0, 0}};
  m.triangles = {{0, 1, 2}, {3, 2, 0}};
  m.file_vertex = {0, 1, 2, 1};
  rig::SkinWeights w;
  w.num_vertices = 4;
  w.num_joints = 2;
  w.w = {1, 0, 0, 1, 0.5f, 0.5f, 0.3f, 0.7f};
  rig::SkinWeights f = io::weights_by_file_vertex(m, w);
  REQUIRE(f.num_vertices == 3);
  CHECK(f.at(1, 1) == 1.0f);  // the first copy of file vertex 1 wins
  CHECK(f.at(2, 0) == 0.5f);
}
