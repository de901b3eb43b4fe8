#include <catch2/catch.hpp>

#include "cli_util.h"
#include "fixtures.h"

#include <filesystem>
#include <fstream>
#include <string>

#include "core/tensor.h"
#include "io/safetensors.h"

namespace fs = std::filesystem;

namespace {

using pup::test::puppeteer;
using pup::test::Run;

fs::path scratch(const std::string& name) { return pup::test::scratch("cli_inspect", name); }
const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";
bool has(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

}  // namespace

TEST_CASE("cli.inspect: the bundled glTF sample, as text and as JSON") {
  Run t = puppeteer("inspect '" + kCrow + "'");
  INFO(t.out);
  REQUIRE(t.code == 0);
  CHECK(has(t.out, "vertices          527"));
  CHECK(has(t.out, "9 joints (9 carry weight), root 'Body'"));
  CHECK(has(t.out, "clips             2"));
  Run j = puppeteer("inspect '" + kCrow + "' --json");
  INFO(j.out);
  REQUIRE(j.code == 0);
  CHECK(j.out.front() == '{');
  CHECK(has(j.out, "\"vertices\":527,\"faces\":542"));
  CHECK(has(j.out, "\"joints\":9"));
  CHECK(has(j.out, "\"nonmanifold_edges\":0"));
  CHECK(has(j.out, "\"name\":\"Idle (crow_flight)\",\"frames\":99"));
}

TEST_CASE("cli.inspect: topology of an OBJ with a fin, a degenerate face and two parts") {
  fs::path obj = scratch("fin.obj");
  // A tetrahedron (closed), a fourth face on one of its edges (non-manifold), a zero-area face and
  // a separate triangle far away.
  std::ofstream(obj) << "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nv 1 1 1\nv 5 5 5\nv 6 5 5\nv 5 6 5\nv 2 0 0\n"
                        "f 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\nf 1 2 5\nf 1 2 9\nf 6 7 8\n";
  Run j = puppeteer("inspect '" + obj.string() + "' --json");
  INFO(j.out);
  REQUIRE(j.code == 0);
  CHECK(has(j.out, "\"vertices\":9,\"faces\":7"));
  CHECK(has(j.out, "\"components\":2"));
  CHECK(has(j.out, "\"nonmanifold_edges\":1"));  // edge 1-2 has 4 faces
  CHECK(has(j.out, "\"degenerate_faces\":1"));   // 1 2 9 lie on the x axis
  CHECK(has(j.out, "\"skins\":0"));
}

TEST_CASE("cli.inspect: a rig txt and a safetensors file") {
  fs::path txt = scratch("rig.txt");
  std::ofstream(txt) << "joints hips 0 0 0\njoints spine 0 1 0\njoints head 0 2 0\njoints arm 1 1 0\nroot hips\n"
                        "hier hips spine\nhier spine head\nhier spine arm\nskin 0 hips 1.0\nskin 4 head 0.5 arm 0.5\n";
  Run r = puppeteer("inspect '" + txt.string() + "' --json");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(has(r.out, "\"joints\":4,\"root\":\"hips\",\"depth\":2,\"leaves\":2,\"skin_vertices\":5"));

  fs::path st = scratch("t.safetensors");
  pup::io::write_safetensors(st.string(),
                             {{"b.weight", pup::zeros({3, 4})}, {"a.bias", pup::zeros({5}, pup::DType::BF16)}},
                             {{"puppeteer.note", "hello"}});
  Run s = puppeteer("inspect '" + st.string() + "' --json --names 1");
  INFO(s.out);
  REQUIRE(s.code == 0);
  CHECK(has(s.out, "\"tensors\":2"));
  CHECK(has(s.out, "\"dtypes\":{\"bf16\":1,\"f32\":1}"));
  CHECK(has(s.out, "\"bytes\":58"));  // 12 x 4 + 5 x 2
  CHECK(has(s.out, "\"puppeteer.note\":\"hello\""));
  CHECK(has(s.out, "\"variant\":\"unknown\""));
  CHECK(has(s.out, "\"first\":[{\"name\":\"b.weight\",\"dtype\":\"f32\",\"shape\":[3,4]}]"));  // header order
  Run h = puppeteer("inspect '" + st.string() + "'");
  CHECK(h.code == 0);
  CHECK(has(h.out, "puppeteer.note = hello"));
}

TEST_CASE("cli.inspect: usage and bad input exit codes") {
  CHECK(puppeteer("inspect").code == 1);
  CHECK(puppeteer("inspect a b").code == 1);
  CHECK(puppeteer("inspect --bogus x").code == 1);
  Run h = puppeteer("inspect --help");
  CHECK(h.code == 0);
  CHECK(has(h.out, "usage: puppeteer inspect"));
  Run missing = puppeteer("inspect /nonexistent/file.glb");
  CHECK(missing.code == 2);
  CHECK(has(missing.out, "/nonexistent/file.glb"));
  fs::path junk = scratch("junk.xyz");
  std::ofstream(junk) << "hello";
  CHECK(puppeteer("inspect '" + junk.string() + "'").code == 2);
}

TEST_CASE("cli.inspect: official-layout checkpoints are recognised") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth/skeleton_tiny_fp16.pth");
  Run p = puppeteer("inspect '" + pup::test::shared_dir() + "/fixtures/torch_pth/skeleton_tiny_fp16.pth' --json");
  INFO(p.out);
  REQUIRE(p.code == 0);
  CHECK(has(p.out, "\"format\":\"pth (zip)\""));
  CHECK(has(p.out, "\"tensors\":130"));
  CHECK(has(p.out, "\"dtypes\":{\"f16\":130}"));
  CHECK(has(p.out, "\"variant\":\"skeleton-joint\""));
}
