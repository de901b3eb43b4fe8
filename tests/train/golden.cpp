// One training step against references: the teacher-forced training forward on the golden
// skeleton fixture (the reference's own logits), and the autograd gradients of both training
// losses against central finite differences (the fixtures hold no gradients of these models).
#include <catch2/catch.hpp>

#include <cmath>

#include "core/pup.h"
#include "fixtures.h"
#include "io/safetensors.h"
#include "tiny.h"
#include "train/loop.h"
#include "train/skeleton_trainer.h"
#include "train/skin_trainer.h"

using namespace pup;

namespace {

// Central difference of f at p[i] (p contiguous f32), step h.
double fd(const std::function<double()>& f, const Tensor& p, int64_t i, double h) {
  float* d = p.data<float>();
  const float keep = d[i];
  d[i] = float(keep + h);
  const double up = f();
  d[i] = float(keep - h);
  const double down = f();
  d[i] = keep;
  return (up - down) / (2 * h);
}

// Autograd gradient of `f_graph` against finite differences of `f_value` at a few entries of
// each named tensor.
void check_gradients(const std::vector<std::pair<std::string, Tensor>>& params, const std::function<Tensor()>& f_graph,
                     const std::function<double()>& f_value, double h) {
  for (auto& [n, p] : params) p.zero_grad();
  f_graph().backward();
  int checked = 0;
  for (auto& [n, p] : params) {
    Tensor g = p.grad();
    REQUIRE(g.defined());
    std::vector<float> gv = g.contiguous().to_vector<float>();
    // The entry with the largest gradient and two fixed ones.
    int64_t best = 0;
    for (int64_t i = 0; i < int64_t(gv.size()); ++i)
      if (std::abs(gv[size_t(i)]) > std::abs(gv[size_t(best)])) best = i;
    for (int64_t i : {best, int64_t(gv.size() / 3), int64_t(gv.size() - 1)}) {
      const double want = fd(f_value, p, i, h);
      INFO(n << "[" << i << "] autograd " << gv[size_t(i)] << " finite difference " << want);
      CHECK(std::abs(gv[size_t(i)] - want) <= 2e-3 + 3e-2 * std::abs(want));
      ++checked;
    }
  }
  CHECK(checked >= 6);
}

}  // namespace

TEST_CASE("train.golden: the training forward reproduces the fixture's teacher-forced logits") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skeleton_tiny");
  const std::string dir = test::shared_dir() + "/fixtures/skeleton_tiny/";
  io::SafetensorsFile w = io::read_safetensors(dir + "weights.safetensors", false);
  TensorMap in = io::read_safetensors(dir + "inputs.safetensors").tensors;
  TensorMap ex = io::read_safetensors(dir + "expected.safetensors").tensors;
  nn::SkeletonGPTConfig base;
  base.encoder.heads = 4;
  base.decoder.num_heads = 4;
  nn::SkeletonGPTConfig cfg = nn::SkeletonGPTConfig::from_weights(w.tensors, base);
  nn::SkeletonGPT m(cfg);
  TensorMap owned;
  for (const auto& [n, t] : w.tensors) owned[n] = t.contiguous().clone();
  nn::BindOptions bo;
  bo.requires_grad = true;
  m.registry.bind(owned, bo);

  std::vector<int64_t> greedy = ex.at("greedy_tokens").to_vector<int64_t>();
  const int64_t T = int64_t(greedy.size()) - 1;
  std::vector<int64_t> fed(greedy.begin(), greedy.end() - 1), rows;
  for (int64_t t = 1; t <= T; ++t) rows.push_back(m.decoder.tape_row_of(t));
  Tensor pc = unsqueeze(in.at("pc_normal"), 0);
  Tensor fedt = from_vector<int64_t>(fed, {1, T}), rowt = from_vector<int64_t>(rows, {1, T});
  auto logits = [&]() {
    nn::MichelangeloOutput e = m.encoder.encode(pc);
    return train::teacher_forced_logits(m.decoder, m.decoder.prefix_embeds(e.shape_embed, e.latents), fedt, rowt);
  };
  {
    NoGrad ng;
    Tensor got = squeeze(logits(), 0);
    Tensor want = ex.at("teacher_forced_logits");
    REQUIRE(got.shape() == want.shape());
    std::vector<float> a = got.contiguous().to_vector<float>(), b = want.contiguous().to_vector<float>();
    double worst = 0;
    for (size_t i = 0; i < a.size(); ++i) worst = std::max(worst, std::abs(a[i] - b[i]) - 1e-4 * std::abs(b[i]));
    CHECK(worst < 1e-3);
  }

  // The loss of this sequence (greedy tokens as targets) and its gradients in a few decoder tensors.
  Tensor target = from_vector<int64_t>(greedy, {T + 1});
  auto loss = [&]() { return cross_entropy(squeeze(logits(), 0), target); };
  std::vector<std::pair<std::string, Tensor>> params;
  for (auto& [n, p] : m.registry.named_parameters())
    if (n == "cond_proj.weight" || n == "target_aware_pos_embed" || n == "transformer.model.decoder.layers.1.fc1.weight" ||
        n == "transformer.model.decoder.embed_tokens.weight")
      params.push_back({n, p});
  REQUIRE(params.size() == 4);
  check_gradients(params, loss, [&]() {
    NoGrad ng;
    return loss().item();
  }, 1e-2);
}

TEST_CASE("train.golden: skinning loss gradients match finite differences") {
  const train::Dataset d(std::vector<std::string>{test::crow_path()}, [] {
    train::DataOptions o = test::tiny_data_options();
    o.num_points = 128;
    return o;
  }());
  train::SkinTrainOptions o;
  o.augment = train::no_augmentation();
  nn::SkinningModelConfig cfg = test::tiny_skin_config();
  train::SkinTask task(d, cfg, o, 9);
  std::vector<std::pair<std::string, Tensor>> params;
  for (auto& [n, p] : task.trainable())
    if (n == "proj.0.weight" || n == "blocks.0.cross_attn_pj.fn.to_q.weight" || n == "skeleton_condition.mlp.weight" ||
        n == "blocks.0.rel_pos_embedding.weight")
      params.push_back({n, p});
  REQUIRE(params.size() == 4);
  for (auto& [n, p] : params) p.requires_grad_(true);
  Generator g(0);
  train::SkinExample e = train::skin_example(d[0], train::augment(d[0], o.augment, g), cfg.net.max_joints, 0, g);
  auto loss = [&]() { return sum(train::skin_cross_entropy(task.predict({e}), unsqueeze(e.target, 0))); };
  check_gradients(params, loss, [&]() {
    NoGrad ng;
    return loss().item();
  }, 1e-2);
}
