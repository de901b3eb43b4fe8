#include "core/optim.h"

#include <set>

#include "core/autograd.h"
#include "core/dispatch.h"
#include "core/error.h"

namespace pup::optim {

namespace {

// Element-wise updates write disjoint elements, so threading them cannot change a bit.
constexpr int64_t kParallelMin = int64_t(1) << 15;

void check_param(const Tensor& p, const char* where) {
  PUP_CHECK(p.defined(), where, "undefined parameter");
  PUP_CHECK(is_compute_float(p.dtype()), where, "parameter dtype: got ", dtype_name(p.dtype()),
            ", expected f32 or f64");
  PUP_CHECK(p.is_leaf(), where, "cannot optimize a non-leaf tensor ", p.str());
  PUP_CHECK(p.is_contiguous(), where, "parameter ", p.str(), " is not contiguous (in-place updates need it)");
}

Tensor grad_of(const Tensor& p, const char* where) {
  Tensor g = p.grad();
  if (!g.defined()) return g;
  PUP_CHECK(g.shape() == p.shape() && g.dtype() == p.dtype(), where, "gradient: got ", g.str(),
            ", expected ", p.str());
  return g.contiguous();
}

std::string key(size_t k, const char* field) { return "state." + std::to_string(k) + "." + field; }

}  // namespace

Optimizer::Optimizer(std::vector<ParamGroup> groups, double default_lr, double default_wd, const char* name)
    : name_(name), groups_(std::move(groups)) {
  std::set<TensorImpl*> seen;
  for (auto& g : groups_) {
    if (std::isnan(g.lr)) g.lr = default_lr;
    if (std::isnan(g.weight_decay)) g.weight_decay = default_wd;
    PUP_CHECK(g.lr >= 0, name_, "lr: got ", g.lr, ", expected >= 0");
    PUP_CHECK(g.weight_decay >= 0, name_, "weight_decay: got ", g.weight_decay, ", expected >= 0");
    for (const Tensor& p : g.params) {
      check_param(p, name_);
      PUP_CHECK(seen.insert(p.impl()).second, name_, "a parameter ", p.str(),
                " appears more than once across the parameter groups");
    }
    state_.emplace_back(g.params.size());
  }
}

void Optimizer::zero_grad() {
  for (auto& g : groups_)
    for (auto& p : g.params) p.zero_grad();
}

void Optimizer::step() {
  NoGrad ng;
  for (size_t gi = 0; gi < groups_.size(); ++gi) {
    const ParamGroup& g = groups_[gi];
    for (size_t i = 0; i < g.params.size(); ++i) {
      Tensor grad = grad_of(g.params[i], name_);
      if (!grad.defined()) continue;
      check_param(g.params[i], name_);  // a rebound or reshaped parameter would update garbage
      update(g, g.params[i], grad, state_[gi][i]);
    }
  }
}

std::vector<std::pair<std::string, Tensor>> Optimizer::state_tensors() const {
  std::vector<std::pair<std::string, Tensor>> r;
  size_t k = 0;
  for (size_t gi = 0; gi < groups_.size(); ++gi) {
    r.emplace_back("param_groups." + std::to_string(gi) + ".lr", scalar(groups_[gi].lr, DType::F64));
    r.emplace_back("param_groups." + std::to_string(gi) + ".initial_lr",
                   scalar(groups_[gi].initial_lr, DType::F64));
    for (size_t i = 0; i < groups_[gi].params.size(); ++i, ++k) {
      const ParamState& s = state_[gi][i];
      if (s.step == 0) continue;
      Tensor st = scalar(0, DType::I64);
      st.data<int64_t>()[0] = s.step;
      r.emplace_back(key(k, "step"), st);
      if (s.exp_avg.defined()) r.emplace_back(key(k, "exp_avg"), s.exp_avg);
      if (s.exp_avg_sq.defined()) r.emplace_back(key(k, "exp_avg_sq"), s.exp_avg_sq);
      if (s.momentum_buffer.defined()) r.emplace_back(key(k, "momentum_buffer"), s.momentum_buffer);
    }
  }
  return r;
}

void Optimizer::load_state_tensors(const TensorMap& m) {
  const std::string where = std::string(name_) + "::load_state_tensors";
  auto get = [&](const std::string& n) -> const Tensor* {
    auto it = m.find(n);
    return it == m.end() ? nullptr : &it->second;
  };
  // Everything is checked before anything is assigned.
  std::vector<std::vector<ParamState>> next(state_.size());
  std::vector<std::pair<double, double>> lrs;
  size_t k = 0;
  for (size_t gi = 0; gi < groups_.size(); ++gi) {
    const std::string gp = "param_groups." + std::to_string(gi);
    const Tensor* lr = get(gp + ".lr");
    const Tensor* ilr = get(gp + ".initial_lr");
    PUP_CHECK(lr && ilr && lr->numel() == 1 && ilr->numel() == 1, where, "missing or malformed ", gp,
              ".lr / .initial_lr");
    lrs.emplace_back(lr->item(), ilr->item());
    for (size_t i = 0; i < groups_[gi].params.size(); ++i, ++k) {
      const Tensor& p = groups_[gi].params[i];
      ParamState s;
      if (const Tensor* st = get(key(k, "step"))) {
        PUP_CHECK(st->dtype() == DType::I64 && st->numel() == 1, where, key(k, "step"), ": got ",
                  st->str(), ", expected i64[]");
        s.step = st->data<int64_t>()[0];
        for (auto [field, slot] : {std::pair<const char*, Tensor*>{"exp_avg", &s.exp_avg},
                                   {"exp_avg_sq", &s.exp_avg_sq},
                                   {"momentum_buffer", &s.momentum_buffer}}) {
          const Tensor* t = get(key(k, field));
          if (!t) continue;
          PUP_CHECK(t->shape() == p.shape() && t->dtype() == p.dtype(), where, key(k, field), ": got ",
                    t->str(), ", expected ", p.str());
          *slot = t->clone();  // own memory: the state is updated in place
        }
      }
      next[gi].push_back(std::move(s));
    }
  }
  state_ = std::move(next);
  for (size_t gi = 0; gi < groups_.size(); ++gi) {
    groups_[gi].lr = lrs[gi].first;
    groups_[gi].initial_lr = lrs[gi].second;
  }
}

// ---- SGD ----

SGD::SGD(std::vector<ParamGroup> groups, const SGDOptions& o)
    : Optimizer(std::move(groups), o.lr, o.weight_decay, "SGD"), o_(o) {
  PUP_CHECK(o.momentum >= 0, "SGD", "momentum: got ", o.momentum, ", expected >= 0");
  PUP_CHECK(!o.nesterov || (o.momentum > 0 && o.dampening == 0), "SGD",
            "nesterov needs momentum > 0 and dampening 0: got momentum ", o.momentum, ", dampening ",
            o.dampening);
}

void SGD::update(const ParamGroup& g, const Tensor& p, const Tensor& grad, ParamState& s) {
  const bool first = s.momentum_buffer.defined() == false;
  if (o_.momentum != 0 && first) s.momentum_buffer = zeros_like(p);
  ++s.step;
  dispatch_float(p.dtype(), "SGD", [&](auto tag) {
    using T = decltype(tag);
    T* x = p.data<T>();
    const T* gr = grad.data<T>();
    T* buf = o_.momentum != 0 ? s.momentum_buffer.data<T>() : nullptr;
    const T wd = T(g.weight_decay), mom = T(o_.momentum), damp1 = T(1 - o_.dampening), neg_lr = T(-g.lr);
    const bool use_wd = g.weight_decay != 0, nesterov = o_.nesterov;
    const int64_t n = p.numel();
#pragma omp parallel for if (n >= kParallelMin)
    for (int64_t i = 0; i < n; ++i) {
      T d = gr[i];
      if (use_wd) d = d + wd * x[i];
      if (buf) {
        // torch starts the buffer as a copy of the first (decayed) gradient, undamped.
        buf[i] = first ? d : buf[i] * mom + damp1 * d;
        d = nesterov ? d + mom * buf[i] : buf[i];
      }
      x[i] = x[i] + neg_lr * d;
    }
  });
}

// ---- Adam / AdamW ----

Adam::Adam(std::vector<ParamGroup> groups, const AdamOptions& o) : Adam(std::move(groups), o, false) {}

Adam::Adam(std::vector<ParamGroup> groups, const AdamOptions& o, bool decoupled)
    : Optimizer(std::move(groups), o.lr, o.weight_decay, decoupled ? "AdamW" : "Adam"), o_(o),
      decoupled_(decoupled) {
  PUP_CHECK(o.beta1 >= 0 && o.beta1 < 1, name_, "beta1: got ", o.beta1, ", expected in [0, 1)");
  PUP_CHECK(o.beta2 >= 0 && o.beta2 < 1, name_, "beta2: got ", o.beta2, ", expected in [0, 1)");
  PUP_CHECK(o.eps >= 0, name_, "eps: got ", o.eps, ", expected >= 0");
}

void Adam::update(const ParamGroup& g, const Tensor& p, const Tensor& grad, ParamState& s) {
  if (!s.exp_avg.defined()) {
    s.exp_avg = zeros_like(p);
    s.exp_avg_sq = zeros_like(p);
  }
  ++s.step;
  // Scalars in double as torch computes them in Python, then cast where torch casts them.
  const double bc1 = 1 - std::pow(o_.beta1, double(s.step));
  const double bc2 = 1 - std::pow(o_.beta2, double(s.step));
  const double step_size = g.lr / bc1;
  const double bc2_sqrt = std::sqrt(bc2);
  dispatch_float(p.dtype(), name_, [&](auto tag) {
    using T = decltype(tag);
    T* x = p.data<T>();
    const T* gr = grad.data<T>();
    T* m = s.exp_avg.data<T>();
    T* v = s.exp_avg_sq.data<T>();
    const T b1 = T(o_.beta1), b2 = T(o_.beta2), one_m_b1 = T(1 - o_.beta1), one_m_b2 = T(1 - o_.beta2);
    const T eps = T(o_.eps), neg_step = T(-step_size), bc2s = T(bc2_sqrt);
    const T l2 = decoupled_ ? T(0) : T(g.weight_decay);
    const T decay = T(1 - g.lr * g.weight_decay);
    const bool use_l2 = !decoupled_ && g.weight_decay != 0;
    const bool use_decay = decoupled_ && g.weight_decay != 0;
    const int64_t n = p.numel();
#pragma omp parallel for if (n >= kParallelMin)
    for (int64_t i = 0; i < n; ++i) {
      T gi = gr[i];
      if (use_l2) gi = gi + l2 * x[i];
      if (use_decay) x[i] = x[i] * decay;
      m[i] = m[i] * b1 + one_m_b1 * gi;
      v[i] = v[i] * b2 + one_m_b2 * gi * gi;
      T denom = std::sqrt(v[i]) / bc2s + eps;
      x[i] = x[i] + neg_step * m[i] / denom;
    }
  });
}

// ---- clipping ----

double clip_grad_norm(const std::vector<Tensor>& params, double max_norm, double norm_type) {
  const char* where = "clip_grad_norm";
  PUP_CHECK(norm_type > 0, where, "norm_type: got ", norm_type, ", expected > 0 or inf");
  std::vector<Tensor> grads;
  for (const Tensor& p : params) {
    if (!p.defined() || !p.grad().defined()) continue;
    Tensor g = p.grad();
    PUP_CHECK(g.is_contiguous(), where, "gradient ", g.str(), " is not contiguous");
    PUP_CHECK(is_compute_float(g.dtype()), where, "gradient dtype: got ", dtype_name(g.dtype()));
    grads.push_back(g);
  }
  if (grads.empty()) return 0;
  DType dt = grads[0].dtype();
  const bool inf = std::isinf(norm_type);
  // torch: the norm of the per-tensor norms, each rounded to the gradient dtype. The sums run in
  // double in a fixed order, so the result does not depend on threads.
  double total = 0;
  for (const Tensor& g : grads) {
    double acc = dispatch_float(g.dtype(), where, [&](auto tag) {
      using T = decltype(tag);
      const T* d = g.data<T>();
      double a = 0;
      for (int64_t i = 0, n = g.numel(); i < n; ++i) {
        double v = std::abs(double(d[i]));
        a = inf ? std::max(a, v) : a + std::pow(v, norm_type);
      }
      return a;
    });
    double tn = inf ? acc : std::pow(acc, 1 / norm_type);
    tn = dt == DType::F32 ? double(float(tn)) : tn;
    total = inf ? std::max(total, tn) : total + std::pow(tn, norm_type);
  }
  if (!inf) total = std::pow(total, 1 / norm_type);
  if (dt == DType::F32) total = double(float(total));
  for (const Tensor& g : grads) {
    dispatch_float(g.dtype(), where, [&](auto tag) {
      using T = decltype(tag);
      const T coef = T(max_norm) / (T(total) + T(1e-6));
      if (!(coef < T(1))) return;  // torch multiplies by clamp(coef, max=1): 1 changes nothing
      T* d = g.data<T>();
      for (int64_t i = 0, n = g.numel(); i < n; ++i) d[i] = d[i] * coef;
    });
  }
  return total;
}

// ---- schedules ----

void LRScheduler::start() {
  for (auto& g : opt_->param_groups())
    if (std::isnan(g.initial_lr)) g.initial_lr = g.lr;
  epoch_ = 0;
  apply();
}

void LRScheduler::step() {
  ++epoch_;
  apply();
}

void LRScheduler::apply() {
  auto& gs = opt_->param_groups();
  for (size_t i = 0; i < gs.size(); ++i) gs[i].lr = lr_at(epoch_, i, gs[i].initial_lr);
}

std::vector<double> LRScheduler::last_lr() const {
  std::vector<double> r;
  for (const auto& g : opt_->param_groups()) r.push_back(g.lr);
  return r;
}

LambdaLR::LambdaLR(Optimizer& opt, Fn f) : LambdaLR(opt, std::vector<Fn>(opt.param_groups().size(), f)) {}

LambdaLR::LambdaLR(Optimizer& opt, std::vector<Fn> per_group) : LRScheduler(opt), fns_(std::move(per_group)) {
  PUP_CHECK(fns_.size() == opt.param_groups().size(), "LambdaLR", "functions: got ", fns_.size(),
            ", expected one per parameter group (", opt.param_groups().size(), ")");
  for (const auto& f : fns_) PUP_CHECK(bool(f), "LambdaLR", "empty multiplier function");
  start();
}

double LambdaLR::lr_at(int64_t epoch, size_t group, double initial_lr) const {
  return initial_lr * fns_.at(group)(epoch);
}

CosineAnnealingLR::CosineAnnealingLR(Optimizer& opt, int64_t t_max, double eta_min)
    : LRScheduler(opt), t_max_(t_max), eta_min_(eta_min) {
  PUP_CHECK(t_max > 0, "CosineAnnealingLR", "t_max: got ", t_max, ", expected > 0");
  start();
}

double CosineAnnealingLR::lr_at(int64_t epoch, size_t, double initial_lr) const {
  return eta_min_ + (initial_lr - eta_min_) * (1 + std::cos(M_PI * double(epoch) / double(t_max_))) / 2;
}

double warmup_then_decay(int64_t step, int64_t warmup_steps, int64_t total_steps, double start_lr,
                         double peak_lr, double end_lr) {
  PUP_CHECK(warmup_steps >= 0 && total_steps >= warmup_steps, "warmup_then_decay",
            "steps: got warmup ", warmup_steps, ", total ", total_steps, ", expected 0 <= warmup <= total");
  if (step < warmup_steps) return start_lr + (peak_lr - start_lr) * double(step) / double(warmup_steps);
  if (step >= total_steps) return total_steps == warmup_steps ? peak_lr : end_lr;
  return peak_lr - (peak_lr - end_lr) * double(step - warmup_steps) / double(total_steps - warmup_steps);
}

LambdaLR::Fn warmup_then_decay_lambda(double base_lr, int64_t warmup_steps, int64_t total_steps,
                                      double start_lr, double peak_lr, double end_lr) {
  PUP_CHECK(base_lr > 0, "warmup_then_decay_lambda", "base_lr: got ", base_lr, ", expected > 0");
  warmup_then_decay(0, warmup_steps, total_steps, start_lr, peak_lr, end_lr);  // validates
  return [=](int64_t step) {
    return warmup_then_decay(step, warmup_steps, total_steps, start_lr, peak_lr, end_lr) / base_lr;
  };
}

}  // namespace pup::optim
