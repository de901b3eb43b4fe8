// `puppeteer animate` end to end on a short reference clip (the first 6 frames of Penguin_amuse,
// copied to a scratch folder, 96 px, 30 iterations): it must beat the rest-pose baseline by a
// margin set from measurements, write a GLB that reads back with one 6-frame animation and passes
// the Khronos validator (when installed), write the raw tensors, and use the exit codes.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "cli/cli_util.h"
#include "fixtures.h"
#include "io/frames.h"
#include "io/gltf.h"
#include "io/image.h"
#include "rig/animation.h"

using namespace pup;
namespace fs = std::filesystem;

namespace {

std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

// The number after "key": inside the JSON object that follows "section": (first match).
double json_number(const std::string& s, const std::string& section, const std::string& key) {
  size_t a = section.empty() ? 0 : s.find("\"" + section + "\":");
  REQUIRE(a != std::string::npos);
  size_t b = s.find("\"" + key + "\":", a);
  REQUIRE(b != std::string::npos);
  return std::atof(s.c_str() + b + key.size() + 3);
}

std::string validator_command() {
  if (std::system("command -v node >/dev/null 2>&1") != 0) return "";
  if (const char* e = std::getenv("PUP_GLTF_VALIDATOR")) return std::string("node '") + e + "'";
  std::error_code ec;
  fs::path exe_dir = fs::read_symlink("/proc/self/exe", ec).parent_path();
  for (const fs::path& d : {exe_dir, exe_dir.parent_path(), fs::path(PUP_SOURCE_DIR), fs::path(PUP_SOURCE_DIR) / "build"})
    if (fs::exists(d / "node_modules" / "gltf-validator" / "package.json", ec))
      return "NODE_PATH='" + (d / "node_modules").string() + "' node '" + PUP_SOURCE_DIR + "/tests/io/validate_gltf.js'";
  return "";
}

}  // namespace

TEST_CASE("cli.animate: usage errors exit 1, bad input exits 2") {
  auto r = test::puppeteer("animate");
  CHECK(r.code == 1);
  r = test::puppeteer("animate --help");
  CHECK(r.code == 0);
  CHECK(r.out.find("--ground-truth") != std::string::npos);
  r = test::puppeteer("animate a.glb --video v");
  CHECK(r.code == 1);  // no -o
  r = test::puppeteer("animate a.glb --video v -o o.glb --bogus");
  CHECK(r.code == 1);
  r = test::puppeteer("animate a.glb --video v -o o.glb --view sideways");
  CHECK(r.code == 1);
  r = test::puppeteer("animate a.glb --video v -o o.glb --view front --camera c.json");
  CHECK(r.code == 1);
  r = test::puppeteer("animate a.glb --video v -o o.glb --iters -3");
  CHECK(r.code == 1);
  r = test::puppeteer("animate a.glb --video v -o o.glb --depth-drift -1");
  CHECK(r.code == 1);
  CHECK(r.out.find("--depth-drift") != std::string::npos);
  r = test::puppeteer("animate a.glb --video v -o o.glb --lr-masks 0");
  CHECK(r.code == 1);
  fs::path missing = test::scratch("animate", "missing.glb");
  r = test::puppeteer("animate " + q(missing) + " --video v -o " + q(test::scratch("animate", "o.glb")));
  CHECK(r.code == 2);
  CHECK(r.out.find("missing.glb") != std::string::npos);
  // A GLB without a skin.
  if (fs::exists(fs::path(PUP_SOURCE_DIR) / "samples/0AD_crow/0AD_crow.glb")) {
    io::GltfModel crow = io::read_gltf(std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb");
    fs::path stat = test::scratch("animate", "static.glb");
    io::write_glb(stat.string(), crow.mesh, {}, {});
    fs::path empty_dir = test::scratch("animate", "empty_frames");
    fs::create_directories(empty_dir);
    r = test::puppeteer("animate " + q(stat) + " --video " + q(empty_dir) + " -o " + q(test::scratch("animate", "o.glb")));
    CHECK(r.code == 2);
    CHECK(r.out.find("no skin") != std::string::npos);
    r = test::puppeteer(std::string("animate ") + PUP_SOURCE_DIR + "/samples/0AD_crow/0AD_crow.glb --video " +
                        q(empty_dir) + " -o " + q(test::scratch("animate", "o.glb")));
    CHECK(r.code == 2);
  }
}

TEST_CASE("cli.animate: a short Penguin clip beats the rest pose and exports a valid animated GLB") {
  REQUIRE_SHARED_OR_SKIP("clips/Penguin_amuse/gt.json");
  REQUIRE_SHARED_OR_SKIP("assets/Penguin/Penguin.glb");
  const fs::path src = fs::path(test::shared_dir()) / "clips/Penguin_amuse";
  const fs::path frames = test::scratch("animate", "frames"), masks = test::scratch("animate", "masks");
  fs::create_directories(frames);
  fs::create_directories(masks);
  for (int i = 0; i < 6; ++i) {
    char f[32], m[32];
    std::snprintf(f, sizeof f, "frame_%04d.png", i);
    std::snprintf(m, sizeof m, "mask_%04d.png", i);
    fs::copy_file(src / "frames" / f, frames / f, fs::copy_options::overwrite_existing);
    fs::copy_file(src / "masks" / m, masks / m, fs::copy_options::overwrite_existing);
  }
  const fs::path out = test::scratch("animate", "penguin_anim.glb"), raw = test::scratch("animate", "raw"),
                 prev = test::scratch("animate", "preview");
  auto r = test::puppeteer("animate " + q(fs::path(test::shared_dir()) / "assets/Penguin/Penguin.glb") + " --video " +
                           q(frames) + " --masks " + q(masks) + " --ground-truth " + q(src) +
                           " --no-rgb --size 96 --iters 30 --threads 2 --json --raw " + q(raw) + " --preview " + q(prev) +
                           " -o " + q(out));
  INFO(r.out);
  REQUIRE(r.code == 0);
  const double ours_v = json_number(r.out, "ours", "vertex"), rest_v = json_number(r.out, "rest", "vertex");
  const double ours_2d = json_number(r.out, "ours", "joint_2d_px"), rest_2d = json_number(r.out, "rest", "joint_2d_px");
  // Measured (2026-12-12): vertex 0.0125 vs rest 0.0187, 2D 2.06 px vs rest 3.43 px.
  CHECK(rest_v == Approx(0.0187).margin(5e-4));
  CHECK(ours_v < 0.016);
  CHECK(ours_v < 0.85 * rest_v);
  CHECK(ours_2d < 0.8 * rest_2d);
  CHECK(json_number(r.out, "", "frames") == 6);

  // The GLB: the Penguin's mesh, its joints, one animation of 6 samples at 10 fps.
  io::GltfModel g = io::read_gltf(out.string());
  REQUIRE(g.animations.size() == 1);
  const rig::AnimationClip& c = g.animations[0];
  CHECK(c.num_frames() == 6);
  CHECK(c.times.back() == Approx(0.5f));
  CHECK(g.mesh.num_vertices() == 279);
  CHECK(g.skeleton.num_joints() == 24);
  CHECK(!g.mesh.uvs.empty() == !io::read_gltf(test::shared_dir() + "/assets/Penguin/Penguin.glb").mesh.uvs.empty());
  // Frame 0 is the rest pose: the skinned mesh equals the bind mesh.
  auto rest = rig::skin_vertices(g.mesh.positions, g.weights, rig::skinning_matrices(g.skeleton, c, 0));
  double worst0 = 0, moved = 0;
  for (size_t i = 0; i < rest.size(); ++i)
    for (int k = 0; k < 3; ++k) worst0 = std::max(worst0, double(std::abs(rest[i][size_t(k)] - g.mesh.positions[i][size_t(k)])));
  auto last = rig::skin_vertices(g.mesh.positions, g.weights, rig::skinning_matrices(g.skeleton, c, 5));
  for (size_t i = 0; i < last.size(); ++i)
    for (int k = 0; k < 3; ++k) moved = std::max(moved, double(std::abs(last[i][size_t(k)] - g.mesh.positions[i][size_t(k)])));
  CHECK(worst0 < 1e-4);
  CHECK(moved > 1e-3);

  for (const char* f : {"local_quats.npy", "root_quats.npy", "root_pos.npy", "rest_local_positions.npy"})
    CHECK(fs::exists(raw / f));
  Tensor lq = io::read_npy((raw / "local_quats.npy").string());
  CHECK(lq.shape() == Shape{6, 24, 4});
  CHECK(lq.at({0, 3, 0}) == Approx(1.0).margin(1e-6));  // w first, identity at frame 0

  // `eval --ground-truth` scores the exported GLB itself: the same errors as the run reported.
  auto ev = test::puppeteer("eval " + q(out) + " --ground-truth " + q(src) + " --json");
  INFO(ev.out);
  REQUIRE(ev.code == 0);
  CHECK(json_number(ev.out, "ours", "vertex") == Approx(ours_v).margin(1e-4));
  CHECK(json_number(ev.out, "rest", "vertex") == Approx(rest_v).margin(1e-4));
  CHECK(json_number(ev.out, "ours", "joint_2d_px") == Approx(ours_2d).margin(0.02));
  CHECK(test::puppeteer("eval " + q(fs::path(test::shared_dir()) / "assets/Fox/Fox.glb") + " --ground-truth " + q(src)).code == 2);

  // Previews: six video/render pairs side by side, and the rendered frames; the render of the
  // fitted pose is not blank (grey mesh pixels where the penguin is).
  io::Image cmp = io::read_image((prev / "compare.png").string());
  CHECK(cmp.width == 2 + 6 * (96 + 2));  // 2-pixel gutters around the tiles
  CHECK(cmp.height == 2 + (2 * 96 + 2) + 2);
  int64_t mesh_px = 0;
  for (int y = 2 + 96 + 2; y < cmp.height - 2; ++y)
    for (int x = 2; x < 2 + 96; ++x)
      if (cmp.at(y, x, 0) < 200 && cmp.at(y, x, 0) == cmp.at(y, x, 2)) ++mesh_px;
  CHECK(mesh_px > 300);
  CHECK(fs::exists(prev / "frames.png"));

  // The output never replaces an input.
  r = test::puppeteer("animate " + q(out) + " --video " + q(frames) + " --masks " + q(masks) +
                      " --no-rgb --size 32 --iters 1 --vertex-tracks 0 -o " + q(frames / "frame_0000.png"));
  CHECK(r.code == 2);

  // The depth-drift prior is on by default in masks + tracks mode and --depth-drift 0 removes it.
  const std::string quick = "animate " + q(out) + " --video " + q(frames) + " --masks " + q(masks) +
                            " --no-rgb --size 32 --iters 2 --vertex-tracks 0 --json -o ";
  r = test::puppeteer(quick + q(test::scratch("animate", "drift_on.glb")));
  REQUIRE(r.code == 0);
  CHECK(r.out.find("\"depth_drift\"") != std::string::npos);
  r = test::puppeteer(quick + q(test::scratch("animate", "drift_off.glb")) + " --depth-drift 0");
  REQUIRE(r.code == 0);
  CHECK(r.out.find("\"depth_drift\"") == std::string::npos);

  const std::string v = validator_command();
  if (v.empty()) {
    WARN("skipped the glTF validator: node or gltf-validator not found");
    return;
  }
  r = test::Run();
  FILE* p = ::popen((v + " " + q(out) + " 2>&1").c_str(), "r");
  REQUIRE(p != nullptr);
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  ::pclose(p);
  INFO(r.out);
  CHECK(r.out.find("\"errors\":0") != std::string::npos);
}

TEST_CASE("cli.animate: optional flow (.flo) and depth (.npy) inputs join the calibration") {
  REQUIRE_SHARED_OR_SKIP("clips/Penguin_amuse/gt.json");
  REQUIRE_SHARED_OR_SKIP("assets/Penguin/Penguin.glb");
  const fs::path src = fs::path(test::shared_dir()) / "clips/Penguin_amuse";
  const fs::path frames = test::scratch("animate", "fd_frames"), flow = test::scratch("animate", "fd_flow");
  fs::create_directories(frames);
  fs::create_directories(flow);
  const int T = 4;
  for (int i = 0; i < T; ++i) {
    char f[32];
    std::snprintf(f, sizeof f, "frame_%04d.png", i);
    fs::copy_file(src / "frames" / f, frames / f, fs::copy_options::overwrite_existing);
  }
  // Flow of a still video (zero) and a depth ramp: enough to switch both terms on.
  for (int t = 0; t + 1 < T; ++t) {
    char f[32];
    std::snprintf(f, sizeof f, "flow_%04d.flo", t);
    io::write_flo((flow / f).string(), zeros({512, 512, 2}));
  }
  std::vector<float> d(size_t(T) * 512 * 512);
  for (size_t i = 0; i < d.size(); ++i) d[i] = float(i % 512) / 512.f;
  const fs::path depth = test::scratch("animate", "fd_depth.npy");
  io::write_npy(depth.string(), from_vector<float>(d, {T, 512, 512}));
  const std::string base = "animate " + q(fs::path(test::shared_dir()) / "assets/Penguin/Penguin.glb") + " --video " +
                           q(frames) + " --ground-truth " + q(src) + " --no-rgb --size 64 --iters 5 --vertex-tracks 50";
  auto r = test::puppeteer(base + " --flow " + q(flow) + " --depth " + q(depth) + " --json -o " +
                           q(test::scratch("animate", "fd.glb")));
  INFO(r.out);
  REQUIRE(r.code == 0);
  const size_t cal = r.out.find("\"calibration\"");
  REQUIRE(cal != std::string::npos);
  const std::string calibration = r.out.substr(cal, r.out.find('}', cal) - cal);
  CHECK(calibration.find("\"flow\"") != std::string::npos);
  CHECK(calibration.find("\"depth\"") != std::string::npos);
  // Flow at another size than the frames, or too few files, is bad input naming the file.
  io::write_flo((flow / "flow_0000.flo").string(), zeros({100, 100, 2}));
  r = test::puppeteer(base + " --flow " + q(flow) + " -o " + q(test::scratch("animate", "fd2.glb")));
  CHECK(r.code == 2);
  CHECK(r.out.find("flow_0000.flo") != std::string::npos);
}
