// `--joint-limit fallback|error` of skin / rig / demo: a skeleton over the skinning model's joint
// slots gets bone heat, reported in --json and the text summary, with a warning on stderr.
#include <catch2/catch.hpp>

#include "cli_util.h"

#include <filesystem>
#include <string>

#include "io/gltf.h"
#include "io/mesh_io.h"
#include "io/rig_txt.h"
#include "rig/mesh.h"
#include "tests/fixtures.h"

namespace fs = std::filesystem;

namespace {

using pup::test::puppeteer;
using pup::test::Run;

fs::path scratch(const std::string& name) { return pup::test::scratch("cli_joint_limit", name); }
std::string q(const std::string& s) { return "'" + s + "'"; }
bool has(const std::string& s, const std::string& what) { return s.find(what) != std::string::npos; }

const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";
std::string skel_w() { return pup::test::shared_dir() + "/fixtures/skeleton_tiny/weights.safetensors"; }
std::string skin_w() { return pup::test::shared_dir() + "/fixtures/skinning_tiny/weights.safetensors"; }
const std::string kFast = " --points 512 --resolution 48 --threads 1";

// A chain of `joints` joints across the crow's longest extent, as RigNet txt.
std::string chain_txt(int joints) {
  pup::rig::Mesh mesh = pup::io::read_mesh(kCrow);
  pup::rig::Bounds b = pup::rig::bounds(mesh.positions);
  int axis = 0;
  for (int k = 1; k < 3; ++k)
    if (b.max[k] - b.min[k] > b.max[axis] - b.min[axis]) axis = k;
  pup::rig::Skeleton s;
  for (int j = 0; j < joints; ++j) {
    pup::rig::Vec3 p = b.center();
    p[axis] = b.min[axis] + (b.max[axis] - b.min[axis]) * (float(j) + 0.5f) / float(joints);
    s.joints.push_back(p);
    s.names.push_back("j" + std::to_string(j));
    s.parents.push_back(j - 1);
  }
  fs::path txt = scratch("chain" + std::to_string(joints) + ".txt");
  pup::io::write_rig_txt(txt.string(), s, nullptr);
  return txt.string();
}

}  // namespace

TEST_CASE("cli.joint_limit: skin falls back to bone heat over the slots and says so") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  const std::string txt = chain_txt(75);  // the tiny model has the official 70 slots
  fs::path glb = scratch("crow75.glb");
  const std::string cmd = "skin " + q(kCrow) + " --skeleton " + q(txt) + " --weights " + q(skin_w()) + " -o " +
                          q(glb.string()) + kFast;
  Run j = puppeteer(cmd + " --json --quiet");
  INFO(j.out);
  REQUIRE(j.code == 0);
  CHECK(has(j.out, "\"skin_method\":\"bone_heat\""));
  CHECK(has(j.out, "\"skin_method_reason\":\"75 joints exceed the skinning model's 70 joint slots"));
  CHECK(has(j.out, "warning: skeleton joints: got 75, expected at most 70"));
  CHECK(has(j.out, "\"skeleton joints: got 75, expected at most 70 (the skinning model's joint slots); skinned by "
                   "bone heat instead of the network\""));
  pup::io::GltfModel m = pup::io::read_gltf(glb.string());
  CHECK(m.skeleton.num_joints() == 75);

  Run t = puppeteer(cmd + " --quiet --joint-limit fallback");
  INFO(t.out);
  REQUIRE(t.code == 0);
  CHECK(has(t.out, "skinning: bone_heat (75 joints exceed"));
  CHECK(has(t.out, "warning: skeleton joints: got 75"));

  Run e = puppeteer(cmd + " --quiet --joint-limit error");
  INFO(e.out);
  CHECK(e.code == 2);
  CHECK(has(e.out, "got 75, expected at most 70"));
  CHECK(puppeteer(cmd + " --quiet --joint-limit split").code == 1);
}

TEST_CASE("cli.joint_limit: under the limit the network runs and the report says so") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  REQUIRE_SHARED_OR_SKIP("fixtures/skeleton_tiny");
  const std::string txt = chain_txt(4);
  Run k = puppeteer("skin " + q(kCrow) + " --skeleton " + q(txt) + " --weights " + q(skin_w()) + " -o " +
                    q(scratch("crow4.glb").string()) + kFast + " --json --joint-limit error");
  INFO(k.out);
  REQUIRE(k.code == 0);
  CHECK(has(k.out, "\"skin_method\":\"network\""));
  CHECK(has(k.out, "\"warnings\":["));
  CHECK(!has(k.out, "skeleton joints"));

  // Without a checkpoint skin is bone heat by choice.
  Run g = puppeteer("skin " + q(kCrow) + " --skeleton " + q(txt) + " -o " + q(scratch("crow4g.glb").string()) + kFast +
                    " --json");
  REQUIRE(g.code == 0);
  CHECK(has(g.out, "\"skin_method\":\"bone_heat\",\"skin_method_reason\":\"no skinning checkpoint given\""));

  Run r = puppeteer("rig " + q(kCrow) + " -o " + q(scratch("rig.glb").string()) + " --weights-skeleton " +
                    q(skel_w()) + " --weights-skin " + q(skin_w()) + kFast + " --json --joint-limit error");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(has(r.out, "\"skin_method\":\"network\""));
  Run rt = puppeteer("rig " + q(kCrow) + " -o " + q(scratch("rig2.glb").string()) + " --quiet" + kFast);
  REQUIRE(rt.code == 0);
  CHECK(has(rt.out, "skinning: bone_heat (the geometric rigger)"));
  CHECK(puppeteer("rig " + q(kCrow) + " -o x.glb --joint-limit maybe").code == 1);
  CHECK(puppeteer("demo -o " + q(scratch("demo").string()) + " --joint-limit error").code == 1);  // needs --weights
}
