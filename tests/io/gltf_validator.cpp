// Our GLBs through the Khronos glTF validator (npm package gltf-validator), zero errors required.
// Runs when `node` and the package are found: PUP_GLTF_VALIDATOR names a runner script (like
// tests/io/validate_gltf.js), or a node_modules/gltf-validator sits in the build directory (or
// the source tree); otherwise the test warns "skipped: ..." and passes.
#include <catch2/catch.hpp>

#include <sys/wait.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "fixtures.h"
#include "io/gltf.h"
#include "io/io_test_util.h"
#include "io/mesh_io.h"

using namespace pup;
namespace fs = std::filesystem;

namespace {

struct Validator {
  std::string command;  // prefix; the file path is appended
  std::string why_not;
};

std::string quoted(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

Validator find_validator() {
  if (std::system("command -v node >/dev/null 2>&1") != 0) return {"", "node is not on PATH"};
  if (const char* e = std::getenv("PUP_GLTF_VALIDATOR")) return {"node " + quoted(e), ""};
  std::error_code ec;
  fs::path exe_dir = fs::read_symlink("/proc/self/exe", ec).parent_path();
  std::vector<fs::path> dirs = {exe_dir, exe_dir.parent_path(), fs::current_path(ec), fs::path(PUP_SOURCE_DIR)};
  for (const fs::path& d : dirs)
    if (!d.empty() && fs::exists(d / "node_modules" / "gltf-validator" / "package.json", ec))
      return {"NODE_PATH=" + quoted((d / "node_modules").string()) + " node " +
                  quoted(std::string(PUP_SOURCE_DIR) + "/tests/io/validate_gltf.js"),
              ""};
  return {"", "gltf-validator not installed (run `npm install gltf-validator` in the build directory, "
              "or set PUP_GLTF_VALIDATOR to a runner script)"};
}

struct Report {
  int status = -1;
  std::string output;  // one JSON line per file
  // The "errors" count on the line of `file`, -1 when absent.
  int errors(const std::string& file) const {
    size_t line = output.find(std::string("{\"file\":\"") + file + "\"");
    if (line == std::string::npos) return -1;
    size_t p = output.find("\"errors\":", line);
    size_t end = output.find('\n', line);
    return p == std::string::npos || p > end ? -1 : std::atoi(output.c_str() + p + 9);
  }
};

// One node process for all files: starting node and the validator dominates the run time.
Report validate(const Validator& v, const std::vector<std::string>& files) {
  Report r;
  std::string cmd = v.command;
  for (const std::string& f : files) {
    cmd += ' ';
    cmd += quoted(f);
  }
  cmd += " 2>&1";
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) r.output.append(buf.data(), n);
  int st = ::pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

}  // namespace

TEST_CASE("io.gltf_validator: rigged, animated and converted GLBs have zero validator errors") {
  Validator v = find_validator();
  if (!v.why_not.empty()) {
    WARN("skipped: " << v.why_not);
    return;
  }
  std::string dir = test::scratch_dir("validator");

  // The validator must be able to fail: a POSITION max that the data contradicts is an error.
  {
    std::vector<float> pos = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    std::string bin(reinterpret_cast<const char*>(pos.data()), 36);
    std::string json =
        "{\"asset\":{\"version\":\"2.0\"},\"buffers\":[{\"byteLength\":36}],"
        "\"bufferViews\":[{\"buffer\":0,\"byteLength\":36}],\"accessors\":[{\"bufferView\":0,"
        "\"componentType\":5126,\"count\":3,\"type\":\"VEC3\",\"min\":[0,0,0],\"max\":[5,5,5]}],"
        "\"meshes\":[{\"primitives\":[{\"attributes\":{\"POSITION\":0}}]}],\"nodes\":[{\"mesh\":0}],"
        "\"scenes\":[{\"nodes\":[0]}],\"scene\":0}";
    test::write_file(dir + "/broken.glb", test::glb(json, bin));
    Report r = validate(v, {dir + "/broken.glb"});
    INFO(r.output);
    REQUIRE(r.errors(dir + "/broken.glb") >= 1);
    CHECK(r.status == 1);
  }

  io::GltfModel crow = io::read_gltf(std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb");
  io::write_glb(dir + "/rigged.glb", crow.mesh, crow.skeleton, crow.weights);
  io::GlbWriteOptions anim;
  anim.animations = crow.animations;
  io::write_glb(dir + "/animated.glb", crow.mesh, crow.skeleton, crow.weights, anim);
  io::GlbWriteOptions eight;
  eight.influences = 8;
  eight.animations = {crow.animations[1]};
  io::write_glb(dir + "/eight.glb", crow.mesh, crow.skeleton, crow.weights, eight);

  // OBJ with a texture, converted without a skin.
  test::write_file(dir + "/t.mtl", "newmtl m\nKd 1 0.5 0.25\nmap_Kd t.png\n");
  test::write_file(dir + "/t.png", test::tiny_png());
  test::write_file(dir + "/t.obj",
                   "mtllib t.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 1\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                   "usemtl m\nf 1/1 2/2 3/3 4/4\nf 1/1 2/2 5/3\nf 2/2 3/3 5/4\n");
  rig::Mesh obj = io::read_obj(dir + "/t.obj");
  io::write_glb(dir + "/obj.glb", obj, {}, {});
  std::vector<std::string> files = {dir + "/rigged.glb", dir + "/animated.glb", dir + "/eight.glb", dir + "/obj.glb"};

  // Shared assets with the awkward parts: many primitives and rigid parts (RobotExpressive), a
  // JPEG texture (CesiumMan), an external PNG (GodotHandLeft), three-tree skins (Penguin).
  if (test::have_shared("assets")) {
    for (const char* a : {"RobotExpressive/RobotExpressive.glb", "CesiumMan/CesiumMan.glb",
                          "GodotHandLeft/LeftHandHumanoid.gltf", "Penguin/Penguin.glb"}) {
      io::GltfModel g = io::read_gltf(test::shared_dir() + "/assets/" + a);
      io::GlbWriteOptions o;
      if (!g.animations.empty()) o.animations = {g.animations[0]};
      std::string out = dir + "/" + fs::path(a).stem().string() + ".glb";
      io::write_glb(out, g.mesh, g.skeleton, g.weights, o);
      files.push_back(out);
    }
  }
  Report r = validate(v, files);
  INFO(r.output);
  CHECK(r.status == 0);
  for (const std::string& f : files) {
    INFO(f);
    CHECK(r.errors(f) == 0);
  }
}
