#include "train/skeleton_trainer.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "core/error.h"
#include "core/pup.h"
#include "rig/metrics.h"
#include "rig/sampling.h"
#include "rig/skeleton_decode.h"

namespace pup::train {

namespace {
const char* kW = "train.skeleton";
}

nn::SkeletonGPTConfig skeleton_model_config(const FlatConfig& model) {
  nn::SkeletonGPTConfig c = nn::SkeletonGPTConfig::joint_token();
  c.encoder = nn::michelangelo_config_from_strings(sub_config(model, "michelangelo"), c.encoder);
  c.decoder = nn::SkeletonDecoderConfig::from_strings(sub_config(model, "decoder"), c.decoder);
  c.decoder.cond_length = c.encoder.num_queries();
  c.decoder.cond_dim = c.encoder.width;
  c.validate();
  return c;
}

SkeletonTrainOptions skeleton_train_options_from(const FlatConfig& c) {
  SkeletonTrainOptions o;
  o.augment = augment_options_from(sub_config(c, "augment"));
  o.freeze_encoder = config_bool(c, "train.freeze_encoder", o.freeze_encoder);
  o.permute = config_bool(c, "train.permute", o.permute);
  o.permute_hold = config_double(c, "train.permute_hold", o.permute_hold);
  o.permute_zero = config_double(c, "train.permute_zero", o.permute_zero);
  return o;
}

double permutation_probability(double progress, double hold, double zero) {
  if (progress <= hold) return 1;
  if (progress >= zero) return 0;
  return (zero - progress) / (zero - hold);
}

std::vector<int32_t> hierarchical_order(const std::vector<rig::Vec3d>& joints, const std::vector<int32_t>& parents,
                                        int64_t bins) {
  const int32_t J = int32_t(joints.size());
  PUP_CHECK(parents.size() == joints.size(), kW, "parents: got ", parents.size(), ", expected ", J);
  std::vector<int32_t> depth(size_t(J), -1);
  for (int32_t j = 0; j < J; ++j) {
    int32_t d = 0, p = parents[size_t(j)];
    while (p >= 0) {
      ++d;
      PUP_CHECK(d <= J, kW, "parent cycle at joint ", j);
      p = parents[size_t(p)];
    }
    depth[size_t(j)] = d;
  }
  std::vector<std::array<int64_t, 3>> q(static_cast<size_t>(J));
  for (int32_t j = 0; j < J; ++j)
    for (int k = 0; k < 3; ++k) q[size_t(j)][size_t(k)] = rig::value_from_coord(float(joints[size_t(j)][size_t(k)]), bins);
  std::vector<int32_t> order(static_cast<size_t>(J));
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int32_t a, int32_t b) {
    if (depth[size_t(a)] != depth[size_t(b)]) return depth[size_t(a)] < depth[size_t(b)];
    for (int k : {2, 1, 0})
      if (q[size_t(a)][size_t(k)] != q[size_t(b)][size_t(k)]) return q[size_t(a)][size_t(k)] < q[size_t(b)][size_t(k)];
    return false;
  });
  return order;
}

TokenSequence joint_token_sequence(const std::vector<rig::Vec3d>& joints, const std::vector<int32_t>& parents,
                                   const std::vector<int32_t>& order, const std::vector<int32_t>& canonical,
                                   const nn::SkeletonDecoderConfig& cfg) {
  const int64_t J = int64_t(joints.size());
  PUP_CHECK(cfg.tokens_per_group == 4, kW, "tokens_per_group: got ", cfg.tokens_per_group,
            ", expected 4 (only joint tokens train here)");
  PUP_CHECK(J >= 1 && J <= cfg.max_groups, kW, "joints: got ", J, ", expected 1 to ", cfg.max_groups,
            " (the decoder's max_groups)");
  PUP_CHECK(int64_t(order.size()) == J && int64_t(canonical.size()) == J, kW, "order sizes: got ", order.size(),
            " and ", canonical.size(), ", expected ", J);
  std::vector<int64_t> pos(size_t(J), -1), rank(size_t(J), -1);
  for (int64_t i = 0; i < J; ++i) {
    pos[size_t(order[size_t(i)])] = i;
    rank[size_t(canonical[size_t(i)])] = i;
  }
  TokenSequence s;
  s.ids.push_back(cfg.bos_id);
  s.tape_rows.push_back(-1);
  for (int64_t i = 0; i < J; ++i) {
    const int32_t j = order[size_t(i)];
    const int32_t p = parents[size_t(j)];
    const int64_t pv = p < 0 ? 0 : pos[size_t(p)] + 1;
    PUP_CHECK(pv < cfg.n_discrete, kW, "parent value ", pv, " does not fit ", cfg.n_discrete, " bins");
    const int64_t row = rank[size_t(j)] < cfg.max_groups - 1 && cfg.indicators ? rank[size_t(j)] + 1 : -1;
    for (int k = 0; k < 3; ++k)
      s.ids.push_back(rig::value_from_coord(float(joints[size_t(j)][size_t(k)]), cfg.n_discrete) + rig::kTokenValueOffset);
    s.ids.push_back(pv + rig::kTokenValueOffset);
    for (int k = 0; k < 4; ++k) s.tape_rows.push_back(row);
  }
  s.ids.push_back(cfg.eos_id);
  return s;
}

SkeletonInput skeleton_input(const AugmentedSample& a, const std::vector<int32_t>& parents) {
  const size_t K = a.points.size();
  std::vector<rig::Vec3d> pts(K);
  for (size_t i = 0; i < K; ++i)
    for (int k = 0; k < 3; ++k) pts[i][size_t(k)] = rig::round_to_f16(a.points[i][size_t(k)]);
  rig::Affine to_cloud = rig::unit_cube_f16(pts, 0.9995);
  rig::Vec3d lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
  for (const auto& p : pts)
    for (int k = 0; k < 3; ++k) {
      lo[size_t(k)] = std::min(lo[size_t(k)], p[size_t(k)]);
      hi[size_t(k)] = std::max(hi[size_t(k)], p[size_t(k)]);
    }
  rig::Vec3d c;
  double side = 0;
  for (int k = 0; k < 3; ++k) {
    c[size_t(k)] = (lo[size_t(k)] + hi[size_t(k)]) / 2;
    side = std::max(side, hi[size_t(k)] - lo[size_t(k)]);
  }
  side += 1e-5;
  SkeletonInput in;
  in.parents = parents;
  for (const auto& j : a.joints) {
    rig::Vec3d q = to_cloud.apply(j);
    for (int k = 0; k < 3; ++k) q[size_t(k)] = std::clamp((q[size_t(k)] - c[size_t(k)]) / side, -0.5, 0.5);
    in.joints.push_back(q);
  }
  std::vector<float> v(K * 6);
  for (size_t i = 0; i < K; ++i)
    for (int k = 0; k < 3; ++k) {
      v[6 * i + size_t(k)] = float(pts[i][size_t(k)]);
      v[6 * i + 3 + size_t(k)] = float(rig::round_to_f16(a.normals[i][size_t(k)]));
    }
  in.pc = from_vector<float>(v, {int64_t(K), 6});
  return in;
}

Tensor teacher_forced_logits(const nn::SkeletonDecoder& dec, const Tensor& prefix, const Tensor& fed,
                             const Tensor& tape_rows) {
  const nn::SkeletonDecoderConfig& cfg = dec.config();
  const int64_t P = prefix.size(1), T = fed.size(1);
  Tensor h_pre = dec.prefix_inputs(prefix);
  Tensor h_tok = dec.token_inputs(fed, 1, false);
  if (cfg.indicators) {
    const int64_t H = cfg.hidden_size;
    // Row 0 of the table is the "no indicator" zero row, so -1 maps onto it.
    Tensor table = concat({zeros({1, H}), squeeze(dec.target_aware_pos_embed, 0)}, 0);
    std::vector<int64_t> rows = tape_rows.to_vector<int64_t>();
    for (int64_t& r : rows) r += 1;
    h_tok = add(h_tok, embedding(table, from_vector<int64_t>(rows, tape_rows.shape())));
  }
  Tensor logits = dec.logits(dec.run_layers(concat({h_pre, h_tok}, 1)));
  return narrow(logits, 1, P - 1, T + 1);
}

SkeletonTask::SkeletonTask(const Dataset& data, const nn::SkeletonGPTConfig& cfg, const SkeletonTrainOptions& o,
                           uint64_t init_seed, double init_std)
    : data_(data), o_(o), model_(std::make_unique<nn::SkeletonGPT>(cfg)) {
  PUP_CHECK(cfg.decoder.tokens_per_group == 4, kW, "only the joint-token model trains here");
  for (int64_t i = 0; i < data.size(); ++i)
    PUP_CHECK(data[i].num_joints() <= cfg.decoder.max_groups, kW, data[i].name, ": ", data[i].num_joints(),
              " joints, more than the decoder's ", cfg.decoder.max_groups);
  init_parameters(model_->registry, init_seed, init_std);
}

std::vector<std::pair<std::string, Tensor>> SkeletonTask::trainable() {
  std::vector<std::pair<std::string, Tensor>> r;
  for (auto& [n, t] : model_->registry.named_parameters()) {
    const bool enc = n.compare(0, 14, "point_encoder.") == 0;
    // The occupancy head and shape_projection are stored in checkpoints but no forward uses them.
    const bool unused = n.find(".geo_decoder.") != std::string::npos || n.find("shape_projection") != std::string::npos;
    if ((enc && o_.freeze_encoder) || unused) {
      t.requires_grad_(false);
      continue;
    }
    r.push_back({n, t});
  }
  return r;
}

Tensor SkeletonTask::prefix(const Tensor& pcs, bool grad) const {
  const nn::MichelangeloEncoder& e = model_->encoder;
  if (!grad || o_.freeze_encoder) {
    nn::MichelangeloOutput out = e.encode(pcs);
    return model_->decoder.prefix_embeds(out.shape_embed, out.latents);
  }
  Tensor tok = e.encode_tokens(pcs);
  Tensor shape = select(tok, 1, 0);
  Tensor lat = e.to_shape_latents(narrow(tok, 1, 1, tok.size(1) - 1));
  return model_->decoder.prefix_embeds(shape, lat);
}

double SkeletonTask::loss_of(const std::vector<SkeletonInput>& in, const std::vector<TokenSequence>& seq,
                             double weight, bool backward) const {
  const int64_t B = int64_t(in.size());
  std::vector<Tensor> pcs;
  int64_t T = 0;
  for (int64_t b = 0; b < B; ++b) {
    pcs.push_back(in[size_t(b)].pc);
    T = std::max<int64_t>(T, int64_t(seq[size_t(b)].ids.size()) - 1);
  }
  const nn::SkeletonDecoderConfig& cfg = model_->decoder.config();
  std::vector<int64_t> fed(size_t(B * T), cfg.pad_id), rows(size_t(B * T), -1), tgt(size_t(B * (T + 1)), 0);
  std::vector<float> w(size_t(B * (T + 1)), 0.f);
  for (int64_t b = 0; b < B; ++b) {
    const TokenSequence& s = seq[size_t(b)];
    const int64_t n = int64_t(s.ids.size());
    for (int64_t t = 0; t + 1 < n; ++t) {
      fed[size_t(b * T + t)] = s.ids[size_t(t)];
      rows[size_t(b * T + t)] = s.tape_rows[size_t(t)];
    }
    for (int64_t t = 0; t < n; ++t) {
      tgt[size_t(b * (T + 1) + t)] = s.ids[size_t(t)];
      w[size_t(b * (T + 1) + t)] = float(1.0 / double(n));
    }
  }
  std::unique_ptr<NoGrad> ng;
  if (!backward) ng = std::make_unique<NoGrad>();
  Tensor pre = prefix(stack(pcs, 0), backward);
  Tensor logits = teacher_forced_logits(model_->decoder, pre, from_vector<int64_t>(fed, {B, T}),
                                        from_vector<int64_t>(rows, {B, T}));
  const int64_t V = logits.size(2);
  Tensor ce = cross_entropy(reshape(logits, {B * (T + 1), V}), from_vector<int64_t>(tgt, {B * (T + 1)}),
                            Reduction::None);
  // Each sample's loss is its mean token cross-entropy.
  Tensor per = sum(mul(ce, from_vector<float>(w, {B * (T + 1)})));
  const double value = per.item();
  if (backward) mul(per, weight).backward();
  return value;
}

double SkeletonTask::accumulate(const std::vector<int64_t>& samples, const std::vector<uint64_t>& seeds,
                                double progress, double weight) {
  const int64_t B = int64_t(samples.size());
  std::vector<SkeletonInput> in(static_cast<size_t>(B));
  std::vector<TokenSequence> seq(static_cast<size_t>(B));
  const double r = o_.permute ? permutation_probability(progress, o_.permute_hold, o_.permute_zero) : 0;
  const nn::SkeletonDecoderConfig& cfg = model_->decoder.config();
  std::vector<std::string> errors(static_cast<size_t>(B));
#pragma omp parallel for schedule(dynamic, 1) if (B > 1)
  for (int64_t b = 0; b < B; ++b) {
    try {
      const PreparedSample& s = data_[samples[size_t(b)]];
      Generator g(seeds[size_t(b)]);
      AugmentedSample a = augment(s, o_.augment, g);
      std::vector<int64_t> p64 = s.parents.to_vector<int64_t>();
      std::vector<int32_t> par(p64.begin(), p64.end());
      in[size_t(b)] = skeleton_input(a, par);
      std::vector<int32_t> canon = hierarchical_order(in[size_t(b)].joints, par, cfg.n_discrete);
      std::vector<int32_t> order = canon;
      const double u = g.uniform01(g.advance(1));
      if (u < r) {
        std::vector<int64_t> perm = randperm(int64_t(canon.size()), g).to_vector<int64_t>();
        for (size_t i = 0; i < perm.size(); ++i) order[i] = canon[size_t(perm[i])];
      }
      seq[size_t(b)] = joint_token_sequence(in[size_t(b)].joints, par, order, canon, cfg);
    } catch (const std::exception& e) {
      errors[size_t(b)] = e.what();
    }
  }
  for (const std::string& e : errors) PUP_CHECK(e.empty(), kW, e);
  return loss_of(in, seq, weight, true);
}

double SkeletonTask::canonical_loss(const std::vector<int64_t>& samples) const {
  std::vector<SkeletonInput> in;
  std::vector<TokenSequence> seq;
  const nn::SkeletonDecoderConfig& cfg = model_->decoder.config();
  for (int64_t i : samples) {
    Generator g(0);
    AugmentedSample a = augment(data_[i], no_augmentation(), g);
    std::vector<int64_t> p64 = data_[i].parents.to_vector<int64_t>();
    std::vector<int32_t> par(p64.begin(), p64.end());
    in.push_back(skeleton_input(a, par));
    std::vector<int32_t> canon = hierarchical_order(in.back().joints, par, cfg.n_discrete);
    seq.push_back(joint_token_sequence(in.back().joints, par, canon, canon, cfg));
  }
  return loss_of(in, seq, 1, false);
}

SkeletonEvalResult SkeletonTask::evaluate_sample(int64_t i) const {
  NoGrad ng;
  const nn::SkeletonDecoderConfig& cfg = model_->decoder.config();
  Generator g(0);
  AugmentedSample a = augment(data_[i], no_augmentation(), g);
  std::vector<int64_t> p64 = data_[i].parents.to_vector<int64_t>();
  std::vector<int32_t> par(p64.begin(), p64.end());
  SkeletonInput in = skeleton_input(a, par);
  std::vector<int32_t> canon = hierarchical_order(in.joints, par, cfg.n_discrete);
  SkeletonEvalResult r;
  r.target = joint_token_sequence(in.joints, par, canon, canon, cfg).ids;
  Tensor pre = squeeze(prefix(unsqueeze(in.pc, 0), false), 0);
  rig::DecodeOptions d;
  d.mode = rig::DecodeMode::Greedy;
  d.max_new_tokens = std::min<int64_t>(cfg.generate_length(), int64_t(r.target.size()) + 8);
  r.generated = rig::decode_skeleton_tokens(model_->decoder, pre.contiguous(), d).tokens;
  int64_t hit = 0;
  for (size_t t = 0; t < r.target.size(); ++t) hit += t < r.generated.size() && r.generated[t] == r.target[t];
  r.token_accuracy = double(hit) / double(r.target.size());

  rig::PostprocessOptions post;
  post.generate_length = cfg.generate_length();
  post.bins = cfg.n_discrete;
  rig::SkeletonPostprocess sp = rig::postprocess_tokens(r.generated, post);
  r.valid = sp.valid;
  if (!sp.valid) return r;
  // The ground truth as the decoder sees it: the binned coordinates of the Joint frame.
  rig::JointGraph gt;
  for (const auto& j : in.joints) {
    rig::Vec3 v;
    for (int k = 0; k < 3; ++k) v[size_t(k)] = rig::coord_from_value(rig::value_from_coord(float(j[size_t(k)]), cfg.n_discrete), cfg.n_discrete);
    gt.joints.push_back(v);
  }
  for (size_t j = 0; j < par.size(); ++j) {
    if (par[j] >= 0) gt.bones.push_back({par[j], int32_t(j)});
    else gt.root = int32_t(j);
  }
  rig::SkeletonEval ev = rig::evaluate_skeleton(sp.unique, gt);
  if (ev.metrics.valid) {
    r.cd_j2j = ev.metrics.cd_j2j;
    r.cd_j2b = ev.metrics.cd_j2b;
    r.cd_b2b = ev.metrics.cd_b2b;
  } else {
    r.valid = false;
  }
  return r;
}

std::map<std::string, double> SkeletonTask::evaluate() {
  double j2j = 0, acc = 0, valid = 0;
  const int64_t N = data_.size();
  for (int64_t i = 0; i < N; ++i) {
    SkeletonEvalResult r = evaluate_sample(i);
    acc += r.token_accuracy;
    valid += r.valid;
    j2j += r.valid ? r.cd_j2j : 1.0;  // an invalid skeleton counts as the whole unit cube off
  }
  std::vector<int64_t> all(static_cast<size_t>(N));
  std::iota(all.begin(), all.end(), int64_t(0));
  return {{"cd_j2j", j2j / double(N)}, {"token_acc", acc / double(N)}, {"valid", valid / double(N)},
          {"loss", canonical_loss(all)}};
}

}  // namespace pup::train
