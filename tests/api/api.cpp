// The C++ embedding API: results equal the underlying calls, errors and cancellation come back as
// Status values, thread settings are per call, and written files read back.
#include <omp.h>
#include <unistd.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cstdlib>
#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "io/gltf.h"
#include "io/neural_models.h"
#include "puppeteer/puppeteer.h"
#include "rig/bone_heat.h"
#include "rig/geometric_skeleton.h"
#include "rig/neural_rig.h"

namespace fs = std::filesystem;

namespace {

std::string crow_path() { return std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb"; }

fs::path scratch() {
  fs::path d = fs::temp_directory_path() / ("pup_api_" + std::to_string(getpid()));
  fs::create_directories(d);
  return d;
}

const puppeteer::Mesh& crow() {
  static const puppeteer::Mesh m = [] {
    auto r = puppeteer::load_mesh(crow_path());
    if (!r.ok()) throw std::runtime_error(r.status().message());
    return std::move(r).value();
  }();
  return m;
}

}  // namespace

TEST_CASE("cli.api: load_mesh reads the sample and reports a missing file as a Status") {
  const puppeteer::Mesh& m = crow();
  CHECK(m.num_vertices() == 527);
  CHECK(m.num_triangles() == 542);

  auto missing = puppeteer::load_mesh("/nonexistent/dir/mesh.obj");
  REQUIRE_FALSE(missing.ok());
  CHECK(missing.status().code() == puppeteer::StatusCode::InvalidInput);
  CHECK(missing.status().message().find("/nonexistent/dir/mesh.obj") != std::string::npos);
  CHECK(std::string(puppeteer::version()) == "0.1.0");
}

TEST_CASE("cli.api: rig_geometric equals geometric_skeleton then bone_heat") {
  puppeteer::RigOptions o;
  o.threads = 2;
  auto r = puppeteer::rig_geometric(crow(), o);
  REQUIRE(r.ok());

  pup::rig::Skeleton s = pup::rig::geometric_skeleton(crow(), {});
  pup::rig::SkinWeights w = pup::rig::bone_heat(crow(), s, {});
  CHECK(r->skeleton.names == s.names);
  CHECK(r->skeleton.parents == s.parents);
  CHECK(r->skeleton.joints == s.joints);
  CHECK(r->weights.num_vertices == 527);
  CHECK(r->weights.num_joints == s.num_joints());
  CHECK(r->weights.w == w.w);
  for (int64_t v = 0; v < r->weights.num_vertices; ++v) {
    double sum = 0;
    int nonzero = 0;
    for (int32_t j = 0; j < r->weights.num_joints; ++j) {
      sum += r->weights.at(v, j);
      nonzero += r->weights.at(v, j) > 0;
    }
    REQUIRE(sum == Approx(1.0).margin(1e-5));
    REQUIRE(nonzero <= 4);
  }
}

TEST_CASE("cli.api: options reach the rigger") {
  puppeteer::RigOptions low, high, one;
  low.detail = puppeteer::Detail::Low;
  high.detail = puppeteer::Detail::High;
  one.max_influences = 1;
  auto a = puppeteer::rig_geometric(crow(), low);
  auto b = puppeteer::rig_geometric(crow(), high);
  auto c = puppeteer::rig_geometric(crow(), one);
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  REQUIRE(c.ok());
  CHECK(a->skeleton.num_joints() < b->skeleton.num_joints());
  for (int64_t v = 0; v < c->weights.num_vertices; ++v) {
    int nonzero = 0;
    for (int32_t j = 0; j < c->weights.num_joints; ++j) nonzero += c->weights.at(v, j) > 0;
    REQUIRE(nonzero == 1);
  }
}

TEST_CASE("cli.api: the thread count applies to one call and is restored") {
  omp_set_num_threads(3);
  int inside = -1;
  puppeteer::RigOptions o;
  o.threads = 1;
  o.progress = [&](const std::string&, float) {
    inside = omp_get_max_threads();
    return true;
  };
  auto one = puppeteer::rig_geometric(crow(), o);
  CHECK(inside == 1);
  CHECK(omp_get_max_threads() == 3);
  o.threads = 2;
  auto two = puppeteer::rig_geometric(crow(), o);
  CHECK(inside == 2);
  CHECK(omp_get_max_threads() == 3);
  REQUIRE(one.ok());
  REQUIRE(two.ok());
  CHECK(one->skeleton.joints == two->skeleton.joints);
  CHECK(one->weights.w == two->weights.w);

  // Restored on the error path too.
  o.progress = [](const std::string&, float) { return false; };
  CHECK(puppeteer::rig_geometric(crow(), o).status().code() == puppeteer::StatusCode::Cancelled);
  CHECK(omp_get_max_threads() == 3);
}

TEST_CASE("cli.api: the progress callback reports every stage and cancels from any of them") {
  std::vector<std::string> stages;
  puppeteer::RigOptions o;
  o.progress = [&](const std::string& stage, float f) {
    if (stages.empty() || stages.back() != stage) stages.push_back(stage);
    return true;
  };
  REQUIRE(puppeteer::rig_geometric(crow(), o).ok());
  CHECK(stages == std::vector<std::string>{"skeleton", "skinning"});

  for (const char* stop : {"skeleton", "skinning"}) {
    int after = 0;
    o.progress = [&](const std::string& stage, float) {
      if (stage == stop) return false;
      ++after;
      return true;
    };
    auto r = puppeteer::rig_geometric(crow(), o);
    CHECK(r.status().code() == puppeteer::StatusCode::Cancelled);
    CHECK(r.status().message().find("cancelled") != std::string::npos);
    CHECK(!r.ok());
  }

  // A callback that throws does not take the caller down through the library.
  o.progress = [](const std::string&, float) -> bool { throw std::runtime_error("user callback broke"); };
  auto r = puppeteer::rig_geometric(crow(), o);
  CHECK(r.status().code() == puppeteer::StatusCode::Internal);
  CHECK(r.status().message().find("user callback broke") != std::string::npos);
}

TEST_CASE("cli.api: the log callback receives the rigger's messages") {
  std::vector<std::string> info;
  puppeteer::RigOptions o;
  o.log = [&](puppeteer::LogLevel level, const std::string& m) {
    if (level == puppeteer::LogLevel::Info) info.push_back(m);
  };
  auto r = puppeteer::rig_geometric(crow(), o);
  REQUIRE(r.ok());
  REQUIRE(info.size() == 1);
  CHECK(info[0] == "skeleton: " + std::to_string(r->skeleton.num_joints()) + " joints");
}

TEST_CASE("cli.api: bad inputs come back as InvalidInput with a message") {
  puppeteer::Mesh empty;
  auto r = puppeteer::rig_geometric(empty);
  CHECK(r.status().code() == puppeteer::StatusCode::InvalidInput);
  CHECK_FALSE(r.status().message().empty());

  puppeteer::Mesh broken = crow();
  broken.triangles[0][1] = 100000;
  CHECK(puppeteer::rig_geometric(broken).status().code() == puppeteer::StatusCode::InvalidInput);

  puppeteer::Skeleton s;
  s.names = {"a", "b"};
  s.joints = {{0, 0, 0}, {0, 1, 0}};
  s.parents = {1, 0};  // a cycle, no root
  auto w = puppeteer::skin_geometric(crow(), s);
  CHECK(w.status().code() == puppeteer::StatusCode::InvalidInput);
  CHECK(w.status().message().find("puppeteer::skin_geometric") != std::string::npos);

  s.parents = {-1, 0};
  auto ok = puppeteer::skin_geometric(crow(), s);
  REQUIRE(ok.ok());
  CHECK(ok->num_joints == 2);
  CHECK(ok->num_vertices == 527);
}

TEST_CASE("cli.api: write_rigged_glb writes a GLB that reads back as the rig") {
  fs::path dir = scratch();
  auto r = puppeteer::rig_geometric(crow());
  REQUIRE(r.ok());
  std::string out = (dir / "crow.glb").string();
  REQUIRE(puppeteer::write_rigged_glb(out, crow(), r.value()).ok());
  pup::io::GltfModel back = pup::io::read_gltf(out);
  CHECK(back.skeleton.num_joints() == r->skeleton.num_joints());
  // The reader orders joints its own way: match them by name.
  std::vector<int32_t> ours(size_t(back.skeleton.num_joints()), -1);
  for (int32_t j = 0; j < back.skeleton.num_joints(); ++j)
    for (int32_t k = 0; k < r->skeleton.num_joints(); ++k)
      if (r->skeleton.names[size_t(k)] == back.skeleton.names[size_t(j)]) ours[size_t(j)] = k;
  REQUIRE(std::find(ours.begin(), ours.end(), -1) == ours.end());
  REQUIRE(back.weights.num_vertices == 527);
  double max_diff = 0, max_joint = 0;
  for (int32_t j = 0; j < back.skeleton.num_joints(); ++j) {
    for (int c = 0; c < 3; ++c)
      max_joint = std::max(max_joint, double(std::abs(back.skeleton.joints[size_t(j)][size_t(c)] -
                                                      r->skeleton.joints[size_t(ours[size_t(j)])][size_t(c)])));
    for (int64_t v = 0; v < 527; ++v)
      max_diff = std::max(max_diff, double(std::abs(back.weights.at(v, j) - r->weights.at(v, ours[size_t(j)]))));
  }
  CHECK(max_joint < 1e-4);
  CHECK(max_diff < 1e-3);

  std::string txt = (dir / "crow_rig.txt").string();
  REQUIRE(puppeteer::write_rig_txt(txt, crow(), r.value()).ok());
  CHECK(fs::file_size(txt) > 100);

  // Never over its input; weights of the wrong shape are refused before anything is written.
  CHECK(puppeteer::write_rigged_glb(crow_path(), crow(), r.value()).code() == puppeteer::StatusCode::InvalidInput);
  puppeteer::Rig bad = r.value();
  bad.weights.num_vertices = 3;
  std::string never = (dir / "never.glb").string();
  auto s = puppeteer::write_rigged_glb(never, crow(), bad);
  CHECK(s.code() == puppeteer::StatusCode::InvalidInput);
  CHECK(s.message().find("weights") != std::string::npos);
  CHECK_FALSE(fs::exists(never));
  fs::remove_all(dir);
}

TEST_CASE("cli.api: rig_neural runs both checkpoints, equals the library path and cancels") {
  const std::string shared = std::getenv("PUP_SHARED") ? std::getenv("PUP_SHARED") : PUP_SHARED_DIR;
  const std::string skel = shared + "/fixtures/skeleton_tiny/weights.safetensors",
                    skin = shared + "/fixtures/skinning_tiny/weights.safetensors";
  if (!fs::exists(skel) || !fs::exists(skin)) {
    WARN("skipped: the tiny checkpoints are not in " << shared << "/fixtures");
    return;
  }
  puppeteer::NeuralRigOptions o;
  o.skeleton_weights = skel;
  o.skin_weights = skin;
  o.points = 512;
  o.resolution = 48;
  o.threads = 1;
  std::vector<std::string> stages;
  o.progress = [&](const std::string& stage, float) {
    if (stages.empty() || stages.back() != stage) stages.push_back(stage);
    return true;
  };
  auto r = puppeteer::rig_neural(crow(), o);
  INFO(r.status().message());
  REQUIRE(r.ok());
  CHECK(stages == std::vector<std::string>{"skeleton", "skinning"});

  pup::rig::SkeletonOptions so;
  so.num_points = 512;
  so.resolution = 48;
  pup::rig::Skeleton s = pup::rig::generate_skeleton(crow(), *pup::io::load_skeleton_model(skel, "test").model, so);
  pup::rig::SkinOptions ko;
  ko.num_points = 512;
  ko.resolution = 48;
  pup::rig::SkinWeights w = pup::rig::predict_skin(crow(), s, *pup::io::load_skin_model(skin, "test").model, ko);
  CHECK(r->skeleton.joints == s.joints);
  CHECK(r->skeleton.parents == s.parents);
  CHECK(r->weights.w == w.w);

  o.progress = [](const std::string& stage, float) { return stage != "skinning"; };
  auto c = puppeteer::rig_neural(crow(), o);
  CHECK(c.status().code() == puppeteer::StatusCode::Cancelled);
  o.progress = nullptr;
  o.precision = "fp4";
  CHECK(puppeteer::rig_neural(crow(), o).status().code() == puppeteer::StatusCode::InvalidInput);
  o.precision = "bf16";
  o.skin_weights = skel;  // a skeleton checkpoint where the skinning one belongs
  auto bad = puppeteer::rig_neural(crow(), o);
  CHECK(bad.status().code() == puppeteer::StatusCode::InvalidInput);
  CHECK(bad.status().message().find("skeleton_tiny") != std::string::npos);
}
