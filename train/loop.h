#pragma once
// The optimisation loop both trainers share: AdamW, linear warm-up then cosine decay, gradient
// clipping, gradient accumulation over micro-batches, periodic evaluation, safetensors checkpoints
// holding the model, the optimizer state, the step and the seed, and exact resume.
//
// Which samples and which augmentation a step sees is a pure function of (seed, step): the
// sample order of epoch e is randperm(N) drawn from a generator seeded by (seed, e), and each
// sample's augmentation generator is seeded by sample_seed(seed, step, micro, slot). So the RNG
// state a checkpoint needs is the seed and the step, and resuming continues bit for bit.
//
// Mini-batches: a micro-batch runs as one batched forward and backward (the engine's ops spread
// over the cores with OpenMP); the per-sample input preparation (augmentation, normalisation,
// tokens) runs in an OpenMP loop over the samples, each writing only its own slot.
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/optim.h"
#include "nn/module.h"
#include "train/config.h"

namespace pup::train {

struct LoopOptions {
  int64_t steps = 1000;
  int64_t batch_size = 1;  // samples per micro-batch
  int64_t accum = 1;       // micro-batches per optimizer step
  double lr = 1e-4;
  double min_lr = 0;       // at the last step
  int64_t warmup = 0;      // steps of linear warm-up from 0
  double weight_decay = 0.01;
  double beta1 = 0.9, beta2 = 0.999, eps = 1e-8;
  double clip = 1.0;       // max gradient 2-norm; <= 0: off
  int64_t eval_every = 0;  // steps; 0: only at the end of run(); < 0: never
  int64_t ckpt_every = 0;  // steps; 0: only at the end of run(); < 0: never (benchmarks)
  int64_t log_every = 10;
  uint64_t seed = 0;
  double init_std = 0;     // 0: 1/sqrt(fan_in) per tensor
  std::string run_dir;     // checkpoints and log; empty: none written
  bool quiet = false;
};
// Keys as the fields (train.steps, ...), given the "train" section.
LoopOptions loop_options_from(const FlatConfig& c, const LoopOptions& base = {});

// lr at optimizer step `step` (0-based): lr * (step + 1) / warmup during warm-up, then cosine from
// lr to min_lr over the remaining steps.
double lr_at(const LoopOptions& o, int64_t step);

// Random initialisation of every parameter still at its registered zeros (LayerNorm weights are
// ones and the model's own non-zero initial values stay): normal(0, std) with std = init_std or
// 1/sqrt(fan_in), fan_in = numel / rows. Deterministic in `seed`.
void init_parameters(nn::ParamRegistry& reg, uint64_t seed, double init_std = 0);

// What a trainer provides to the loop.
class Task {
 public:
  virtual ~Task() = default;
  virtual std::string kind() const = 0;  // "skeleton" / "skin"
  virtual nn::ParamRegistry& registry() = 0;
  // The parameters the optimizer updates (frozen encoders excluded), registry order.
  virtual std::vector<std::pair<std::string, Tensor>> trainable() = 0;
  virtual int64_t num_samples() const = 0;
  // Forward and backward of one micro-batch: samples[i] is the dataset index of slot i, `seeds[i]`
  // its augmentation seed, `progress` the training progress in epochs / total epochs (0..1) for
  // annealed schedules. Each sample's loss enters the graph scaled by `weight`; returns the sum of
  // the unscaled per-sample losses.
  virtual double accumulate(const std::vector<int64_t>& samples, const std::vector<uint64_t>& seeds,
                            double progress, double weight) = 0;
  // Metrics over the dataset (no augmentation): "cd_j2j", "token_acc", "precision", ...
  virtual std::map<std::string, double> evaluate() = 0;
};

struct StepRecord {
  int64_t step = 0;  // the optimizer step just taken (1-based count of steps done)
  double loss = 0;   // mean per-sample loss of the step
  double lr = 0;
  double grad_norm = 0;
  double seconds = 0;
};

class Trainer {
 public:
  // Fresh run: parameters as the task left them. With `resume` the checkpoint's model, optimizer
  // state and step replace them.
  Trainer(Task& task, const LoopOptions& o, const std::string& resume = "");

  StepRecord step();
  // Steps until `until` (or o.steps), with logging, evaluation and checkpoints as configured.
  std::vector<StepRecord> run(int64_t until = -1, const std::function<void(const StepRecord&)>& on_step = {});

  void save(const std::string& path, const std::string& config_json = "") const;
  int64_t steps_done() const { return step_; }
  double samples_per_second() const { return seconds_ > 0 ? double(samples_) / seconds_ : 0; }
  optim::AdamW& optimizer() { return *opt_; }
  // Dataset indices of micro-batch `micro` at step `step` (exposed for tests).
  std::vector<int64_t> batch_indices(int64_t step, int64_t micro) const;
  std::map<std::string, double> last_eval() const { return last_eval_; }
  std::string config_json;  // stored in every checkpoint's metadata

 private:
  Task& task_;
  LoopOptions o_;
  std::vector<Tensor> params_;
  std::unique_ptr<optim::AdamW> opt_;
  int64_t step_ = 0;
  int64_t samples_ = 0;
  double seconds_ = 0;
  std::map<std::string, double> last_eval_;
};

// Checkpoint entries: "model.<state_dict name>", "optim.<optimizer state name>", "train.step",
// "train.seed"; metadata "kind", "config".
void load_checkpoint_model(nn::ParamRegistry& reg, const std::string& path);

// Starts a run from pretrained weights (a .pth or safetensors the inference side loads, e.g. an
// official checkpoint or a fixture): every registered name must be present. The tensors are
// copied, so the optimizer never writes into a mapped file.
void init_from_weights(nn::ParamRegistry& reg, const std::string& path);

}  // namespace pup::train
