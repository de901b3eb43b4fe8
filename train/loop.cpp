#include "train/loop.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "core/pup.h"
#include "io/safetensors.h"
#include "io/weights.h"
#include "train/augment.h"

namespace fs = std::filesystem;

namespace pup::train {

namespace {
const char* kW = "train.loop";
constexpr double kPi = 3.14159265358979323846;
}  // namespace

LoopOptions loop_options_from(const FlatConfig& c, const LoopOptions& b) {
  LoopOptions o = b;
  o.steps = config_int(c, "steps", b.steps);
  o.batch_size = config_int(c, "batch_size", b.batch_size);
  o.accum = config_int(c, "accum", b.accum);
  o.lr = config_double(c, "lr", b.lr);
  o.min_lr = config_double(c, "min_lr", b.min_lr);
  o.warmup = config_int(c, "warmup", b.warmup);
  o.weight_decay = config_double(c, "weight_decay", b.weight_decay);
  o.beta1 = config_double(c, "beta1", b.beta1);
  o.beta2 = config_double(c, "beta2", b.beta2);
  o.eps = config_double(c, "eps", b.eps);
  o.clip = config_double(c, "clip", b.clip);
  o.eval_every = config_int(c, "eval_every", b.eval_every);
  o.ckpt_every = config_int(c, "ckpt_every", b.ckpt_every);
  o.log_every = config_int(c, "log_every", b.log_every);
  o.seed = uint64_t(config_int(c, "seed", int64_t(b.seed)));
  o.init_std = config_double(c, "init_std", b.init_std);
  PUP_CHECK(o.steps >= 1 && o.batch_size >= 1 && o.accum >= 1, kW, "steps, batch_size, accum: got ", o.steps, ", ",
            o.batch_size, ", ", o.accum, ", expected all >= 1");
  return o;
}

double lr_at(const LoopOptions& o, int64_t step) {
  if (o.warmup > 0 && step < o.warmup) return o.lr * double(step + 1) / double(o.warmup);
  const int64_t span = std::max<int64_t>(1, o.steps - 1 - o.warmup);
  const double u = std::clamp(double(step - o.warmup) / double(span), 0.0, 1.0);
  return o.min_lr + (o.lr - o.min_lr) * 0.5 * (1 + std::cos(kPi * u));
}

void init_parameters(nn::ParamRegistry& reg, uint64_t seed, double init_std) {
  int64_t k = 0;
  for (auto& [name, p] : reg.named_parameters()) {
    ++k;
    if (p.dim() < 2 || p.numel() == 0 || p.dtype() != DType::F32) continue;
    bool zero = true;
    {
      Tensor c = p.contiguous();
      const float* d = c.data<float>();
      for (int64_t i = 0; i < c.numel() && zero; ++i) zero = d[i] == 0.f;
    }
    if (!zero) continue;
    const double fan_in = double(p.numel()) / double(p.size(0));
    const double sd = init_std > 0 ? init_std : 1.0 / std::sqrt(std::max(1.0, fan_in));
    Generator g(seed * 1000003ull + uint64_t(k));
    Tensor v = normal(p.shape(), 0.0, sd, g);
    PUP_CHECK(p.is_contiguous(), kW, name, ": parameter not contiguous");
    copy_into(p, v);
  }
}

void load_checkpoint_model(nn::ParamRegistry& reg, const std::string& path) {
  io::SafetensorsFile f = io::read_safetensors(path, false);
  TensorMap m;
  for (const auto& [n, t] : f.tensors)
    if (n.compare(0, 6, "model.") == 0) m[n.substr(6)] = t;
  nn::BindOptions bo;
  bo.requires_grad = false;
  reg.bind(m, bo);
}

void init_from_weights(nn::ParamRegistry& reg, const std::string& path) {
  TensorMap w = io::load_weights(path);
  TensorMap owned;
  for (const auto& [n, t] : w) owned[n] = t.contiguous().clone();
  nn::BindOptions bo;
  bo.allow_unexpected = true;
  reg.bind(owned, bo);
}

Trainer::Trainer(Task& task, const LoopOptions& o, const std::string& resume) : task_(task), o_(o) {
  TensorMap optim_state;
  if (!resume.empty()) {
    load_checkpoint_model(task.registry(), resume);
    io::SafetensorsFile f = io::read_safetensors(resume, false);
    auto it = f.tensors.find("train.step");
    PUP_CHECK(it != f.tensors.end(), kW, resume, ": not a training checkpoint (no train.step)");
    step_ = int64_t(it->second.item());
    if (f.metadata.count("kind"))
      PUP_CHECK(f.metadata.at("kind") == task.kind(), kW, resume, ": checkpoint of a ", f.metadata.at("kind"),
                " run, expected ", task.kind());
    for (const auto& [n, t] : f.tensors)
      if (n.compare(0, 6, "optim.") == 0) optim_state[n.substr(6)] = t;
  }
  for (auto& [n, p] : task.trainable()) {
    p.requires_grad_(true);
    params_.push_back(p);
  }
  PUP_CHECK(!params_.empty(), kW, "no trainable parameter");
  optim::AdamOptions ao;
  ao.lr = o.lr;
  ao.beta1 = o.beta1;
  ao.beta2 = o.beta2;
  ao.eps = o.eps;
  ao.weight_decay = o.weight_decay;
  opt_ = std::make_unique<optim::AdamW>(params_, ao);
  if (!optim_state.empty()) opt_->load_state_tensors(optim_state);
}

std::vector<int64_t> Trainer::batch_indices(int64_t step, int64_t micro) const {
  const int64_t N = task_.num_samples();
  std::vector<int64_t> r;
  int64_t cached_epoch = -1;
  std::vector<int64_t> perm;
  for (int64_t b = 0; b < o_.batch_size; ++b) {
    const int64_t flat = (step * o_.accum + micro) * o_.batch_size + b;
    const int64_t epoch = flat / N;
    if (epoch != cached_epoch) {
      Generator g(sample_seed(o_.seed, -1 - epoch, 0, 0));
      perm = randperm(N, g).to_vector<int64_t>();
      cached_epoch = epoch;
    }
    r.push_back(perm[size_t(flat % N)]);
  }
  return r;
}

StepRecord Trainer::step() {
  auto t0 = std::chrono::steady_clock::now();
  const int64_t N = task_.num_samples();
  PUP_CHECK(N > 0, kW, "empty dataset");
  const double total_epochs = double(o_.steps * o_.accum * o_.batch_size) / double(N);
  const double weight = 1.0 / double(o_.batch_size * o_.accum);
  opt_->zero_grad();
  double loss = 0;
  for (int64_t m = 0; m < o_.accum; ++m) {
    std::vector<int64_t> idx = batch_indices(step_, m);
    std::vector<uint64_t> seeds;
    for (int64_t b = 0; b < o_.batch_size; ++b) seeds.push_back(sample_seed(o_.seed, step_, m, b));
    const double epoch = double((step_ * o_.accum + m) * o_.batch_size) / double(N);
    loss += task_.accumulate(idx, seeds, total_epochs > 0 ? epoch / total_epochs : 0, weight);
  }
  StepRecord r;
  r.lr = lr_at(o_, step_);
  for (auto& g : opt_->param_groups()) g.lr = r.lr;
  r.grad_norm = o_.clip > 0 ? optim::clip_grad_norm(params_, o_.clip) : 0;
  opt_->step();
  ++step_;
  r.step = step_;
  r.loss = loss * weight;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  samples_ += o_.batch_size * o_.accum;
  seconds_ += r.seconds;
  return r;
}

void Trainer::save(const std::string& path, const std::string& cfg) const {
  std::vector<std::pair<std::string, Tensor>> t;
  for (auto& [n, v] : task_.registry().state_dict()) t.push_back({"model." + n, v.detach()});
  for (auto& [n, v] : opt_->state_tensors()) t.push_back({"optim." + n, v});
  t.push_back({"train.step", scalar(double(step_), DType::I64)});
  t.push_back({"train.seed", scalar(double(o_.seed & 0x7fffffffffffffull), DType::I64)});
  io::write_safetensors(path, t, {{"kind", task_.kind()}, {"config", cfg.empty() ? config_json : cfg},
                                  {"format", "puppeteer-train-checkpoint-1"}});
}

std::vector<StepRecord> Trainer::run(int64_t until, const std::function<void(const StepRecord&)>& on_step) {
  if (until < 0) until = o_.steps;
  std::vector<StepRecord> out;
  std::ofstream log;
  if (!o_.run_dir.empty()) {
    fs::create_directories(o_.run_dir);
    log.open((fs::path(o_.run_dir) / "log.jsonl").string(), std::ios::app);
  }
  double window_loss = 0, window_s = 0;
  int64_t window_n = 0;
  auto evaluate = [&]() {
    last_eval_ = task_.evaluate();
    std::string line = "{\"step\":" + std::to_string(step_) + ",\"eval\":{";
    std::string text;
    bool first = true;
    for (auto& [k, v] : last_eval_) {
      char b[96];
      std::snprintf(b, sizeof b, "%s\"%s\":%.6g", first ? "" : ",", k.c_str(), v);
      line += b;
      std::snprintf(b, sizeof b, " %s %.4g", k.c_str(), v);
      text += b;
      first = false;
    }
    if (log) log << line << "}}\n" << std::flush;
    if (!o_.quiet) std::fprintf(stderr, "[train %s] eval step %lld:%s\n", task_.kind().c_str(), (long long)step_, text.c_str());
  };
  auto checkpoint = [&]() {
    if (o_.run_dir.empty()) return;
    char name[64];
    std::snprintf(name, sizeof name, "ckpt_%08lld.safetensors", (long long)step_);
    save((fs::path(o_.run_dir) / name).string());
    save((fs::path(o_.run_dir) / "last.safetensors").string());
  };
  while (step_ < until) {
    StepRecord r = step();
    out.push_back(r);
    if (on_step) on_step(r);
    window_loss += r.loss;
    window_s += r.seconds;
    ++window_n;
    if (log) {
      char b[200];
      std::snprintf(b, sizeof b, "{\"step\":%lld,\"loss\":%.8g,\"lr\":%.6g,\"grad_norm\":%.6g,\"seconds\":%.4g}\n",
                    (long long)r.step, r.loss, r.lr, r.grad_norm, r.seconds);
      log << b << std::flush;
    }
    if (!o_.quiet && o_.log_every > 0 && (r.step % o_.log_every == 0 || r.step == until)) {
      const double sps = window_s > 0 ? double(window_n * o_.batch_size * o_.accum) / window_s : 0;
      std::fprintf(stderr, "[train %s] step %lld/%lld loss %.5f lr %.3g |g| %.3g  %.3g samples/s\n",
                   task_.kind().c_str(), (long long)r.step, (long long)o_.steps, window_loss / double(window_n), r.lr,
                   r.grad_norm, sps);
      window_loss = window_s = 0;
      window_n = 0;
    }
    if (o_.eval_every > 0 && r.step % o_.eval_every == 0) evaluate();
    if (o_.ckpt_every > 0 && r.step % o_.ckpt_every == 0) checkpoint();
  }
  if (!out.empty() && o_.eval_every >= 0 && (o_.eval_every == 0 || step_ % o_.eval_every != 0)) evaluate();
  if (!out.empty() && o_.ckpt_every >= 0 && (o_.ckpt_every == 0 || step_ % o_.ckpt_every != 0)) checkpoint();
  return out;
}

}  // namespace pup::train
