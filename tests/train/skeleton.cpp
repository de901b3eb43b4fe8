// Skeleton training: token sequences, the composed teacher-forced forward, gradients reaching
// every trainable tensor, and the overfitting evidence on the bundled crow.
#include <catch2/catch.hpp>

#include <chrono>
#include <cstdio>

#include "core/pup.h"
#include "rig/metrics.h"
#include "tiny.h"
#include "train/config.h"
#include "train/skeleton_trainer.h"

using namespace pup;

namespace {

const train::Dataset& crow() {
  static train::Dataset d(std::vector<std::string>{test::crow_path()}, test::tiny_data_options());
  return d;
}

train::SkeletonInput crow_input() {
  Generator g(0);
  train::AugmentedSample a = train::augment(crow()[0], train::no_augmentation(), g);
  std::vector<int64_t> p = crow()[0].parents.to_vector<int64_t>();
  return train::skeleton_input(a, std::vector<int32_t>(p.begin(), p.end()));
}

rig::JointGraph graph_of(const train::SkeletonInput& in) {
  rig::JointGraph g;
  for (const auto& j : in.joints) {
    rig::Vec3 v;
    for (int k = 0; k < 3; ++k) v[size_t(k)] = rig::coord_from_value(rig::value_from_coord(float(j[size_t(k)])));
    g.joints.push_back(v);
  }
  for (size_t j = 0; j < in.parents.size(); ++j) {
    if (in.parents[j] >= 0) g.bones.push_back({in.parents[j], int32_t(j)});
    else g.root = int32_t(j);
  }
  return g;
}

}  // namespace

TEST_CASE("train.config: flat JSON in the nn readers' convention") {
  train::FlatConfig c = train::parse_flat_json(
      R"({"model": {"decoder": {"hidden_size": 64, "seq_shuffle": true}, "pf": {"blocks": [[64, 1, 8], [8, 2, 4]]}},
          "train": {"lr": 1e-3, "name": "a \"b\"", "none": null}})");
  CHECK(c.at("model.decoder.hidden_size") == "64");
  CHECK(c.at("model.decoder.seq_shuffle") == "true");
  CHECK(c.at("model.pf.blocks") == "[[64,1,8],[8,2,4]]");
  CHECK(c.at("train.name") == "a \"b\"");
  CHECK(c.count("train.none") == 0);
  CHECK(train::config_double(c, "train.lr", 0) == 1e-3);
  CHECK(train::config_int(c, "train.steps", 7) == 7);
  CHECK_THROWS_WITH(train::config_int(c, "train.lr", 0), Catch::Contains("expected an integer"));
  CHECK_THROWS_WITH(train::parse_flat_json("{\"a\": 1,}"), Catch::Contains("byte"));
  // Written back and read again, nothing changes.
  CHECK(train::parse_flat_json(train::flat_to_json(c)) == c);
}

TEST_CASE("train.skeleton: the dataset keeps the crow's weighted joints") {
  const train::PreparedSample& s = crow()[0];
  CHECK(s.num_joints() == 9);
  CHECK(s.points.size(0) == 512);
  CHECK(s.point_weights.size(1) == 9);
  // Point weights are rows of the vertex weights: each sums to 1.
  std::vector<float> w = s.point_weights.to_vector<float>();
  for (int64_t i = 0; i < 512; i += 37) {
    double t = 0;
    for (int j = 0; j < 9; ++j) t += w[size_t(i * 9 + j)];
    CHECK(t == Approx(1).margin(1e-5));
  }
  rig::Skeleton sk = s.skeleton();
  CHECK_NOTHROW(rig::validate(sk, "crow"));
}

TEST_CASE("train.skeleton: hierarchical order is BFS depth then z, y, x") {
  // Root 0 at the top; two children with equal z told apart by y; a grandchild.
  std::vector<rig::Vec3d> j = {{0, 0.4, 0}, {0.1, 0.2, 0.1}, {-0.3, 0.1, 0.1}, {0, 0, -0.2}, {0.2, 0.1, -0.4}};
  std::vector<int32_t> p = {-1, 0, 0, 0, 1};
  std::vector<int32_t> o = train::hierarchical_order(j, p);
  CHECK(o == std::vector<int32_t>{0, 3, 2, 1, 4});
}

TEST_CASE("train.skeleton: crow tokens detokenize to the crow in any group order") {
  nn::SkeletonDecoderConfig cfg = test::tiny_skeleton_config().decoder;
  train::SkeletonInput in = crow_input();
  std::vector<int32_t> canon = train::hierarchical_order(in.joints, in.parents, cfg.n_discrete);
  train::TokenSequence s = train::joint_token_sequence(in.joints, in.parents, canon, canon, cfg);
  REQUIRE(s.ids.size() == 2 + 4 * 9);
  CHECK(s.ids.front() == 0);
  CHECK(s.ids.back() == 1);
  CHECK(s.ids[4] == 3);  // the first joint is the root: parent value 0
  // Canonical indicators are the inference formula tape[1 + (t - 2) / 4].
  nn::SkeletonGPT m(test::tiny_skeleton_config());
  for (size_t t = 1; t <= s.tape_rows.size(); ++t) CHECK(s.tape_rows[t - 1] == m.decoder.tape_row_of(int64_t(t)));

  Generator g(3);
  std::vector<int64_t> perm = randperm(9, g).to_vector<int64_t>();
  std::vector<int32_t> order;
  for (int64_t k : perm) order.push_back(canon[size_t(k)]);
  REQUIRE(order != canon);
  train::TokenSequence sh = train::joint_token_sequence(in.joints, in.parents, order, canon, cfg);
  // The shuffled groups carry the indicator of their canonical position.
  for (size_t i = 0; i < 9; ++i) CHECK(sh.tape_rows[1 + 4 * i] == int64_t(perm[i]) + 1);

  rig::PostprocessOptions post;
  post.generate_length = cfg.generate_length();
  for (const auto* seq : {&s, &sh}) {
    rig::SkeletonPostprocess sp = rig::postprocess_tokens(seq->ids, post);
    REQUIRE(sp.valid);
    rig::SkeletonEval ev = rig::evaluate_skeleton(sp.unique, graph_of(in));
    REQUIRE(ev.metrics.valid);
    CHECK(ev.metrics.cd_j2j < 1e-6);
    CHECK(ev.metrics.cd_b2b < 1e-6);
  }
}

TEST_CASE("train.skeleton: the composed teacher-forced forward equals SkeletonDecoder::forward") {
  nn::SkeletonGPTConfig cfg = test::tiny_skeleton_config();
  nn::SkeletonGPT m(cfg);
  train::init_parameters(m.registry, 5);
  train::SkeletonInput in = crow_input();
  std::vector<int32_t> canon = train::hierarchical_order(in.joints, in.parents);
  train::TokenSequence s = train::joint_token_sequence(in.joints, in.parents, canon, canon, cfg.decoder);
  const int64_t T = int64_t(s.ids.size()) - 1;
  std::vector<int64_t> fed(s.ids.begin(), s.ids.end() - 1);
  NoGrad ng;
  Tensor prefix = unsqueeze(m.prefix_embeds(in.pc), 0);
  Tensor fedt = from_vector<int64_t>(fed, {1, T});
  Tensor a = train::teacher_forced_logits(m.decoder, prefix, fedt, from_vector<int64_t>(s.tape_rows, {1, T}));
  Tensor b = narrow(m.decoder.forward(prefix, fedt, true), 1, cfg.decoder.cond_length - 1, T + 1);
  REQUIRE(a.shape() == b.shape());
  std::vector<float> av = a.contiguous().to_vector<float>(), bv = b.contiguous().to_vector<float>();
  double diff = 0;
  for (size_t i = 0; i < av.size(); ++i) diff = std::max(diff, double(std::abs(av[i] - bv[i])));
  CHECK(diff < 1e-5);
  // And a different indicator row changes the logits (the rows are really used).
  std::vector<int64_t> rows = s.tape_rows;
  rows[5] = 1;
  Tensor c = train::teacher_forced_logits(m.decoder, prefix, fedt, from_vector<int64_t>(rows, {1, T}));
  CHECK(std::abs(c.at({0, 6, 3}) - a.at({0, 6, 3})) > 1e-6);
}

TEST_CASE("train.skeleton: every trainable tensor gets a gradient, encoder frozen or not") {
  for (bool freeze : {true, false}) {
    train::SkeletonTrainOptions o;
    o.freeze_encoder = freeze;
    o.augment.pose_prob = 1;
    train::SkeletonTask task(crow(), test::tiny_skeleton_config(), o, 2);
    auto params = task.trainable();
    for (auto& [n, p] : params) p.requires_grad_(true);
    bool has_encoder = false;
    for (auto& [n, p] : params) has_encoder |= n.compare(0, 14, "point_encoder.") == 0;
    CHECK(has_encoder == !freeze);
    double loss = task.accumulate({0}, {11}, 0.0, 1.0);
    CHECK(std::isfinite(loss));
    for (auto& [n, p] : params) {
      INFO(n);
      CHECK(p.grad().defined());
    }
  }
}

TEST_CASE("train.skeleton: a tiny model overfits the crow and greedy decoding reproduces it") {
  train::SkeletonTrainOptions o;
  o.augment = train::no_augmentation();
  o.permute = false;
  train::SkeletonTask task(crow(), test::tiny_skeleton_config(), o, 1);
  train::LoopOptions lo;
  lo.steps = 80;
  lo.lr = 3e-3;
  lo.warmup = 10;
  lo.weight_decay = 0;
  lo.quiet = true;
  train::Trainer tr(task, lo);
  const double first = task.canonical_loss({0});
  for (int i = 0; i < lo.steps; ++i) tr.step();
  const double last = task.canonical_loss({0});
  std::printf("[train.skeleton overfit] loss %.4f -> %.5f in %lld steps, %.2f samples/s\n", first, last,
              (long long)lo.steps, tr.samples_per_second());
  CHECK(first > 3.0);  // about log(131) at the start
  CHECK(last < first / 50);
  train::SkeletonEvalResult ev = task.evaluate_sample(0);
  CHECK(ev.generated == ev.target);
  REQUIRE(ev.valid);
  CHECK(ev.cd_j2j < 1e-3);
}
