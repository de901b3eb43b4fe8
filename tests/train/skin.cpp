// Skinning training: examples built by the inference path, the loss, gradients reaching the
// network (and not the frozen encoders), and the overfitting evidence on the bundled crow.
#include <catch2/catch.hpp>

#include <cstdio>

#include "core/pup.h"
#include "tiny.h"
#include "train/skin_trainer.h"

using namespace pup;

namespace {

const train::Dataset& crow() {
  static train::Dataset d = [] {
    train::DataOptions o = test::tiny_data_options();
    o.num_points = 256;
    return train::Dataset(std::vector<std::string>{test::crow_path()}, o);
  }();
  return d;
}

}  // namespace

TEST_CASE("train.skin: the soft-target cross-entropy by hand") {
  // Two points, three slots; the second point has no target and does not count.
  Tensor w = from_vector<float>({0.5f, 0.25f, 0.25f, 0.2f, 0.3f, 0.5f}, {1, 2, 3});
  Tensor t = from_vector<float>({0.75f, 0.25f, 0, 0, 0, 0}, {1, 2, 3});
  double want = -(0.75 * std::log(0.5) + 0.25 * std::log(0.25));
  CHECK(train::skin_cross_entropy(w, t).item() == Approx(want).epsilon(1e-6));
}

TEST_CASE("train.skin: examples put the nearest-vertex weights on the query points") {
  nn::SkinningModelConfig cfg = test::tiny_skin_config();
  Generator g(5);
  train::AugmentedSample a = train::augment(crow()[0], train::no_augmentation(), g);
  train::SkinExample e = train::skin_example(crow()[0], a, cfg.net.max_joints, 100, g);
  CHECK(e.query_points_normal.shape() == Shape{100, 6});
  CHECK(e.pc_w_norm.shape() == Shape{256, 6});
  CHECK(e.target.shape() == Shape{100, cfg.net.max_joints});
  CHECK(e.num_joints == 9);
  std::vector<float> t = e.target.to_vector<float>();
  std::vector<int64_t> v = e.valid.to(DType::I64).to_vector<int64_t>();
  for (int64_t i = 0; i < 100; ++i) {
    double s = 0;
    for (int64_t j = 0; j < cfg.net.max_joints; ++j) {
      s += t[size_t(i * cfg.net.max_joints + j)];
      if (j >= 9) CHECK(t[size_t(i * cfg.net.max_joints + j)] == 0);
    }
    CHECK(s == Approx(1).margin(1e-5));
  }
  for (int64_t j = 0; j < cfg.net.max_joints; ++j) CHECK(bool(v[size_t(j)]) == (j < 9));
}

TEST_CASE("train.skin: gradients reach every network tensor and no encoder tensor") {
  train::SkinTrainOptions o;
  o.augment.pose_prob = 1;
  train::SkinTask task(crow(), test::tiny_skin_config(), o, 3);
  auto params = task.trainable();
  for (auto& [n, p] : params) p.requires_grad_(true);
  for (auto& [n, p] : params) {
    CHECK(n.compare(0, 12, "point_embed.") != 0);
    CHECK(n.compare(0, 14, "point_encoder.") != 0);
  }
  double loss = task.accumulate({0}, {8}, 0, 1);
  CHECK(std::isfinite(loss));
  for (auto& [n, p] : params) {
    INFO(n);
    CHECK(p.grad().defined());
  }
}

TEST_CASE("train.skin: a tiny model fits the crow's weights better than a uniform guess") {
  train::SkinTrainOptions o;
  o.augment = train::no_augmentation();
  train::SkinTask task(crow(), test::tiny_skin_config(), o, 1);
  train::LoopOptions lo;
  lo.steps = 40;
  lo.lr = 3e-3;
  lo.warmup = 5;
  lo.weight_decay = 0;
  lo.quiet = true;
  train::Trainer tr(task, lo);
  std::map<std::string, double> before = task.evaluate();
  for (int i = 0; i < lo.steps; ++i) tr.step();
  std::map<std::string, double> after = task.evaluate();
  std::printf("[train.skin overfit] loss %.4f -> %.4f, L1 %.3f -> %.3f (uniform %.3f), precision %.3f -> %.3f, "
              "recall %.3f -> %.3f, %.2f samples/s\n",
              before["loss"], after["loss"], before["l1"], after["l1"], after["uniform_l1"], before["precision"],
              after["precision"], before["recall"], after["recall"], tr.samples_per_second());
  CHECK(after["loss"] < 0.8 * before["loss"]);
  CHECK(after["l1"] < 0.7 * after["uniform_l1"]);
  CHECK(after["l1"] < 0.7 * before["l1"]);
  CHECK(after["precision"] > before["precision"] + 0.2);
  CHECK(after["recall"] > 0.7);
}
