// The dataset reader: weighted joints only, the RigNet txt + OBJ path, the on-disk cache and
// determinism.
#include <catch2/catch.hpp>

#include <cstring>
#include <filesystem>
#include <fstream>

#include "core/pup.h"
#include "io/gltf.h"
#include "io/rig_txt.h"
#include "tiny.h"
#include "train/augment.h"
#include "train/dataset.h"

using namespace pup;
namespace fs = std::filesystem;

namespace {

fs::path temp_dir(const char* name) {
  fs::path d = fs::temp_directory_path() / (std::string("pup_train_") + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

bool same(const Tensor& a, const Tensor& b) {
  if (a.shape() != b.shape() || a.dtype() != b.dtype()) return false;
  Tensor x = a.contiguous(), y = b.contiguous();
  return std::memcmp(x.raw_data(), y.raw_data(), size_t(x.numel()) * dtype_size(x.dtype())) == 0;
}

}  // namespace

TEST_CASE("train.dataset: joints without weight are dropped and their children re-parented") {
  // Chain 0 -> 1 -> 2 -> 3 with joint 1 a helper without weight; joint 3 also without weight.
  rig::Skeleton s;
  s.names = {"a", "helper", "c", "tip"};
  s.joints = {{0, 0, 0}, {0, 1, 0}, {0, 2, 0}, {0, 3, 0}};
  s.parents = {-1, 0, 1, 2};
  rig::SkinWeights w{2, 4, {0.5f, 0, 0.5f, 0, 1, 0, 0, 0}};
  train::keep_weighted_joints(s, w);
  REQUIRE(s.num_joints() == 2);
  CHECK(s.names == std::vector<std::string>{"a", "c"});
  CHECK(s.parents == std::vector<int32_t>{-1, 0});
  CHECK(w.num_joints == 2);
  CHECK(w.at(0, 0) == Approx(0.5));
  CHECK(w.at(0, 1) == Approx(0.5));
  CHECK(w.at(1, 0) == Approx(1));
}

TEST_CASE("train.dataset: the crow as RigNet txt + OBJ gives the GLB's sample") {
  fs::path dir = temp_dir("rignet");
  train::RiggedAsset a = train::load_rigged_asset(test::crow_path());
  CHECK(a.skeleton.num_joints() == 9);
  // OBJ with the GLB's vertices and triangles, and the rig with its skin lines.
  {
    std::ofstream f(dir / "crow.obj");
    f.precision(9);
    for (const auto& p : a.mesh.positions) f << "v " << p[0] << " " << p[1] << " " << p[2] << "\n";
    for (const auto& t : a.mesh.triangles) f << "f " << t[0] + 1 << " " << t[1] + 1 << " " << t[2] + 1 << "\n";
  }
  io::write_rig_txt((dir / "crow.txt").string(), a.skeleton, &a.weights);
  CHECK(train::list_assets(dir.string()) == std::vector<std::string>{(dir / "crow.txt").string()});
  train::RiggedAsset b = train::load_rigged_asset((dir / "crow.txt").string());
  REQUIRE(b.skeleton.num_joints() == 9);
  REQUIRE(b.weights.num_vertices == a.weights.num_vertices);
  for (int32_t j = 0; j < 9; ++j)
    for (int k = 0; k < 3; ++k) CHECK(b.skeleton.joints[size_t(j)][size_t(k)] == Approx(a.skeleton.joints[size_t(j)][size_t(k)]).margin(1e-6));
  double worst = 0;
  for (size_t i = 0; i < a.weights.w.size(); ++i) worst = std::max(worst, double(std::abs(a.weights.w[i] - b.weights.w[i])));
  CHECK(worst < 1e-5);  // the txt keeps 6 decimals
  fs::remove_all(dir);
}

TEST_CASE("train.dataset: preparation is deterministic and the cache returns the same sample") {
  fs::path dir = temp_dir("cache");
  train::DataOptions o = test::tiny_data_options();
  o.cache_dir = (dir / "cache").string();
  train::Dataset first(std::vector<std::string>{test::crow_path()}, o);
  CHECK(first.cache_hits() == 0);
  train::Dataset second(std::vector<std::string>{test::crow_path()}, o);
  CHECK(second.cache_hits() == 1);
  train::DataOptions nc = test::tiny_data_options();
  train::Dataset third(std::vector<std::string>{test::crow_path()}, nc);
  for (const train::Dataset* d : {&second, &third}) {
    CHECK(same((*d)[0].points, first[0].points));
    CHECK(same((*d)[0].normals, first[0].normals));
    CHECK(same((*d)[0].point_weights, first[0].point_weights));
    CHECK(same((*d)[0].joints, first[0].joints));
    CHECK(same((*d)[0].parents, first[0].parents));
    CHECK(same((*d)[0].vertex_weights, first[0].vertex_weights));
  }
  // Another seed samples other points.
  nc.seed = 8;
  train::Dataset other(std::vector<std::string>{test::crow_path()}, nc);
  CHECK(!same(other[0].points, first[0].points));
  // Joints over a model's limit are skipped with a reason.
  nc.max_joints = 5;
  train::Dataset limited(std::vector<std::string>{test::crow_path()}, nc);
  CHECK(limited.size() == 0);
  REQUIRE(limited.skipped().size() == 1);
  CHECK(limited.skipped()[0].find("9 weighted joints") != std::string::npos);
  fs::remove_all(dir);
}

TEST_CASE("train.dataset: pose augmentation moves joints and points together") {
  train::Dataset d(std::vector<std::string>{test::crow_path()}, test::tiny_data_options());
  train::AugmentOptions o;
  o.pose_prob = 1;
  o.joint_prob = 1;
  o.max_angle_deg = 60;
  Generator g(4);
  train::AugmentedSample a = train::augment(d[0], o, g);
  REQUIRE(a.posed);
  Generator g0(4);
  train::AugmentedSample r = train::augment(d[0], train::no_augmentation(), g0);
  CHECK(!r.posed);
  // The root stays put (its rotation is about itself); other joints move.
  std::vector<int64_t> par = d[0].parents.to_vector<int64_t>();
  double moved = 0;
  for (size_t j = 0; j < a.joints.size(); ++j) {
    double dd = 0;
    for (int k = 0; k < 3; ++k) dd += std::pow(a.joints[j][size_t(k)] - r.joints[j][size_t(k)], 2);
    if (par[j] < 0) CHECK(dd < 1e-10);
    moved = std::max(moved, dd);
  }
  CHECK(moved > 1e-4);
  // A point weighted fully to one joint moves rigidly with it: its distance to the joint is kept.
  std::vector<float> w = d[0].point_weights.to_vector<float>();
  const int64_t J = d[0].num_joints();
  int rigid = 0;
  for (size_t i = 0; i < a.points.size(); ++i)
    for (int64_t j = 0; j < J; ++j)
      if (w[i * size_t(J) + size_t(j)] == 1.f) {
        double d0 = 0, d1 = 0;
        for (int k = 0; k < 3; ++k) {
          d0 += std::pow(r.points[i][size_t(k)] - r.joints[size_t(j)][size_t(k)], 2);
          d1 += std::pow(a.points[i][size_t(k)] - a.joints[size_t(j)][size_t(k)], 2);
        }
        CHECK(std::sqrt(d1) == Approx(std::sqrt(d0)).margin(1e-5));
        ++rigid;
      }
  CHECK(rigid > 0);
  // Same seed, same augmentation.
  Generator g2(4);
  train::AugmentedSample b = train::augment(d[0], o, g2);
  CHECK(b.points == a.points);
}
