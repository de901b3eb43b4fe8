#include <catch2/catch.hpp>

#include "cli_util.h"

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "io/gltf.h"
#include "io/rig_txt.h"
#include "io/safetensors.h"
#include "tests/fixtures.h"

namespace fs = std::filesystem;

namespace {

using pup::test::puppeteer;
using pup::test::Run;

fs::path scratch(const std::string& name) { return pup::test::scratch("cli_neural", name); }

std::string q(const std::string& s) { return "'" + s + "'"; }

const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";
std::string skel_w() { return pup::test::shared_dir() + "/fixtures/skeleton_tiny/weights.safetensors"; }
std::string skin_w() { return pup::test::shared_dir() + "/fixtures/skinning_tiny/weights.safetensors"; }
const std::string kFast = " --points 512 --resolution 48 --threads 1 --quiet";

}  // namespace

TEST_CASE("cli.neural: skeleton then skin with the tiny checkpoints") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skeleton_tiny");
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  fs::path txt = scratch("crow_skel.txt"), glb = scratch("crow_skin.glb"), sglb = scratch("crow_skel.glb");
  Run s = puppeteer("skeleton " + q(kCrow) + " --weights " + q(skel_w()) + " -o " + q(txt.string()) + kFast);
  INFO(s.out);
  REQUIRE(s.code == 0);
  pup::io::RigTxt rt = pup::io::read_rig_txt(txt.string());
  CHECK(rt.skeleton.num_joints() >= 2);
  REQUIRE(puppeteer("skeleton " + q(kCrow) + " --weights " + q(skel_w()) + " -o " + q(sglb.string()) + kFast).code == 0);
  CHECK(pup::io::read_gltf(sglb.string()).skeleton.num_joints() == rt.skeleton.num_joints());
  Run k = puppeteer("skin " + q(kCrow) + " --skeleton " + q(txt.string()) + " --weights " + q(skin_w()) + " -o " +
                    q(glb.string()) + kFast + " --json");
  INFO(k.out);
  REQUIRE(k.code == 0);
  CHECK(k.out.find("\"method\":\"neural\"") != std::string::npos);
  pup::io::GltfModel m = pup::io::read_gltf(glb.string());
  CHECK(m.skeleton.num_joints() == rt.skeleton.num_joints());
  REQUIRE(m.weights.num_vertices == m.mesh.num_vertices());
  for (int64_t v = 0; v < m.weights.num_vertices; ++v) {
    double sum = 0;
    for (int32_t j = 0; j < m.weights.num_joints; ++j) sum += m.weights.at(v, j);
    CHECK(sum == Approx(1.0).margin(1e-5));
  }
}

TEST_CASE("cli.neural: rig with both checkpoints runs the neural method and reports it") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skeleton_tiny");
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  fs::path out = scratch("crow_rig.glb");
  Run r = puppeteer("rig " + q(kCrow) + " -o " + q(out.string()) + " --weights-skeleton " + q(skel_w()) +
                    " --weights-skin " + q(skin_w()) + " --json --points 512 --resolution 48 --threads 1");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("\"method\":\"neural\"") != std::string::npos);
  CHECK(pup::io::read_gltf(out.string()).has_skin());
  CHECK(puppeteer("rig " + q(kCrow) + " -o " + q(out.string()) + " --method neural --quiet").code == 1);
  CHECK(puppeteer("rig " + q(kCrow) + " -o " + q(out.string()) + " --method quantum --quiet").code == 1);
}

TEST_CASE("cli.neural: usage errors exit 1, bad weights exit 2 naming the file") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  fs::path out = scratch("x.txt");
  CHECK(puppeteer("skeleton " + q(kCrow)).code == 1);  // no -o (without --weights it is the geometric skeleton)
  CHECK(puppeteer("skeleton " + q(kCrow) + " --weights " + q(skin_w()) + " -o out.obj").code == 1);
  CHECK(puppeteer("skeleton " + q(kCrow) + " --weights w --seed abc -o " + q(out.string())).code == 1);
  CHECK(puppeteer("skin " + q(kCrow) + " --weights " + q(skin_w()) + " -o x.glb").code == 1);  // no --skeleton
  Run missing = puppeteer("skeleton " + q(kCrow) + " --weights /nonexistent/ckpt.pth -o " + q(out.string()));
  CHECK(missing.code == 2);
  CHECK(missing.out.find("/nonexistent/ckpt.pth") != std::string::npos);
  Run wrong = puppeteer("skeleton " + q(kCrow) + " --weights " + q(skin_w()) + " -o " + q(out.string()) + kFast);
  CHECK(wrong.code == 2);
  CHECK(wrong.out.find(skin_w()) != std::string::npos);
  CHECK(wrong.out.find("skeleton checkpoint") != std::string::npos);
  CHECK_FALSE(fs::exists(out));
}

// Head counts are not in the shapes: a file carrying them in its metadata runs with them (no
// warning), and `rig --weights DIR` finds both checkpoints in a directory.
TEST_CASE("cli.neural: head counts from safetensors metadata, and --weights DIR") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skeleton_tiny");
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  fs::path dir = scratch("ckpts");
  fs::create_directories(dir);
  auto with_metadata = [&](const std::string& from, const fs::path& to, std::map<std::string, std::string> md) {
    pup::io::SafetensorsFile f = pup::io::read_safetensors(from);
    std::vector<std::pair<std::string, pup::Tensor>> ts;
    for (const std::string& n : f.order) ts.emplace_back(n, f.tensors.at(n));
    pup::io::write_safetensors(to.string(), ts, md);
  };
  fs::path sk = dir / "skeleton.safetensors", sn = dir / "skin.safetensors";
  with_metadata(skel_w(), sk, {{"puppeteer.encoder.heads", "4"}, {"puppeteer.decoder.num_attention_heads", "4"}});
  with_metadata(skin_w(), sn, {{"puppeteer.michelangelo.heads", "4"}, {"puppeteer.partfield.transformer_heads", "4"}});
  fs::path a = scratch("meta.txt"), b = scratch("nometa.txt");
  Run with = puppeteer("skeleton " + q(kCrow) + " --weights " + q(sk.string()) + " -o " + q(a.string()) + kFast);
  INFO(with.out);
  REQUIRE(with.code == 0);
  CHECK(with.out.find("warning") == std::string::npos);
  Run without = puppeteer("skeleton " + q(kCrow) + " --weights " + q(skel_w()) + " -o " + q(b.string()) + kFast);
  REQUIRE(without.code == 0);
  CHECK(without.out.find("head count") != std::string::npos);
  std::ifstream fa(a), fb(b);
  std::string ta((std::istreambuf_iterator<char>(fa)), {}), tb((std::istreambuf_iterator<char>(fb)), {});
  CHECK(!ta.empty());
  CHECK(ta != tb);  // 4 decoder heads (metadata) versus the 16 a guess gives
  fs::path out = scratch("dir_rig.glb");
  Run r = puppeteer("rig " + q(kCrow) + " -o " + q(out.string()) + " --weights " + q(dir.string()) +
                    " --json --points 512 --resolution 48 --threads 1");
  INFO(r.out);
  REQUIRE(r.code == 0);
  CHECK(r.out.find("\"method\":\"neural\"") != std::string::npos);
  CHECK(r.out.find("\"warnings\":0") != std::string::npos);
  Run nodir = puppeteer("rig " + q(kCrow) + " -o " + q(out.string()) + " --weights /nonexistent/dir --quiet");
  CHECK(nodir.code == 2);
  CHECK(nodir.out.find("/nonexistent/dir") != std::string::npos);
}
