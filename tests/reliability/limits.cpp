// Hostile headers through the real binary: sizes declared far beyond what the file holds are
// refused with a clear error (exit 2) before anything is allocated for them. The child runs under
// a 1 GiB address-space cap (Release builds), so a reader that trusted the header would fail
// with an allocation error (exit 3) or be killed instead of printing the reader's message.
#include <catch2/catch.hpp>

#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>

#include "rel_util.h"

namespace fs = std::filesystem;
using namespace std::string_literals;
using pup::test::ChildResult;

namespace {

constexpr long long kCap = 1LL << 30;

fs::path dir() {
  static fs::path d = pup::test::fresh_dir("limits");
  return d;
}

void write(const fs::path& p, const std::string& bytes) { std::ofstream(p, std::ios::binary) << bytes; }

ChildResult rig(const fs::path& in, const std::vector<std::string>& extra = {}) {
  std::vector<std::string> args{"rig", in.string(), "-o", (dir() / "out.glb").string(), "--quiet"};
  args.insert(args.end(), extra.begin(), extra.end());
  return pup::test::run_puppeteer(args, dir() / "log.txt", pup::test::kSanitized ? 0 : kCap);
}

void expect_refused(const ChildResult& r, const std::string& part) {
  INFO(r.out);
  CHECK(r.exited);
  CHECK(r.code == 2);
  CHECK(r.out.find(part) != std::string::npos);
  CHECK(!fs::exists(dir() / "out.glb"));
}

}  // namespace

TEST_CASE("reliability.limits: a PLY header declaring 10^12 vertices is refused before allocating") {
  fs::path p = dir() / "huge.ply";
  write(p, "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\n"
           "property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n"
           "end_header\n" + std::string(64, '\0'));
  expect_refused(rig(p), "element 'vertex' count: got 1000000000000");
  // A face count the body cannot hold, after a valid vertex block.
  std::string body(36, '\0');
  write(p, "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
           "property float z\nelement face 4000000000\nproperty list uchar int vertex_indices\nend_header\n" + body);
  expect_refused(rig(p), "element 'face' count: got 4000000000");
}

TEST_CASE("reliability.limits: absurd OBJ face indices are refused naming the line") {
  fs::path p = dir() / "bad.obj";
  const std::string v = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
  write(p, v + "f 1 2 99999999999999\n");
  expect_refused(rig(p), "line 4: face vertex index: got 99999999999999");
  write(p, v + "f 1 2 -9223372036854775808\n");
  expect_refused(rig(p), "line 4: face vertex index: got -9223372036854775808");
  write(p, v + "f 1 2 99999999999999999999999\n");  // does not fit 64 bits at all
  expect_refused(rig(p), "line 4: face vertex index: got '99999999999999999999999'");
  write(p, v + "f 0 1 2\n");
  expect_refused(rig(p), "line 4: face vertex index: got 0");
}

TEST_CASE("reliability.limits: a binary STL claiming a billion triangles is refused") {
  fs::path p = dir() / "huge.stl";
  std::string s(80, ' ');
  uint32_t n = 1000000000;
  s.append(reinterpret_cast<const char*>(&n), 4);
  s.append(50, '\0');  // one triangle's worth of bytes
  write(p, s);
  ChildResult r = rig(p);
  INFO(r.out);
  CHECK(r.code == 2);
  CHECK(r.out.find("huge.stl") != std::string::npos);
}

TEST_CASE("reliability.limits: a glTF accessor reaching past its buffer is refused") {
  fs::path p = dir() / "past.gltf";
  write(p, R"({"asset":{"version":"2.0"},"buffers":[{"byteLength":36,"uri":"data:application/octet-stream;base64,)" +
               std::string(48, 'A') +
               R"("}],"bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":36}],)"
               R"("accessors":[{"bufferView":0,"componentType":5126,"count":3000000000,"type":"VEC3"}],)"
               R"("meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}],"nodes":[{"mesh":0}],)"
               R"("scenes":[{"nodes":[0]}],"scene":0})");
  ChildResult r = rig(p);
  INFO(r.out);
  CHECK(r.code == 2);
  CHECK(r.out.find("past.gltf") != std::string::npos);
  CHECK(r.out.find("accessor") != std::string::npos);
}

TEST_CASE("reliability.limits: a safetensors checkpoint declaring 10^12 elements is refused") {
  fs::path p = dir() / "huge.safetensors";
  std::string header = R"({"w":{"dtype":"F32","shape":[1000000,1000000],"data_offsets":[0,4000000000000]}})";
  uint64_t n = header.size();
  std::string s(reinterpret_cast<const char*>(&n), 8);
  write(p, s + header + std::string(16, '\0'));
  fs::path mesh = dir() / "tri.obj";
  write(mesh, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  ChildResult r = rig(mesh, {"--weights-skeleton", p.string(), "--weights-skin", p.string()});
  expect_refused(r, "huge.safetensors");
  CHECK(r.out.find("run past the data section") != std::string::npos);
}

TEST_CASE("reliability.limits: a checkpoint pickle nesting a million levels is refused") {
  // A legacy torch.save file: magic number, protocol 1001, sys_info, then the object pickle,
  // here a million MARKs deep.
  std::string magic = "\x80\x02\x8a\x0a\x6c\xfc\x9c\x46\xf9\x20\x6a\xa8\x50\x19."s;
  std::string proto = "\x80\x02M\xe9\x03."s;
  std::string sys = "\x80\x02}."s;
  std::string deep = "\x80\x02"s + std::string(1000000, '(') + ".";
  fs::path p = dir() / "deep.pth";
  write(p, magic + proto + sys + deep);
  ChildResult r = pup::test::run_puppeteer({"convert", p.string(), "-o", (dir() / "deep.safetensors").string()},
                                           dir() / "log.txt", pup::test::kSanitized ? 0 : kCap);
  INFO(r.out);
  CHECK(r.code == 2);
  CHECK(r.out.find("deep.pth") != std::string::npos);
  CHECK(r.out.find("deeper than") != std::string::npos);
  CHECK(!fs::exists(dir() / "deep.safetensors"));
}

TEST_CASE("reliability.limits: PLY fuzz findings stay fixed (float index overflow, empty element of 10^12 items)") {
  // Both are kept as fuzz/regressions/ply/ inputs too. A float-typed index list holding 1e30 was
  // converted to int64 (undefined behaviour); now it is an error naming the face.
  const std::string head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n";
  fs::path p = dir() / "float_index.ply";
  write(p, head + "element face 1\nproperty list uchar float vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 1e30\n");
  expect_refused(rig(p), "face 0 vertex index: got 1e+30, expected an integer");
  // An element without properties declared 10^12 times was looped over item by item (a hang).
  p = dir() / "empty_element.ply";
  write(p, head + "element pad 1000000000000\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                  "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  ChildResult r = pup::test::run_puppeteer({"rig", p.string(), "-o", (dir() / "pad.glb").string(), "--quiet"},
                                           dir() / "log.txt", pup::test::kSanitized ? 0 : kCap, 120);
  INFO(r.out);
  CHECK(!r.timed_out);
  CHECK(r.code == 0);
}
