// The training loop: schedules, exact resume from a checkpoint, and gradient accumulation.
#include <catch2/catch.hpp>

#include <cstring>
#include <filesystem>

#include "core/pup.h"
#include "tiny.h"
#include "train/dataset.h"
#include "train/loop.h"
#include "train/skeleton_trainer.h"

using namespace pup;
namespace fs = std::filesystem;

namespace {

const train::Dataset& crow() {
  static train::Dataset d(std::vector<std::string>{test::crow_path()}, test::tiny_data_options());
  return d;
}

train::SkeletonTrainOptions augmented() {
  train::SkeletonTrainOptions o;
  o.augment.pose_prob = 0.5;
  o.augment.rotate_deg = 30;
  o.augment.scale_min = 0.9;
  o.augment.scale_max = 1.1;
  o.augment.shift = 0.05;
  return o;
}

train::LoopOptions loop_opts(int64_t steps) {
  train::LoopOptions lo;
  lo.steps = steps;
  lo.batch_size = 2;
  lo.lr = 2e-3;
  lo.warmup = 2;
  lo.min_lr = 1e-4;
  lo.clip = 0.5;
  lo.seed = 99;
  lo.quiet = true;
  return lo;
}

std::vector<std::vector<uint8_t>> param_bytes(train::Task& t) {
  std::vector<std::vector<uint8_t>> r;
  for (auto& [n, p] : t.registry().state_dict()) {
    Tensor c = p.contiguous();
    const uint8_t* b = static_cast<const uint8_t*>(c.raw_data());
    r.emplace_back(b, b + c.numel() * int64_t(dtype_size(c.dtype())));
  }
  return r;
}

fs::path temp_dir(const char* name) {
  fs::path d = fs::temp_directory_path() / (std::string("pup_train_") + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

}  // namespace

TEST_CASE("train.loop: warm-up then cosine decay") {
  train::LoopOptions o;
  o.steps = 11;
  o.lr = 1.0;
  o.min_lr = 0.1;
  o.warmup = 2;
  CHECK(train::lr_at(o, 0) == Approx(0.5));
  CHECK(train::lr_at(o, 1) == Approx(1.0));
  CHECK(train::lr_at(o, 2) == Approx(1.0));
  // Halfway through the 8 decay steps the cosine is at its midpoint.
  CHECK(train::lr_at(o, 6) == Approx(0.55));
  CHECK(train::lr_at(o, 10) == Approx(0.1));
  CHECK(train::lr_at(o, 50) == Approx(0.1));
}

TEST_CASE("train.loop: the permutation probability anneals from E/2 to 3E/4") {
  CHECK(train::permutation_probability(0.0) == 1);
  CHECK(train::permutation_probability(0.5) == 1);
  CHECK(train::permutation_probability(0.625) == Approx(0.5));
  CHECK(train::permutation_probability(0.75) == 0);
  CHECK(train::permutation_probability(1.0) == 0);
}

TEST_CASE("train.loop: sample order is a permutation per epoch and a pure function of the step") {
  train::SkeletonTask task(crow(), test::tiny_skeleton_config(), {}, 1);
  train::LoopOptions lo = loop_opts(4);
  train::Trainer a(task, lo);
  CHECK(a.batch_indices(3, 0) == std::vector<int64_t>{0, 0});
  CHECK(train::sample_seed(1, 2, 0, 0) != train::sample_seed(1, 2, 0, 1));
  CHECK(train::sample_seed(1, 2, 0, 0) != train::sample_seed(1, 2, 1, 0));
  CHECK(train::sample_seed(1, 2, 0, 0) == train::sample_seed(1, 2, 0, 0));
}

TEST_CASE("train.loop: resuming from a checkpoint continues bit for bit") {
  const int64_t N = 6;
  fs::path dir = temp_dir("resume");
  std::vector<double> full_losses;
  std::vector<std::vector<uint8_t>> full;
  {
    train::SkeletonTask task(crow(), test::tiny_skeleton_config(), augmented(), 4);
    train::Trainer tr(task, loop_opts(N));
    for (int64_t i = 0; i < N; ++i) full_losses.push_back(tr.step().loss);
    full = param_bytes(task);
  }
  std::vector<double> resumed_losses;
  const std::string ckpt = (dir / "half.safetensors").string();
  {
    train::SkeletonTask task(crow(), test::tiny_skeleton_config(), augmented(), 4);
    train::Trainer tr(task, loop_opts(N));
    for (int64_t i = 0; i < N / 2; ++i) resumed_losses.push_back(tr.step().loss);
    tr.save(ckpt, "{}");
  }
  {
    // A different init seed: everything must come from the checkpoint.
    train::SkeletonTask task(crow(), test::tiny_skeleton_config(), augmented(), 77);
    train::Trainer tr(task, loop_opts(N), ckpt);
    CHECK(tr.steps_done() == N / 2);
    for (int64_t i = N / 2; i < N; ++i) resumed_losses.push_back(tr.step().loss);
    std::vector<std::vector<uint8_t>> got = param_bytes(task);
    REQUIRE(got.size() == full.size());
    for (size_t k = 0; k < got.size(); ++k) CHECK(got[k] == full[k]);
  }
  REQUIRE(resumed_losses.size() == full_losses.size());
  for (size_t i = 0; i < full_losses.size(); ++i) CHECK(resumed_losses[i] == full_losses[i]);
  // The losses moved (the run trained), so identical bytes are not an accident of a frozen model.
  CHECK(full_losses.front() != full_losses.back());
  fs::remove_all(dir);
}

TEST_CASE("train.loop: two accumulated micro-batches give the gradients of one batch of two") {
  auto grads = [&](bool batched) {
    train::SkeletonTask task(crow(), test::tiny_skeleton_config(), augmented(), 4);
    auto params = task.trainable();
    for (auto& [n, p] : params) p.requires_grad_(true);
    if (batched) {
      task.accumulate({0, 0}, {21, 22}, 0.0, 0.5);
    } else {
      task.accumulate({0}, {21}, 0.0, 0.5);
      task.accumulate({0}, {22}, 0.0, 0.5);
    }
    std::vector<std::vector<float>> g;
    for (auto& [n, p] : params) g.push_back(p.grad().contiguous().to_vector<float>());
    return g;
  };
  std::vector<std::vector<float>> a = grads(true), b = grads(false);
  REQUIRE(a.size() == b.size());
  double worst = 0, scale = 0;
  for (size_t k = 0; k < a.size(); ++k)
    for (size_t i = 0; i < a[k].size(); ++i) {
      worst = std::max(worst, double(std::abs(a[k][i] - b[k][i])));
      scale = std::max(scale, double(std::abs(a[k][i])));
    }
  CHECK(scale > 1e-3);
  CHECK(worst < 1e-6);
}

TEST_CASE("train.loop: a padded batch of sequences of different lengths equals its samples apart") {
  // The crow, and the crow without one leaf joint (its weight moved to the parent): 9 and 8 joints.
  train::RiggedAsset a = train::load_rigged_asset(test::crow_path());
  std::vector<std::vector<int32_t>> kids = a.skeleton.children();
  int32_t leaf = -1;
  for (int32_t j = a.skeleton.num_joints() - 1; j >= 0 && leaf < 0; --j)
    if (kids[size_t(j)].empty()) leaf = j;
  REQUIRE(leaf > 0);
  const int32_t parent = a.skeleton.parents[size_t(leaf)];
  for (int64_t v = 0; v < a.weights.num_vertices; ++v) {
    a.weights.at(v, parent) += a.weights.at(v, leaf);
    a.weights.at(v, leaf) = 0;
  }
  train::RiggedAsset b = a;
  train::keep_weighted_joints(b.skeleton, b.weights);
  REQUIRE(b.skeleton.num_joints() == 8);
  train::Dataset d;
  d.add(crow()[0]);
  d.add(train::prepare_sample(b, test::tiny_data_options()));
  auto grads = [&](bool batched, double* loss) {
    train::SkeletonTask task(d, test::tiny_skeleton_config(), augmented(), 4);
    auto params = task.trainable();
    for (auto& [n, p] : params) p.requires_grad_(true);
    if (batched) {
      *loss = task.accumulate({0, 1}, {31, 32}, 0.0, 0.5);
    } else {
      *loss = task.accumulate({0}, {31}, 0.0, 0.5) + task.accumulate({1}, {32}, 0.0, 0.5);
    }
    std::vector<std::vector<float>> g;
    for (auto& [n, p] : params) g.push_back(p.grad().contiguous().to_vector<float>());
    return g;
  };
  double la = 0, lb = 0;
  std::vector<std::vector<float>> ga = grads(true, &la), gb = grads(false, &lb);
  CHECK(la == Approx(lb).epsilon(1e-6));
  double worst = 0;
  for (size_t k = 0; k < ga.size(); ++k)
    for (size_t i = 0; i < ga[k].size(); ++i) worst = std::max(worst, double(std::abs(ga[k][i] - gb[k][i])));
  CHECK(worst < 1e-6);
}
