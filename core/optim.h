#pragma once
// Optimizers and learning-rate schedules with PyTorch's semantics (torch 1.13 single-tensor code
// paths: the same operation order, hyper-parameters cast to the parameter dtype where torch casts
// them), so replayed reference optimisations follow the same trajectories.
//
// step() updates the parameter tensors in place: the tensors handed in share storage with the
// model, so the model sees every update. Parameters without a gradient are skipped, as in torch.
#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "core/tensor_map.h"

namespace pup::optim {

// Unset group values (lr, weight_decay) take the optimizer's defaults at construction.
inline constexpr double kUnset = std::numeric_limits<double>::quiet_NaN();

struct ParamGroup {
  std::vector<Tensor> params;
  double lr = kUnset;
  double weight_decay = kUnset;
  // The lr schedulers scale (torch's group['initial_lr']); set by the first scheduler attached.
  double initial_lr = kUnset;
};

// Per-parameter state, created at the parameter's first update. Undefined tensors are unused by
// the optimizer at hand (SGD has no exp_avg, Adam no momentum_buffer).
struct ParamState {
  int64_t step = 0;
  Tensor exp_avg, exp_avg_sq, momentum_buffer;
};

class Optimizer {
 public:
  virtual ~Optimizer() = default;
  Optimizer(const Optimizer&) = delete;
  Optimizer& operator=(const Optimizer&) = delete;

  // Drops every gradient (torch's zero_grad(set_to_none=True)).
  void zero_grad();
  // One update of every parameter that has a gradient; runs under NoGrad.
  void step();

  std::vector<ParamGroup>& param_groups() { return groups_; }
  const std::vector<ParamGroup>& param_groups() const { return groups_; }
  ParamState& state(size_t group, size_t index) { return state_.at(group).at(index); }
  const ParamState& state(size_t group, size_t index) const { return state_.at(group).at(index); }

  // Checkpointing, numbered like torch's optimizer state_dict (parameters counted across groups):
  // "state.<k>.step" (i64 0-d), "state.<k>.exp_avg" etc., "param_groups.<g>.lr" and
  // ".initial_lr" (f64 0-d). Loading checks every shape and restores exactly.
  std::vector<std::pair<std::string, Tensor>> state_tensors() const;
  void load_state_tensors(const TensorMap& m);

 protected:
  Optimizer(std::vector<ParamGroup> groups, double default_lr, double default_wd, const char* name);
  virtual void update(const ParamGroup& g, const Tensor& p, const Tensor& grad, ParamState& s) = 0;
  const char* name_;

 private:
  std::vector<ParamGroup> groups_;
  std::vector<std::vector<ParamState>> state_;
};

struct SGDOptions {
  double lr = 1e-3;
  double momentum = 0;
  double dampening = 0;
  double weight_decay = 0;  // L2: added to the gradient
  bool nesterov = false;
};

class SGD final : public Optimizer {
 public:
  SGD(std::vector<ParamGroup> groups, const SGDOptions& o = {});
  SGD(std::vector<Tensor> params, const SGDOptions& o = {}) : SGD(one_group(std::move(params)), o) {}

 private:
  static std::vector<ParamGroup> one_group(std::vector<Tensor> p) { return {ParamGroup{std::move(p)}}; }
  void update(const ParamGroup& g, const Tensor& p, const Tensor& grad, ParamState& s) override;
  SGDOptions o_;
};

struct AdamOptions {
  double lr = 1e-3;
  double beta1 = 0.9, beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0;  // Adam: L2 added to the gradient; AdamW: decoupled (default 1e-2 there)
};

class Adam : public Optimizer {
 public:
  Adam(std::vector<ParamGroup> groups, const AdamOptions& o = {});
  Adam(std::vector<Tensor> params, const AdamOptions& o = {}) : Adam(one_group(std::move(params)), o) {}

 protected:
  Adam(std::vector<ParamGroup> groups, const AdamOptions& o, bool decoupled);
  static std::vector<ParamGroup> one_group(std::vector<Tensor> p) { return {ParamGroup{std::move(p)}}; }

 private:
  void update(const ParamGroup& g, const Tensor& p, const Tensor& grad, ParamState& s) override;
  AdamOptions o_;
  bool decoupled_;
};

// torch.optim.AdamW: p *= 1 - lr*wd before the Adam update. Its torch default weight_decay is 1e-2.
inline AdamOptions adamw_defaults() {
  AdamOptions o;
  o.weight_decay = 1e-2;
  return o;
}
class AdamW final : public Adam {
 public:
  AdamW(std::vector<ParamGroup> groups, const AdamOptions& o = adamw_defaults()) : Adam(std::move(groups), o, true) {}
  AdamW(std::vector<Tensor> params, const AdamOptions& o = adamw_defaults())
      : Adam(one_group(std::move(params)), o, true) {}
};

// torch.nn.utils.clip_grad_norm_: the norm (p = norm_type, inf allowed) of all gradients together;
// when max_norm / (total + 1e-6) < 1 every gradient is scaled by it. Returns the pre-clip total.
// Parameters without a gradient are ignored; none at all gives 0.
double clip_grad_norm(const std::vector<Tensor>& params, double max_norm, double norm_type = 2.0);

// Schedulers set each group's lr from its initial_lr; constructing one applies step 0, and
// step() advances by one (call it after optimizer.step(), as torch does).
class LRScheduler {
 public:
  virtual ~LRScheduler() = default;
  void step();
  int64_t last_epoch() const { return epoch_; }
  std::vector<double> last_lr() const;
  // The lr of `group` at scheduler step `epoch`, from that group's initial lr.
  virtual double lr_at(int64_t epoch, size_t group, double initial_lr) const = 0;

 protected:
  explicit LRScheduler(Optimizer& opt) : opt_(&opt) {}
  void start();  // called by the derived constructor, once lr_at works

 private:
  void apply();
  Optimizer* opt_;
  int64_t epoch_ = 0;
};

// torch LambdaLR: lr = initial_lr * f(epoch), one function for all groups or one per group.
class LambdaLR final : public LRScheduler {
 public:
  using Fn = std::function<double(int64_t)>;
  LambdaLR(Optimizer& opt, Fn f);
  LambdaLR(Optimizer& opt, std::vector<Fn> per_group);
  double lr_at(int64_t epoch, size_t group, double initial_lr) const override;

 private:
  std::vector<Fn> fns_;
};

// torch CosineAnnealingLR in its closed form:
// eta_min + (initial_lr - eta_min) * (1 + cos(pi * epoch / t_max)) / 2.
class CosineAnnealingLR final : public LRScheduler {
 public:
  CosineAnnealingLR(Optimizer& opt, int64_t t_max, double eta_min = 0);
  double lr_at(int64_t epoch, size_t group, double initial_lr) const override;

 private:
  int64_t t_max_;
  double eta_min_;
};

// The animation optimiser's schedule (reference utils/misc.py warmup_then_decay): lr rises
// linearly from start_lr at step 0 to peak_lr at step warmup_steps, then falls linearly to end_lr
// at step total_steps, and stays there.
double warmup_then_decay(int64_t step, int64_t warmup_steps, int64_t total_steps, double start_lr,
                         double peak_lr, double end_lr);
// The same as a LambdaLR multiplier relative to base_lr (the reference uses base_lr = start_lr).
LambdaLR::Fn warmup_then_decay_lambda(double base_lr, int64_t warmup_steps, int64_t total_steps,
                                      double start_lr, double peak_lr, double end_lr);

}  // namespace pup::optim
