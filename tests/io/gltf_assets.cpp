// Every artist-rigged asset in ../shared/assets read and checked against its manifest entry, and
// the bundled sample (samples/0AD_crow) checked without ../shared.
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>

#include "fixtures.h"
#include "io/gltf.h"
#include "io/io_test_util.h"

using namespace pup;

namespace {

// The few manifest fields these tests use, found by key inside one entry's text (the manifest
// is JSON, but io is the only place that links a JSON parser).
struct Entry {
  std::string path;
  int64_t vertices = -1, triangles = -1, joints = -1;
  double rest_vs_bind = -1;
  std::vector<double> mid_clip_ratio;  // pose_check.anims, in animation order
};

double number_after(const std::string& block, const std::string& key, size_t from = 0) {
  size_t p = block.find("\"" + key + "\": ", from);
  if (p == std::string::npos) return -1;
  return std::strtod(block.c_str() + p + key.size() + 4, nullptr);
}

std::vector<Entry> manifest(const std::string& file) {
  std::string text = test::read_file(file);
  std::vector<Entry> out;
  size_t p = text.find("\"file\": ");
  while (p != std::string::npos) {
    size_t next = text.find("\"file\": ", p + 1);
    std::string block = text.substr(p, next == std::string::npos ? std::string::npos : next - p);
    Entry e;
    size_t q = block.find("\"path\": \"");
    if (q != std::string::npos) {
      q += 9;
      e.path = block.substr(q, block.find('"', q) - q);
    }
    e.vertices = int64_t(number_after(block, "vertices"));
    e.triangles = int64_t(number_after(block, "triangles"));
    e.joints = int64_t(number_after(block, "joints_total"));
    size_t pc = block.find("\"pose_check\"");
    if (pc != std::string::npos) {
      e.rest_vs_bind = number_after(block, "rest_vs_bind", pc);
      size_t a = block.find("\"anims\": {", pc), end = block.find('}', a);
      for (size_t c = block.find("\": ", a + 10); c < end; c = block.find("\": ", c + 1))
        e.mid_clip_ratio.push_back(std::strtod(block.c_str() + c + 3, nullptr));
    }
    out.push_back(e);
    p = next;
  }
  return out;
}

double diagonal(const std::vector<rig::Vec3>& p) {
  rig::Bounds b = rig::bounds(p);
  double d = 0;
  for (int a = 0; a < 3; ++a) d += double(b.max[size_t(a)] - b.min[size_t(a)]) * (b.max[size_t(a)] - b.min[size_t(a)]);
  return std::sqrt(d);
}

// What every rigged asset must satisfy whatever its source.
void check_rig(const io::GltfModel& g) {
  const rig::Skeleton& s = g.skeleton;
  REQUIRE_NOTHROW(rig::validate(s, g.mesh.source));  // one root, parents before children
  for (int32_t j = 0; j < s.num_joints(); ++j) CHECK(s.parents[size_t(j)] < j);
  REQUIRE(g.weights.num_vertices == g.mesh.num_vertices());
  int bad_rows = 0;
  std::vector<double> joint_weight(size_t(s.num_joints()), 0.0);
  for (int64_t v = 0; v < g.weights.num_vertices; ++v) {
    double t = 0;
    for (int32_t j = 0; j < s.num_joints(); ++j) {
      t += g.weights.at(v, j);
      joint_weight[size_t(j)] += g.weights.at(v, j);
    }
    if (std::fabs(t - 1) > 1e-5) ++bad_rows;
  }
  CHECK(bad_rows == 0);
  // Ground-truth joints (from the inverse bind matrices) inside the mesh: every joint that
  // deforms anything within 5% of the bounding box, helper joints (IK targets, masters) nearby.
  rig::Bounds b = rig::bounds(g.mesh.positions);
  float ext = b.max_extent();
  for (int32_t j = 0; j < s.num_joints(); ++j) {
    float out = 0;
    for (int a = 0; a < 3; ++a)
      out = std::max({out, b.min[size_t(a)] - s.joints[size_t(j)][size_t(a)], s.joints[size_t(j)][size_t(a)] - b.max[size_t(a)]});
    INFO(g.mesh.source << " joint " << s.names[size_t(j)] << " outside by " << out / ext << " of the extent");
    CHECK(out <= (joint_weight[size_t(j)] > 0 ? 0.05f : 1.0f) * ext);
  }
}

}  // namespace

TEST_CASE("io.gltf_assets: every shared asset reads with the manifest's vertex, triangle and joint counts") {
  REQUIRE_SHARED_OR_SKIP("assets/manifest.json");
  std::vector<Entry> entries = manifest(test::shared_dir() + "/assets/manifest.json");
  REQUIRE(entries.size() >= 16);
  for (const Entry& e : entries) {
    INFO(e.path);
    io::GltfModel g = io::read_gltf(test::shared_dir() + "/" + e.path);
    CHECK(g.mesh.num_vertices() == e.vertices);
    CHECK(g.mesh.num_triangles() == e.triangles);
    CHECK(g.skeleton.num_joints() == e.joints);
    check_rig(g);
    for (const rig::AnimationClip& c : g.animations) REQUIRE_NOTHROW(rig::validate(c, g.skeleton, e.path));
  }
}

TEST_CASE("io.gltf_assets: sampled animations match the manifest's mid-clip bounding-box ratios") {
  REQUIRE_SHARED_OR_SKIP("assets/manifest.json");
  // An independent measurement of the same clips: diagonal of the posed mesh at mid-clip over
  // the rest diagonal. Assets whose rest pose differs from the bind pose are measured against
  // another reference there, so only rest == bind assets are compared.
  int compared = 0;
  io::GltfReadOptions o;
  o.animation_fps = 240;  // a frame within 2 ms of every mid-clip time
  for (const Entry& e : manifest(test::shared_dir() + "/assets/manifest.json")) {
    if (e.rest_vs_bind != 0.0 || e.mid_clip_ratio.empty()) continue;
    io::GltfModel g = io::read_gltf(test::shared_dir() + "/" + e.path, o);
    double d0 = diagonal(g.mesh.positions);
    for (size_t a = 0; a < std::min(g.animations.size(), e.mid_clip_ratio.size()); ++a) {
      const rig::AnimationClip& c = g.animations[a];
      float mid = (c.times.front() + c.times.back()) / 2;
      int32_t best = 0;
      for (int32_t t = 0; t < c.num_frames(); ++t)
        if (std::fabs(c.times[size_t(t)] - mid) < std::fabs(c.times[size_t(best)] - mid)) best = t;
      auto posed = rig::skin_vertices(g.mesh.positions, g.weights, rig::skinning_matrices(g.skeleton, c, best));
      INFO(e.path << " clip " << c.name);
      CHECK(diagonal(posed) / d0 == Approx(e.mid_clip_ratio[a]).margin(0.006));
      ++compared;
    }
  }
  CHECK(compared >= 30);
}

TEST_CASE("io.gltf_assets: the bundled sample reads without ../shared") {
  std::string path = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";
  REQUIRE(std::filesystem::exists(path));
  REQUIRE(std::filesystem::exists(std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/LICENSE.txt"));
  CHECK(std::filesystem::file_size(path) < 1000000);
  io::GltfModel g = io::read_gltf(path);
  CHECK(g.mesh.num_vertices() == 527);
  CHECK(g.mesh.num_triangles() == 542);
  REQUIRE(g.skeleton.num_joints() == 9);
  CHECK(g.skeleton.names[0] == "Body");
  check_rig(g);
  REQUIRE(g.animations.size() == 2);
  CHECK(g.animations[0].name == "Idle (crow_flight)");
  CHECK(g.animations[0].num_frames() == 99);
  CHECK(g.animations[0].duration() == Approx(3.267).margin(1e-3));
}
