#include "train/skin_trainer.h"

#include <algorithm>
#include <numeric>

#include "core/error.h"
#include "core/pup.h"
#include "rig/metrics.h"
#include "rig/skin_input.h"

namespace pup::train {

namespace {
const char* kW = "train.skin";
}

nn::SkinningModelConfig skin_model_config(const FlatConfig& model) {
  nn::SkinningModelConfig c;
  c.michelangelo = nn::michelangelo_config_from_strings(sub_config(model, "michelangelo"), c.michelangelo);
  c.partfield = nn::partfield_config_from_strings(sub_config(model, "partfield"), c.partfield);
  c.net = nn::skinning_config_from_strings(sub_config(model, "net"), c.net);
  c.net.part_feature_dim = c.partfield.part_channels();
  PUP_CHECK(c.net.dim == c.michelangelo.width, kW, "net.dim: got ", c.net.dim, ", expected the encoder width ",
            c.michelangelo.width, " (the blocks attend to the shape tokens)");
  c.net.validate();
  c.michelangelo.validate();
  c.partfield.validate();
  return c;
}

SkinTrainOptions skin_train_options_from(const FlatConfig& c) {
  SkinTrainOptions o;
  o.augment = augment_options_from(sub_config(c, "augment"));
  o.num_query = config_int(c, "train.num_query", o.num_query);
  return o;
}

SkinExample skin_example(const PreparedSample& s, const AugmentedSample& a, int64_t max_joints, int64_t num_query,
                         Generator& gen) {
  const int64_t J = s.num_joints();
  PUP_CHECK(J <= max_joints, kW, s.name, ": ", J, " joints, more than the model's ", max_joints, " slots");
  rig::ReferenceObj obj;
  obj.vertices = a.vertices;
  std::vector<int64_t> tri = s.triangles.to_vector<int64_t>();
  for (size_t f = 0; f + 2 < tri.size(); f += 3)
    obj.faces.push_back({int32_t(tri[f]), int32_t(tri[f + 1]), int32_t(tri[f + 2])});
  rig::Skeleton sk = s.skeleton();
  for (int64_t j = 0; j < J; ++j)
    for (int k = 0; k < 3; ++k) sk.joints[size_t(j)][size_t(k)] = float(a.joints[size_t(j)][size_t(k)]);
  rig::SkinRig srig = rig::skin_rig_from_skeleton(sk);
  Tensor cloud = rig::reference_cloud_fp16(a.points, a.normals);
  const int64_t N = cloud.size(0);
  const int64_t Q = num_query > 0 ? std::min(num_query, N) : N;
  std::vector<int64_t> q(static_cast<size_t>(N));
  std::iota(q.begin(), q.end(), int64_t(0));
  if (Q < N) {
    q = randperm(N, gen).to_vector<int64_t>();
    q.resize(size_t(Q));
  }
  Tensor qi = from_vector<int64_t>(q, {Q});
  rig::SkinInputs in = rig::prepare_skin_inputs(obj, srig, cloud, qi, max_joints);
  SkinExample e;
  e.query_points_normal = in.query_points_normal;
  e.pc_w_norm = in.pc_w_norm;
  e.bone_coor = in.bone_coor;
  e.valid = in.valid_mask;
  e.graph_dist = in.graph_dist;
  e.num_joints = int32_t(J);
  // skin_rig_from_skeleton keeps the skeleton's joint order, so column j is joint j.
  std::vector<float> t(size_t(Q * max_joints), 0.f);
  const float* pw = s.point_weights.data<float>();
  for (int64_t i = 0; i < Q; ++i)
    for (int64_t j = 0; j < J; ++j) t[size_t(i * max_joints + j)] = pw[q[size_t(i)] * J + j];
  e.target = from_vector<float>(t, {Q, max_joints});
  return e;
}

Tensor skin_cross_entropy(const Tensor& weights, const Tensor& target) {
  PUP_CHECK(weights.shape() == target.shape() && weights.dim() == 3, kW, "weights ", weights.str(), " and target ",
            target.str(), ": expected the same [B, Q, M]");
  const int64_t B = target.size(0), Q = target.size(1), M = target.size(2);
  std::vector<float> t = target.contiguous().to_vector<float>();
  std::vector<float> inv(size_t(B), 0.f);
  for (int64_t b = 0; b < B; ++b) {
    int64_t rows = 0;
    for (int64_t i = 0; i < Q; ++i) {
      double s = 0;
      for (int64_t j = 0; j < M; ++j) s += t[size_t((b * Q + i) * M + j)];
      rows += s > 0;
    }
    inv[size_t(b)] = rows ? float(1.0 / double(rows)) : 0.f;
  }
  Tensor ll = mul(target, log(clamp_min(weights, 1e-12)));
  Tensor per = neg(sum(ll, {1, 2}));
  return mul(per, from_vector<float>(inv, {B}));
}

SkinTask::SkinTask(const Dataset& data, const nn::SkinningModelConfig& cfg, const SkinTrainOptions& o,
                   uint64_t init_seed, double init_std)
    : data_(data), o_(o), model_(std::make_unique<nn::SkinningModel>(cfg)) {
  for (int64_t i = 0; i < data.size(); ++i)
    PUP_CHECK(data[i].num_joints() <= cfg.net.max_joints, kW, data[i].name, ": ", data[i].num_joints(),
              " joints, more than the model's ", cfg.net.max_joints, " slots");
  init_parameters(model_->registry, init_seed, init_std);
}

std::vector<std::pair<std::string, Tensor>> SkinTask::trainable() {
  std::vector<std::pair<std::string, Tensor>> r;
  for (auto& [n, t] : model_->registry.named_parameters()) {
    if (n.compare(0, 12, "point_embed.") == 0 || n.compare(0, 14, "point_encoder.") == 0) {
      t.requires_grad_(false);
      continue;
    }
    r.push_back({n, t});
  }
  return r;
}

Tensor SkinTask::predict(const std::vector<SkinExample>& ex) const {
  std::vector<Tensor> qpn, pc, bone, valid, gd;
  for (const SkinExample& e : ex) {
    qpn.push_back(e.query_points_normal);
    pc.push_back(e.pc_w_norm);
    bone.push_back(e.bone_coor);
    valid.push_back(e.valid.to(DType::I64));
    gd.push_back(e.graph_dist);
  }
  Tensor q = stack(qpn, 0), part, ctx;
  {
    NoGrad ng;
    part = model_->point_embed.point_features(q);
    ctx = model_->point_encoder.encode(stack(pc, 0)).context();
  }
  return model_->net.forward(part, q, stack(bone, 0), ctx, nn::as_joint_mask(stack(valid, 0)), stack(gd, 0));
}

double SkinTask::accumulate(const std::vector<int64_t>& samples, const std::vector<uint64_t>& seeds, double,
                            double weight) {
  const int64_t B = int64_t(samples.size());
  const int64_t M = model_->config().net.max_joints;
  std::vector<SkinExample> ex(static_cast<size_t>(B));
  std::vector<std::string> errors(static_cast<size_t>(B));
#pragma omp parallel for schedule(dynamic, 1) if (B > 1)
  for (int64_t b = 0; b < B; ++b) {
    try {
      const PreparedSample& s = data_[samples[size_t(b)]];
      Generator g(seeds[size_t(b)]);
      AugmentedSample a = augment(s, o_.augment, g);
      ex[size_t(b)] = skin_example(s, a, M, o_.num_query, g);
    } catch (const std::exception& e) {
      errors[size_t(b)] = e.what();
    }
  }
  for (const std::string& e : errors) PUP_CHECK(e.empty(), kW, e);
  std::vector<Tensor> tg;
  for (const SkinExample& e : ex) tg.push_back(e.target);
  Tensor per = skin_cross_entropy(predict(ex), stack(tg, 0));
  Tensor total = sum(per);
  const double v = total.item();
  mul(total, weight).backward();
  return v;
}

std::map<std::string, double> SkinTask::evaluate() {
  NoGrad ng;
  const int64_t M = model_->config().net.max_joints;
  double p = 0, r = 0, l1 = 0, ul1 = 0, loss = 0;
  const int64_t N = data_.size();
  for (int64_t i = 0; i < N; ++i) {
    Generator g(0);
    AugmentedSample a = augment(data_[i], no_augmentation(), g);
    SkinExample e = skin_example(data_[i], a, M, o_.num_query, g);
    Tensor w = predict({e});
    loss += skin_cross_entropy(w, unsqueeze(e.target, 0)).item();
    const int64_t Q = e.target.size(0);
    const int32_t J = e.num_joints;
    std::vector<float> wv = w.contiguous().to_vector<float>(), tv = e.target.to_vector<float>();
    rig::SkinWeights pred{Q, J, std::vector<float>(size_t(Q * J))}, gt = pred, uni = pred;
    for (int64_t q = 0; q < Q; ++q)
      for (int32_t j = 0; j < J; ++j) {
        pred.at(q, j) = wv[size_t(q * M + j)];
        gt.at(q, j) = tv[size_t(q * M + j)];
        uni.at(q, j) = 1.f / float(J);
      }
    rig::SkinMetrics m = rig::skin_metrics_reference(pred, gt, 0.35f);
    p += m.precision;
    r += m.recall;
    l1 += m.l1;
    ul1 += rig::skin_metrics_reference(uni, gt, 0.35f).l1;
  }
  const double n = double(N);
  return {{"precision", p / n}, {"recall", r / n}, {"l1", l1 / n}, {"uniform_l1", ul1 / n}, {"loss", loss / n}};
}

}  // namespace pup::train
