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

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>

#include <fstream>
#include <cstring>
#include <sstream>

#include "anim/result_clip.h"
#include "api/boundary.h"
#include "api/budget.h"
#include "core/allocator.h"
#include "fixtures.h"
#include "io/animate_job.h"
#include "io/camera_json.h"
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

  // A budget of exactly the estimate passes the up-front check and the running limit, and
  // changes nothing.
  o.memory_budget = puppeteer::detail::estimate_rig_neural(crow(), o);
  auto budgeted = puppeteer::rig_neural(crow(), o);
  INFO(budgeted.status().message());
  REQUIRE(budgeted.ok());
  CHECK(budgeted->weights.w == r->weights.w);
  o.memory_budget = 0;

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

namespace {

const std::string kClip = "clips/Penguin_amuse";

std::string clip_dir() { return pup::test::shared_dir() + "/" + kClip; }

struct Rigged {
  puppeteer::Mesh mesh;
  puppeteer::Rig rig;
};

const Rigged& penguin() {
  static const Rigged r = [] {
    pup::io::GltfModel g = pup::io::read_gltf(pup::test::shared_dir() + "/assets/Penguin/Penguin.glb");
    return Rigged{g.mesh, puppeteer::Rig{g.skeleton, g.weights, {}}};
  }();
  return r;
}

puppeteer::Video clip_video(int frames) {
  puppeteer::VideoLoadOptions vo;
  vo.camera_file = clip_dir() + "/camera.json";
  vo.max_frames = frames;
  auto v = puppeteer::load_video(clip_dir() + "/frames", vo);
  if (!v.ok()) throw std::runtime_error(v.status().message());
  return std::move(v).value();
}

puppeteer::AnimateOptions small_animate() {
  puppeteer::AnimateOptions o;
  o.size = 48;
  o.iterations = 8;
  o.threads = 1;
  o.vertex_tracks = 60;
  return o;
}

}  // namespace

TEST_CASE("cli.api: animate equals the library path of puppeteer animate and writes the GLB") {
  REQUIRE_SHARED_OR_SKIP(kClip);
  REQUIRE_SHARED_OR_SKIP("assets/Penguin/Penguin.glb");
  const Rigged& p = penguin();
  puppeteer::Video video = clip_video(3);
  REQUIRE(video.frames.size() == 3);
  puppeteer::AnimateOptions o = small_animate();
  std::vector<std::string> stages;
  float last = -1;
  o.progress = [&](const std::string& stage, float f) {
    if (stages.empty() || stages.back() != stage) stages.push_back(stage);
    last = f;
    return true;
  };
  auto a = puppeteer::animate(p.mesh, p.rig, video, o);
  INFO(a.status().message());
  REQUIRE(a.ok());
  CHECK(stages == std::vector<std::string>{"tracking", "optimising"});
  CHECK(last == 1.0f);

  // What cli/animate.cpp does with --camera, --frames 3, --size 48, --iters 8, --vertex-tracks 60.
  pup::io::FrameOptions fo;
  fo.size = 48;
  pup::io::VideoFrames vf = pup::io::read_frames(clip_dir() + "/frames", fo);
  pup::io::keep_frames(vf, 3);
  pup::io::AnimationRig r = pup::io::animation_rig(p.mesh, p.rig.skeleton, p.rig.weights);
  pup::anim::CameraDesc d = pup::io::read_camera_json(clip_dir() + "/camera.json");
  pup::anim::Camera cam = pup::anim::make_camera(d);
  cam.width = cam.height = 48;
  pup::io::AnimateTargetOptions to;
  to.size = 48;
  to.vertex_tracks = 60;
  pup::io::AnimateTargets at = pup::io::animate_targets(r, vf, cam, to, [&](int64_t s) {
    pup::io::FrameOptions tf = fo;
    tf.size = int(s);
    return pup::io::read_frames(clip_dir() + "/frames", tf).rgb;
  });
  pup::anim::OptimizeOptions oo;
  oo.iters = 8;
  if (d.light_position) oo.shading.light_location = *d.light_position;
  const int saved_threads = omp_get_max_threads();
  omp_set_num_threads(1);
  pup::anim::AnimationResult res = pup::anim::optimize_animation(r.rm, at.targets, oo);
  omp_set_num_threads(saved_threads);
  pup::rig::AnimationClip clip = pup::anim::result_to_clip(res, r.rm.kin, r.norm, 10.0, r.order, "animate");

  REQUIRE(a->num_frames() == 3);
  CHECK(a->num_joints == p.rig.skeleton.num_joints());
  CHECK(a->fps == 10.0);
  CHECK(a->times == clip.times);
  REQUIRE(a->rotations.size() == clip.rotations.size());
  CHECK(std::equal(a->rotations.begin(), a->rotations.end(), clip.rotations.begin()));
  CHECK(std::equal(a->translations.begin(), a->translations.end(), clip.translations.begin()));
  for (const auto& sc : clip.scales) REQUIRE(sc == pup::rig::Vec3{1, 1, 1});  // what Animation leaves out
  // Frame 0 is the rest pose, later frames moved.
  double moved = 0;
  for (int32_t j = 0; j < a->num_joints; ++j) {
    CHECK(a->rotations[size_t(j)][3] == Approx(1.0f).margin(1e-5));
    moved = std::max(moved, 1.0 - std::abs(double(a->rotations[size_t(2 * a->num_joints + j)][3])));
  }
  CHECK(moved > 1e-6);  // 8 iterations move the pose a little

  fs::path dir = scratch();
  std::string out = (dir / "penguin_anim.glb").string();
  REQUIRE(puppeteer::write_animated_glb(out, p.mesh, p.rig, a.value()).ok());
  pup::io::GltfModel back = pup::io::read_gltf(out);
  REQUIRE(back.animations.size() == 1);
  CHECK(back.animations[0].num_frames() == 3);
  CHECK(back.skeleton.num_joints() == p.rig.skeleton.num_joints());
  // The same bytes as the writer the CLI calls with the library's clip.
  pup::io::GlbWriteOptions wo;
  wo.animations = {clip};
  std::vector<uint8_t> expect = pup::io::encode_glb(r.mesh, r.skeleton, r.weights, wo);
  std::ifstream f(out, std::ios::binary);
  std::vector<uint8_t> got((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  CHECK(got == expect);

  puppeteer::Animation bad = a.value();
  bad.rotations.pop_back();
  auto s = puppeteer::write_animated_glb((dir / "never.glb").string(), p.mesh, p.rig, bad);
  CHECK(s.code() == puppeteer::StatusCode::InvalidInput);
  CHECK(s.message().find("rotations") != std::string::npos);
  CHECK_FALSE(fs::exists(dir / "never.glb"));
  fs::remove_all(dir);
}

TEST_CASE("cli.api: animate cancels from either stage and reports bad videos as InvalidInput") {
  REQUIRE_SHARED_OR_SKIP(kClip);
  REQUIRE_SHARED_OR_SKIP("assets/Penguin/Penguin.glb");
  const Rigged& p = penguin();
  puppeteer::Video video = clip_video(2);
  puppeteer::AnimateOptions o = small_animate();
  for (const char* stop : {"tracking", "optimising"}) {
    int optimising = 0;
    o.progress = [&](const std::string& stage, float f) {
      if (stage == "optimising" && f > 0) ++optimising;
      return !(stage == stop && (stage == std::string("tracking") || f >= 0.25f));
    };
    auto c = puppeteer::animate(p.mesh, p.rig, video, o);
    CHECK(c.status().code() == puppeteer::StatusCode::Cancelled);
    CHECK(c.status().message().find("cancelled") != std::string::npos);
    CHECK(optimising <= 2);  // stopped at a quarter of the 8 iterations
  }
  o.progress = [](const std::string& stage, float f) -> bool {
    if (stage == "optimising" && f > 0) throw std::runtime_error("user callback broke");
    return true;
  };
  auto thrown = puppeteer::animate(p.mesh, p.rig, video, o);
  CHECK(thrown.status().code() == puppeteer::StatusCode::Internal);
  CHECK(thrown.status().message().find("user callback broke") != std::string::npos);
  o.progress = nullptr;

  auto expect_invalid = [&](const puppeteer::Video& v, const std::string& needle) {
    auto r = puppeteer::animate(p.mesh, p.rig, v, o);
    CHECK(r.status().code() == puppeteer::StatusCode::InvalidInput);
    INFO(r.status().message());
    CHECK(r.status().message().find(needle) != std::string::npos);
  };
  puppeteer::Video none = video;
  none.frames.clear();
  none.names.clear();
  expect_invalid(none, "frames: got 0, expected at least 2");
  puppeteer::Video sizes = video;
  sizes.frames[1].width /= 2;
  sizes.frames[1].rgba.resize(size_t(sizes.frames[1].width) * size_t(sizes.frames[1].height) * 4);
  expect_invalid(sizes, "every frame must have the same size");
  puppeteer::Video short_pixels = video;
  short_pixels.frames[0].rgba.resize(10);
  expect_invalid(short_pixels, "rgba: got 10 bytes");
  puppeteer::Video nan_cam = video;
  nan_cam.camera.position = std::array<double, 3>{0, std::nan(""), 2};
  expect_invalid(nan_cam, "camera.position");
  puppeteer::Video nan_fps = video;
  nan_fps.fps = std::nan("");
  expect_invalid(nan_fps, "fps");
  puppeteer::Rig wrong = p.rig;
  wrong.weights.num_vertices = 5;
  CHECK(puppeteer::animate(p.mesh, wrong, video, o).status().code() == puppeteer::StatusCode::InvalidInput);

  auto missing = puppeteer::load_video("/nonexistent/frames");
  CHECK(missing.status().code() == puppeteer::StatusCode::InvalidInput);
  CHECK(missing.status().message().find("/nonexistent/frames") != std::string::npos);
}

TEST_CASE("cli.api: skin_neural equals predict_skin on the caller's skeleton") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny/weights.safetensors");
  const std::string skin = pup::test::shared_dir() + "/fixtures/skinning_tiny/weights.safetensors";
  auto geo = puppeteer::rig_geometric(crow(), {});
  REQUIRE(geo.ok());
  // A skeleton within the tiny model's joint slots: the first joints of the geometric one.
  puppeteer::Skeleton s;
  for (int32_t j = 0; j < 8; ++j) {
    s.names.push_back(geo->skeleton.names[size_t(j)]);
    s.joints.push_back(geo->skeleton.joints[size_t(j)]);
    s.parents.push_back(geo->skeleton.parents[size_t(j)]);
  }
  REQUIRE(s.parents[0] < 0);
  puppeteer::NeuralSkinOptions o;
  o.skin_weights = skin;
  o.points = 512;
  o.resolution = 48;
  o.threads = 1;
  int calls = 0;
  o.progress = [&](const std::string& stage, float) {
    CHECK(stage == "skinning");
    ++calls;
    return true;
  };
  auto w = puppeteer::skin_neural(crow(), s, o);
  INFO(w.status().message());
  REQUIRE(w.ok());
  CHECK(calls >= 2);
  pup::rig::SkinOptions ko;
  ko.num_points = 512;
  ko.resolution = 48;
  pup::rig::SkinWeights expect = pup::rig::predict_skin(crow(), s, *pup::io::load_skin_model(skin, "test").model, ko);
  CHECK(w->num_joints == 8);
  CHECK(w->w == expect.w);

  o.progress = [](const std::string&, float) { return false; };
  CHECK(puppeteer::skin_neural(crow(), s, o).status().code() == puppeteer::StatusCode::Cancelled);
  o.progress = nullptr;
  o.skin_weights.clear();
  CHECK(puppeteer::skin_neural(crow(), s, o).status().message().find("skin_weights") != std::string::npos);
  o.skin_weights = skin;
  s.parents[1] = 1;  // its own parent
  CHECK(puppeteer::skin_neural(crow(), s, o).status().code() == puppeteer::StatusCode::InvalidInput);
}

TEST_CASE("cli.api: skin_neural over the model's joint slots falls back to bone heat or refuses") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny/weights.safetensors");
  // A chain of 75 joints along the crow's bounding-box diagonal: more than the model's 70 slots.
  const puppeteer::Mesh m = crow();
  pup::rig::Vec3 lo = m.positions[0], hi = m.positions[0];
  for (const auto& p : m.positions)
    for (int k = 0; k < 3; ++k) {
      lo[size_t(k)] = std::min(lo[size_t(k)], p[size_t(k)]);
      hi[size_t(k)] = std::max(hi[size_t(k)], p[size_t(k)]);
    }
  puppeteer::Skeleton s;
  for (int32_t j = 0; j < 75; ++j) {
    const float t = (float(j) + 0.5f) / 75.0f;
    s.joints.push_back({lo[0] + t * (hi[0] - lo[0]), lo[1] + t * (hi[1] - lo[1]), lo[2] + t * (hi[2] - lo[2])});
    s.names.push_back("j" + std::to_string(j));
    s.parents.push_back(j - 1);
  }
  puppeteer::NeuralSkinOptions o;
  o.skin_weights = pup::test::shared_dir() + "/fixtures/skinning_tiny/weights.safetensors";
  o.points = 512;
  o.resolution = 48;
  std::vector<std::string> warnings;
  o.log = [&](puppeteer::LogLevel level, const std::string& msg) {
    if (level == puppeteer::LogLevel::Warning) warnings.push_back(msg);
  };
  auto w = puppeteer::skin_neural(m, s, o);
  INFO(w.status().message());
  REQUIRE(w.ok());
  CHECK(w->num_joints == 75);
  CHECK(w->num_vertices == m.num_vertices());
  bool named = false;
  for (const auto& msg : warnings) named = named || (msg.find("got 75") != std::string::npos && msg.find("bone heat") != std::string::npos);
  CHECK(named);
  double worst = 0;
  for (int64_t v = 0; v < w->num_vertices; ++v) {
    double sum = 0;
    for (int32_t j = 0; j < 75; ++j) sum += w->at(v, j);
    worst = std::max(worst, std::abs(sum - 1.0));
  }
  CHECK(worst < 1e-4);
  o.joint_limit = puppeteer::JointLimit::Error;
  auto e = puppeteer::skin_neural(m, s, o);
  CHECK(e.status().code() == puppeteer::StatusCode::InvalidInput);
  CHECK(e.status().message().find("75") != std::string::npos);
}

TEST_CASE("cli.api: a memory budget refuses what cannot fit and changes nothing when it can") {
  puppeteer::RigOptions o;
  o.memory_budget = size_t(1) << 20;
  auto small = puppeteer::rig_geometric(crow(), o);
  CHECK(small.status().code() == puppeteer::StatusCode::ResourceExhausted);
  INFO(small.status().message());
  CHECK(small.status().message().find("needs about") != std::string::npos);
  CHECK(small.status().message().find("budget 1.0 MiB") != std::string::npos);

  auto free_run = puppeteer::rig_geometric(crow(), {});
  o.memory_budget = size_t(4) << 30;
  auto roomy = puppeteer::rig_geometric(crow(), o);
  REQUIRE(free_run.ok());
  REQUIRE(roomy.ok());
  CHECK(roomy->skeleton.joints == free_run->skeleton.joints);
  CHECK(roomy->weights.w == free_run->weights.w);

  puppeteer::SkinOptions so;
  so.memory_budget = 1000;
  CHECK(puppeteer::skin_geometric(crow(), free_run->skeleton, so).status().code() ==
        puppeteer::StatusCode::ResourceExhausted);

  // The limit while a call runs: a large tensor over it fails the call with the same code.
  puppeteer::Status running = puppeteer::detail::guarded("test", [] {
    puppeteer::detail::BudgetScope budget(size_t(1) << 20);
    pup::Tensor t = pup::zeros({int64_t(1) << 20});  // 4 MiB
    return puppeteer::Status();
  });
  CHECK(running.code() == puppeteer::StatusCode::ResourceExhausted);
  CHECK(running.message().find("memory budget exceeded") != std::string::npos);
  CHECK(pup::zeros({int64_t(1) << 20}).numel() == int64_t(1) << 20);  // the limit ended with the call
}

namespace {

// The growth of this process's peak RSS over a job, the baseline taken right before it: the
// kernel resets VmHWM to the current RSS when "5" is written to clear_refs.
size_t status_kib(const char* key) {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind(key, 0) == 0) return size_t(std::atoll(line.c_str() + std::strlen(key)));
  return 0;
}

template <class F>
size_t measured_peak(F&& job) {
  pup::allocator_trim();
  { std::ofstream("/proc/self/clear_refs") << "5"; }
  const size_t before = status_kib("VmRSS:");
  job();
  return (status_kib("VmHWM:") - std::min(before, status_kib("VmHWM:"))) * 1024;
}

}  // namespace

// Run by the next test in a fresh process (so earlier tests' freed heap cannot hide the peak);
// does nothing without PUP_API_PEAK_JOB.
TEST_CASE("cli.api: peak child") {
  const char* job = std::getenv("PUP_API_PEAK_JOB");
  const char* out = std::getenv("PUP_API_PEAK_OUT");
  if (!job || !out) return;
  omp_set_num_threads(1);
  const char* other = std::getenv("PUP_API_PEAK_MESH");  // calibration runs on other meshes
  const puppeteer::Mesh m = other ? puppeteer::load_mesh(other).value() : crow();
  size_t estimate = 0, peak = 0;
  if (std::string(job) == "geometric") {
    puppeteer::RigOptions o;
    if (std::getenv("PUP_API_PEAK_DETAIL")) o.detail = puppeteer::Detail(std::atoi(std::getenv("PUP_API_PEAK_DETAIL")));
    estimate = puppeteer::detail::estimate_rig_geometric(m, o);
    peak = measured_peak([&] { REQUIRE(puppeteer::rig_geometric(m, o).ok()); });
  } else if (std::string(job) == "animate") {
    const Rigged& p = penguin();
    puppeteer::Video video = clip_video(std::getenv("PUP_API_PEAK_FRAMES") ? std::atoi(std::getenv("PUP_API_PEAK_FRAMES")) : 3);
    puppeteer::AnimateOptions o = small_animate();
    if (std::getenv("PUP_API_PEAK_SIZE")) o.size = std::atoi(std::getenv("PUP_API_PEAK_SIZE"));
    estimate = puppeteer::detail::estimate_animate(p.mesh, p.rig.skeleton.num_joints(), video, o);
    peak = measured_peak([&] { REQUIRE(puppeteer::animate(p.mesh, p.rig, video, o).ok()); });
  } else {
    puppeteer::NeuralRigOptions o;
    o.skeleton_weights = pup::test::shared_dir() + "/fixtures/skeleton_tiny/weights.safetensors";
    o.skin_weights = pup::test::shared_dir() + "/fixtures/skinning_tiny/weights.safetensors";
    o.precision = std::getenv("PUP_API_PEAK_PRECISION") ? std::getenv("PUP_API_PEAK_PRECISION") : "f32";
    o.points = std::getenv("PUP_API_PEAK_POINTS") ? std::atoi(std::getenv("PUP_API_PEAK_POINTS")) : 1024;
    o.resolution = std::getenv("PUP_API_PEAK_RES") ? std::atoi(std::getenv("PUP_API_PEAK_RES")) : 48;
    estimate = puppeteer::detail::estimate_rig_neural(m, o);
    peak = measured_peak([&] { REQUIRE(puppeteer::rig_neural(m, o).ok()); });
  }
  std::ofstream(out) << estimate << " " << peak << "\n";
}

namespace {

// {estimate, measured peak} of a job run by "cli.api: peak child" in a fresh copy of this binary.
std::pair<size_t, size_t> child_peak(const std::string& job, const std::string& precision = "f32") {
  const std::string out = (scratch() / ("peak_" + job + "_" + precision + ".txt")).string();
  const std::string e1 = "PUP_API_PEAK_JOB=" + job, e2 = "PUP_API_PEAK_OUT=" + out,
                    e3 = "PUP_API_PEAK_PRECISION=" + precision, e4 = "PUP_SHARED=" + pup::test::shared_dir();
  std::vector<char*> env = {const_cast<char*>(e1.c_str()), const_cast<char*>(e2.c_str()),
                            const_cast<char*>(e3.c_str()), const_cast<char*>(e4.c_str())};
  for (char** e = environ; *e; ++e)
    if (std::strncmp(*e, "PUP_API_PEAK_", 13) != 0 && std::strncmp(*e, "PUP_SHARED=", 11) != 0) env.push_back(*e);
  env.push_back(nullptr);
  std::string self = fs::read_symlink("/proc/self/exe").string();
  std::string name = "cli.api: peak child";
  char* argv[] = {self.data(), name.data(), nullptr};
  pid_t pid = 0;
  posix_spawn_file_actions_t quiet;  // the child's Catch2 summary is not this test's output
  posix_spawn_file_actions_init(&quiet);
  posix_spawn_file_actions_addopen(&quiet, 1, "/dev/null", O_WRONLY, 0);
  const int rc = posix_spawn(&pid, self.c_str(), &quiet, nullptr, argv, env.data());
  posix_spawn_file_actions_destroy(&quiet);
  REQUIRE(rc == 0);
  int status = 0;
  REQUIRE(waitpid(pid, &status, 0) == pid);
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == 0);
  std::ifstream f(out);
  size_t est = 0, peak = 0;
  f >> est >> peak;
  return {est, peak};
}

}  // namespace

TEST_CASE("cli.api: the up-front memory estimate is within 2x of the measured peak") {
  auto [est, peak] = child_peak("geometric");
  INFO("rig_geometric on the crow: estimate " << est / 1048576.0 << " MiB, peak RSS growth " << peak / 1048576.0 << " MiB");
  REQUIRE(peak > 0);
  CHECK(double(est) <= 2.0 * double(peak));
  CHECK(double(est) >= 0.5 * double(peak));
  if (!pup::test::have_shared("fixtures/skinning_tiny/weights.safetensors")) return;
  for (const char* precision : {"f32", "bf16"}) {
    auto [e, p] = child_peak("neural", precision);
    INFO("rig_neural (tiny, " << precision << ", 1024 points, resolution 48): estimate " << e / 1048576.0
                              << " MiB, peak RSS growth " << p / 1048576.0 << " MiB");
    REQUIRE(p > 0);
    CHECK(double(e) <= 2.0 * double(p));
    CHECK(double(e) >= 0.5 * double(p));
  }
}

TEST_CASE("cli.api: checkpoint estimates match the full-size peaks bench_memory measured") {
  // Sparse files of the official sizes (f32 joint-token skeleton 1.96 GB, depth-1 skinning 1.35 GB)
  // stand in for the checkpoints: only their size enters the estimate. Measured 2026-12-12 with
  // bench_memory (load, encoder, prefill, 50 tokens; one skin forward at 8192 points x 70 slots):
  // skeleton f32 2126 / bf16 1192 / int8 707 MB, skin f32 3178 / bf16 2594 MB.
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "pup_api_estimate";
  std::filesystem::create_directories(dir);
  auto sparse = [&](const char* name, uint64_t bytes) {
    const std::string p = (dir / name).string();
    { std::ofstream(p, std::ios::binary | std::ios::trunc); }
    std::filesystem::resize_file(p, bytes);
    return p;
  };
  const std::string skel = sparse("skeleton.safetensors", 1960ull * 1000 * 1000);
  const std::string skin = sparse("skin.safetensors", 1350ull * 1000 * 1000);
  const double MB = 1e6;
  // Neither too generous (a tight budget would refuse a job that fits) nor short by more than 15 %.
  auto within = [&](double estimate, double measured) {
    INFO("estimate " << estimate / MB << " MB, measured " << measured << " MB");
    CHECK(estimate >= 0.85 * measured * MB);
    CHECK(estimate <= 1.35 * measured * MB);
  };
  const puppeteer::Mesh m = crow();
  puppeteer::NeuralRigOptions o;
  o.skeleton_weights = skel;
  o.skin_weights = sparse("tiny_skin.safetensors", 1000);
  o.precision = "f32";
  within(double(puppeteer::detail::estimate_rig_neural(m, o)), 2126);
  o.precision = "bf16";
  within(double(puppeteer::detail::estimate_rig_neural(m, o)), 1192);
  o.precision = "int8";
  within(double(puppeteer::detail::estimate_rig_neural(m, o)), 707);
  puppeteer::NeuralSkinOptions k;
  k.skin_weights = skin;
  k.precision = "f32";
  within(double(puppeteer::detail::estimate_skin_neural(m, 40, k)), 3178);
  k.precision = "bf16";
  within(double(puppeteer::detail::estimate_skin_neural(m, 40, k)), 2594);
  std::filesystem::remove_all(dir);
}
