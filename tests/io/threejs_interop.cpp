// Our rigged and animated GLBs opened in three.js (GLTFLoader, SkinnedMesh, AnimationMixer) in
// headless Chromium, through tests/interop/three_check.mjs (playwright-core). Checked: the skinned
// mesh renders (pixels off the background inside the rest pose's screen rectangle), the animation
// plays (bone matrices and the image change over the clip), and three.js skins every vertex where
// our own FK + LBS puts it at the clip's keyframes.
//
// Needs node, a Chromium (Debian's `chromium`, or PUP_CHROMIUM) and the npm packages three and
// playwright-core in a node_modules (PUP_NODE_MODULES, or node_modules in the build or source
// directory or source/build, as scripts/deps.sh installs them). Without them the test prints
// "skipped: ..." and exits with code 4, which ctest reports as skipped; PUP_REQUIRE_INTEROP=1
// turns that into a failure (for CI, where they are installed).
#include <catch2/catch.hpp>

#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <sstream>

#include "fixtures.h"
#include "io/gltf.h"
#include "io/io_test_util.h"
#include "io/mesh_io.h"
#include "rig/animation.h"
#include "rig/bone_heat.h"
#include "rig/geometric_skeleton.h"

using namespace pup;
namespace fs = std::filesystem;

namespace {

const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";

std::string shell_quoted(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

[[noreturn]] void skip(const std::string& why) {
  if (std::getenv("PUP_REQUIRE_INTEROP")) {
    FAIL("three.js interop required (PUP_REQUIRE_INTEROP) but " << why);
    std::exit(1);  // not reached: FAIL throws
  }
  std::fprintf(stderr, "skipped: %s\n", why.c_str());
  std::fflush(stderr);
  std::exit(4);
}

std::string chromium_path() {
  if (const char* e = std::getenv("PUP_CHROMIUM")) return fs::exists(e) ? e : "";
  for (const char* p : {"/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome"})
    if (fs::exists(p)) return p;
  return "";
}

std::string node_modules() {
  auto ok = [](const fs::path& d) {
    std::error_code ec;
    return fs::exists(d / "three" / "build" / "three.module.js", ec) &&
           fs::exists(d / "playwright-core" / "package.json", ec);
  };
  if (const char* e = std::getenv("PUP_NODE_MODULES")) return ok(e) ? e : "";
  std::error_code ec;
  fs::path exe_dir = fs::read_symlink("/proc/self/exe", ec).parent_path();
  fs::path src(PUP_SOURCE_DIR);
  for (const fs::path& d : {exe_dir, exe_dir.parent_path(), fs::current_path(ec), src, src / "build"})
    if (!d.empty() && ok(d / "node_modules")) return (d / "node_modules").string();
  return "";
}

// What three_check.mjs printed about one file.
struct FileReport {
  std::string line;                                // its R line (flat JSON)
  std::map<int, std::vector<float>> positions;     // frame -> x y z per vertex (world)
  double num(const std::string& key) const {
    size_t p = line.find("\"" + key + "\":");
    return p == std::string::npos ? std::nan("") : std::strtod(line.c_str() + p + key.size() + 3, nullptr);
  }
  bool has(const std::string& key) const { return line.find("\"" + key + "\":") != std::string::npos; }
};

struct Run {
  int status = -1;
  std::string output;
  std::string summary;            // the output without the P lines, for failure messages
  std::vector<FileReport> files;  // in argument order
};

// A file and the three_check.mjs options for it (--times, --frames, --positions, --clip).
struct Job {
  std::string file;
  std::string options;
};

// One browser for all files: launching Chromium costs seconds, a file well under one.
Run three_check(const std::vector<Job>& jobs) {
  if (std::system("command -v node >/dev/null 2>&1") != 0) skip("node is not on PATH");
  std::string chromium = chromium_path();
  if (chromium.empty()) skip("no Chromium (apt-get install chromium, or set PUP_CHROMIUM)");
  std::string modules = node_modules();
  if (modules.empty())
    skip("npm packages three and playwright-core not found (scripts/deps.sh, or `npm install --prefix "
         "<build dir> three playwright-core`, or set PUP_NODE_MODULES)");
  std::string cmd = "node " + shell_quoted(std::string(PUP_SOURCE_DIR) + "/tests/interop/three_check.mjs") +
                    " --modules " + shell_quoted(modules) + " --chromium " + shell_quoted(chromium);
  std::vector<std::string> files;
  for (const Job& j : jobs) {
    // Reset the sticky options so each job states all of its own.
    cmd += " --times auto --frames 5 --no-positions --clip 0 ";
    cmd += j.options;
    cmd += ' ';
    cmd += shell_quoted(j.file);
    files.push_back(j.file);
  }
  cmd += " 2>&1";
  Run r;
  FILE* p = ::popen(cmd.c_str(), "r");
  REQUIRE(p != nullptr);
  std::array<char, 65536> buf;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) r.output.append(buf.data(), n);
  int st = ::pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  if (r.status == 4) skip("three_check.mjs: " + r.output);
  r.files.resize(files.size());
  std::istringstream lines(r.output);
  std::string line;
  while (std::getline(lines, line)) {
    if (line.rfind("P ", 0) != 0) r.summary += line + "\n";
    if (line.rfind("R {\"file\":", 0) == 0) {
      for (size_t i = 0; i < files.size(); i++)
        if (line.rfind("R {\"file\":\"" + files[i] + "\"", 0) == 0) r.files[i].line = line;
    } else if (line.rfind("P ", 0) == 0) {
      std::istringstream s(line.substr(2));
      size_t file;
      int frame;
      float t;
      s >> file >> frame >> t;
      std::vector<float> xyz;
      for (float x; s >> x;) xyz.push_back(x);
      if (file < files.size()) r.files[file].positions[frame] = std::move(xyz);
    }
  }
  return r;
}

// The verdicts, apart from the numbers so the failure cases exercise the same rules. On a 256^2
// canvas the crow covers ~2500-3300 pixels, 9-15% of its rest rectangle.
bool renders(const FileReport& f) {
  return f.num("loaded") == 1 && f.num("skinned") >= 1 && f.num("nonbg_min") >= 300 && f.num("coverage_min") >= 0.03;
}
bool animates(const FileReport& f) {
  return f.num("clips") >= 1 && f.num("bone_delta") > 1e-3 && f.num("pixel_delta") >= 100;
}

// The largest distance between three.js's skinned vertices at `frame` and ours, over the bounding
// box diagonal of ours.
double skin_mismatch(const std::vector<float>& three, const std::vector<rig::Vec3>& ours) {
  if (three.size() != 3 * ours.size()) return 1e9;
  std::array<float, 3> lo{1e30f, 1e30f, 1e30f}, hi{-1e30f, -1e30f, -1e30f};
  double worst = 0;
  for (size_t v = 0; v < ours.size(); v++) {
    double d2 = 0;
    for (int k = 0; k < 3; k++) {
      lo[k] = std::min(lo[k], ours[v][k]);
      hi[k] = std::max(hi[k], ours[v][k]);
      double d = double(three[3 * v + k]) - ours[v][k];
      d2 += d * d;
    }
    worst = std::max(worst, std::sqrt(d2));
  }
  double diag = std::hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
  return worst / std::max(diag, 1e-12);
}

// Every non-root joint swinging about its own axis, 2 s sampled at 4 Hz.
rig::AnimationClip swing_clip(const rig::Skeleton& s, float amplitude, const std::vector<int32_t>& only = {}) {
  std::vector<float> times;
  for (int k = 0; k <= 8; k++) times.push_back(0.25f * float(k));
  rig::AnimationClip c = rig::rest_clip(s, times, "swing");
  for (int32_t t = 0; t < c.num_frames(); t++)
    for (int32_t j = 0; j < s.num_joints(); j++) {
      if (s.parents[size_t(j)] < 0) continue;
      if (!only.empty() && std::find(only.begin(), only.end(), j) == only.end()) continue;
      float a = amplitude * std::sin(3.14159265f * times[size_t(t)] + 0.7f * float(j));
      float ax = 0.6f, ay = 0.8f * ((j % 2) ? 1.0f : -1.0f), az = 0.0f;
      float sn = std::sin(a / 2);
      c.rotation(t, j) = {ax * sn, ay * sn, az * sn, std::cos(a / 2)};
    }
  return c;
}

std::string frame_times(const rig::AnimationClip& c, const std::vector<int32_t>& frames) {
  std::string s;
  for (int32_t f : frames) {
    char b[32];
    std::snprintf(b, sizeof b, "%s%.9g", s.empty() ? "" : ",", double(c.times[size_t(f)]));
    s += b;
  }
  return s;
}

void check_skinning(const FileReport& f, const rig::Mesh& mesh, const rig::Skeleton& s, const rig::SkinWeights& w,
                    const rig::AnimationClip& clip, const std::vector<int32_t>& frames) {
  rig::SkinWeights top4 = rig::keep_top_k(w, 4);  // what write_glb stores
  for (size_t k = 0; k < frames.size(); k++) {
    INFO("frame " << frames[k] << " t " << clip.times[size_t(frames[k])]);
    REQUIRE(f.positions.count(int(k)) == 1);
    std::vector<rig::Vec3> ours = rig::skin_vertices(mesh.positions, top4, rig::skinning_matrices(s, clip, frames[k]));
    CHECK(skin_mismatch(f.positions.at(int(k)), ours) < 1e-5);
  }
}

}  // namespace

TEST_CASE("io.threejs: rigged and animated GLBs render skinned and play in three.js") {
  std::string dir = test::scratch_dir("threejs");

  // What `puppeteer rig` writes without weights: geometric skeleton + bone heat, no animation.
  rig::Mesh mesh = io::read_mesh(kCrow);
  rig::Skeleton geo = rig::geometric_skeleton(mesh);
  rig::SkinWeights geo_w = rig::bone_heat(mesh, geo);
  io::write_glb(dir + "/rigged.glb", mesh, geo, geo_w);
  // The same rig animated with a clip of ours.
  rig::AnimationClip swing = swing_clip(geo, 0.6f);
  io::GlbWriteOptions swing_opts;
  swing_opts.animations = {swing};
  io::write_glb(dir + "/rigged_swing.glb", mesh, geo, geo_w, swing_opts);
  // The sample's own rig and authored clip, re-written by us.
  io::GltfModel crow = io::read_gltf(kCrow);
  REQUIRE(!crow.animations.empty());
  const rig::AnimationClip& flight = crow.animations[0];
  io::GlbWriteOptions flight_opts;
  flight_opts.animations = {flight};
  io::write_glb(dir + "/crow_flight.glb", crow.mesh, crow.skeleton, crow.weights, flight_opts);

  // Keyframes, so three.js's interpolation and ours agree exactly.
  std::vector<int32_t> frames = {0, 2, 5};
  std::vector<int32_t> flight_frames = {0, flight.num_frames() / 3, (2 * flight.num_frames()) / 3};
  REQUIRE(flight_frames[1] > 0);
  REQUIRE(frame_times(swing, frames) == "0,0.5,1.25");

  std::vector<Job> jobs = {{dir + "/rigged.glb", "--frames 1"},
                           {dir + "/rigged_swing.glb", "--positions --times " + frame_times(swing, frames)},
                           {dir + "/crow_flight.glb", "--positions --times " + frame_times(flight, flight_frames)}};
  // Shared assets with what the sample lacks, re-written by us with their first clip: a JPEG
  // texture and a bind pose off the origin (CesiumMan), many primitives and materials, rigid parts
  // (RobotExpressive).
  std::vector<std::string> extra;
  if (test::have_shared("assets")) {
    for (const char* a : {"CesiumMan/CesiumMan.glb", "RobotExpressive/RobotExpressive.glb"}) {
      io::GltfModel g = io::read_gltf(test::shared_dir() + "/assets/" + a);
      io::GlbWriteOptions go;
      if (!g.animations.empty()) go.animations = {g.animations[0]};
      std::string out = dir + "/" + fs::path(a).stem().string() + ".glb";
      io::write_glb(out, g.mesh, g.skeleton, g.weights, go);
      jobs.push_back({out, "--frames 4"});
      extra.push_back(out);
    }
  }
  Run run = three_check(jobs);
  INFO(run.summary);
  REQUIRE(run.status == 0);

  const FileReport& r = run.files[0];
  CHECK(renders(r));
  CHECK(r.num("bones") == geo.num_joints());
  CHECK(r.num("vertices") == double(mesh.num_vertices()));
  CHECK(r.num("clips") == 0);

  const FileReport& a = run.files[1];
  CHECK(renders(a));
  CHECK(animates(a));
  CHECK(a.num("bones") == geo.num_joints());
  CHECK(a.num("clip_duration") == Approx(2.0).epsilon(1e-6));
  check_skinning(a, mesh, geo, geo_w, swing, frames);

  const FileReport& c = run.files[2];
  CHECK(renders(c));
  CHECK(animates(c));
  CHECK(c.num("bones") == crow.skeleton.num_joints());
  check_skinning(c, crow.mesh, crow.skeleton, crow.weights, flight, flight_frames);

  for (size_t i = 3; i < run.files.size(); i++) {
    INFO(extra[i - 3]);
    CHECK(renders(run.files[i]));
    CHECK(animates(run.files[i]));
  }

  // three.js's console: anything it warns about in our files shows up here.
  for (const FileReport& f : run.files) {
    const std::string& line = f.line;
    size_t m = line.find("\"messages\":[");
    REQUIRE(m != std::string::npos);
    CHECK(line.compare(m, 13, "\"messages\":[]") == 0);
  }
}

TEST_CASE("io.threejs: the check fails for corrupt files, collapsed meshes and weights the clip does not move") {
  std::string dir = test::scratch_dir("threejs_bad");
  io::GltfModel crow = io::read_gltf(kCrow);
  rig::Skeleton& s = crow.skeleton;
  REQUIRE(s.num_joints() >= 3);

  // Truncated: the loader must reject it.
  std::vector<uint8_t> bytes = io::encode_glb(crow.mesh, s, crow.weights);
  test::write_file(dir + "/truncated.glb", std::string(reinterpret_cast<const char*>(bytes.data()), bytes.size() / 2));

  // All weight on the root while the clip swings a leaf: the bones move, the picture does not.
  int32_t leaf = -1;
  std::vector<std::vector<int32_t>> kids = s.children();
  for (int32_t j = 0; j < s.num_joints(); j++)
    if (s.parents[size_t(j)] >= 0 && kids[size_t(j)].empty()) leaf = j;
  REQUIRE(leaf >= 0);
  rig::SkinWeights pinned = crow.weights;
  std::fill(pinned.w.begin(), pinned.w.end(), 0.0f);
  for (int64_t v = 0; v < pinned.num_vertices; v++) pinned.at(v, s.root()) = 1.0f;
  io::GlbWriteOptions o;
  o.animations = {swing_clip(s, 1.0f, {leaf})};
  io::write_glb(dir + "/pinned.glb", crow.mesh, s, pinned, o);

  // The same clip on the real weights: the control that shows the leaf's swing is visible.
  io::write_glb(dir + "/control.glb", crow.mesh, s, crow.weights, o);

  // The root scaled to nearly nothing: loads and animates, but nothing to see.
  rig::AnimationClip tiny = swing_clip(s, 0.6f);
  for (int32_t t = 0; t < tiny.num_frames(); t++) tiny.scale(t, s.root()) = {1e-4f, 1e-4f, 1e-4f};
  io::GlbWriteOptions to;
  to.animations = {tiny};
  io::write_glb(dir + "/collapsed.glb", crow.mesh, s, crow.weights, to);

  const std::string times = "--times 0,0.5,1.25";
  Run run = three_check({{dir + "/truncated.glb", times}, {dir + "/pinned.glb", times}, {dir + "/control.glb", times + " --positions"},
                         {dir + "/collapsed.glb", times}});
  INFO(run.summary);
  REQUIRE(run.status == 0);

  const FileReport& trunc = run.files[0];
  CHECK(trunc.num("loaded") == 0);
  CHECK(trunc.has("error"));
  CHECK_FALSE(renders(trunc));

  const FileReport& pin = run.files[1];
  CHECK(renders(pin));
  CHECK(pin.num("bone_delta") > 0.1);  // the leaf's bone matrix does move
  CHECK(pin.num("pixel_delta") == 0);
  CHECK_FALSE(animates(pin));

  const FileReport& ctl = run.files[2];
  CHECK(renders(ctl));
  CHECK(animates(ctl));
  // The vertex comparison notices skinning that differs from ours: three.js skinned the real
  // weights, "ours" here uses the pinned ones.
  REQUIRE(ctl.positions.count(1) == 1);
  std::vector<rig::Vec3> wrong = rig::skin_vertices(crow.mesh.positions, pinned, rig::skinning_matrices(s, o.animations[0], 2));
  CHECK(skin_mismatch(ctl.positions.at(1), wrong) > 0.01);

  const FileReport& col = run.files[3];
  CHECK(col.num("loaded") == 1);
  CHECK_FALSE(renders(col));
}
