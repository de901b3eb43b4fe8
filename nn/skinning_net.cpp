#include "nn/skinning_net.h"

#include <cmath>
#include <numbers>

#include "core/autograd.h"
#include "core/error.h"
#include "core/ops/attention.h"
#include "core/ops/elementwise.h"
#include "core/ops/index.h"
#include "core/ops/linalg.h"
#include "core/ops/nn.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"
#include "nn/config_values.h"

namespace pup::nn {

namespace {

// A tensor of `shape` reading one zero (all strides 0): a slot placeholder costing no memory.
Tensor placeholder(const Shape& shape) { return expand(zeros(Shape(shape.size(), 1)), shape); }

void declare_linear(Linear& l, const ParamScope& s, int64_t in, int64_t out, bool bias, bool shape_only) {
  if (shape_only) {
    l.weight = placeholder({out, in});
    if (bias) l.bias = placeholder({out});
  }
  l.declare(s, in, out, bias);
}

void declare_ln(LayerNorm& l, const ParamScope& s, int64_t dim, double eps, bool shape_only) {
  if (shape_only) {
    l.weight = placeholder({dim});
    l.bias = placeholder({dim});
  }
  l.declare(s, dim, eps);
  if (shape_only) l.weight = placeholder({dim});  // declare() would fill ones
}

const Tensor& need(const TensorMap& w, const std::string& name, int64_t rank) {
  auto it = w.find(name);
  PUP_CHECK(it != w.end() && it->second.defined(), "skinning_config_from_weights", "missing tensor '",
            name, "'");
  PUP_CHECK(it->second.dim() == rank, "skinning_config_from_weights", "'", name, "' rank: got ",
            it->second.str(), ", expected ", rank, " axes");
  return it->second;
}

// 'b n (h d) -> b h n d'
Tensor split_heads(const Tensor& x, int64_t heads) {
  const int64_t B = x.size(0), L = x.size(1), HD = x.size(2);
  return permute(reshape(x, {B, L, heads, HD / heads}), {0, 2, 1, 3});
}

Tensor merge_heads(const Tensor& x) {
  const int64_t B = x.size(0), H = x.size(1), L = x.size(2), D = x.size(3);
  return reshape(permute(x, {0, 2, 1, 3}), {B, L, H * D});
}

}  // namespace

// ---------------------------------------------------------------- config

void SkinningConfig::validate() const {
  const char* w = "SkinningConfig";
  PUP_CHECK(dim > 0, w, "dim: got ", dim, ", expected > 0");
  PUP_CHECK(heads > 0, w, "heads: got ", heads, ", expected > 0");
  PUP_CHECK(dim_head > 0, w, "dim_head: got ", dim_head, ", expected > 0");
  PUP_CHECK(ff_mult > 0, w, "ff_mult: got ", ff_mult, ", expected > 0");
  PUP_CHECK(depth >= 1, w, "depth: got ", depth, ", expected >= 1");
  PUP_CHECK(max_joints >= 1, w, "max_joints: got ", max_joints, ", expected >= 1");
  PUP_CHECK(point_embed_hidden > 0 && point_embed_hidden % 12 == 0, w, "point_embed_hidden: got ",
            point_embed_hidden, ", expected a positive multiple of 12 (sin and cos of 6 axes)");
  PUP_CHECK(part_feature_dim > 0, w, "part_feature_dim: got ", part_feature_dim, ", expected > 0");
  PUP_CHECK(!use_taja || taja_bins >= 1, w, "taja_bins: got ", taja_bins, ", expected >= 1");
  PUP_CHECK(!use_taja || rel_pos_dim > 0, w, "rel_pos_dim: got ", rel_pos_dim, ", expected > 0");
}

SkinningConfig skinning_config_from_strings(const std::map<std::string, std::string>& kv,
                                            const SkinningConfig& base) {
  SkinningConfig c = base;
  auto get = [&](const char* k, int64_t* dst) {
    auto it = kv.find(k);
    if (it != kv.end()) *dst = config_int("skinning_config_from_strings", k, it->second);
  };
  get("dim", &c.dim);
  get("heads", &c.heads);
  get("dim_head", &c.dim_head);
  get("ff_mult", &c.ff_mult);
  get("depth", &c.depth);
  get("max_joints", &c.max_joints);
  get("taja_bins", &c.taja_bins);
  get("point_embed_hidden_dim", &c.point_embed_hidden);
  get("part_feature_dim", &c.part_feature_dim);
  get("proj_in_features", &c.part_feature_dim);
  c.rel_pos_dim = c.dim / 4;
  get("rel_pos_embedding_dim", &c.rel_pos_dim);
  if (auto it = kv.find("use_TAJA"); it != kv.end()) c.use_taja = config_bool("skinning_config_from_strings", "use_TAJA", it->second);
  c.validate();
  return c;
}

SkinningConfig skinning_config_from_weights(const TensorMap& w, const SkinningConfig& base) {
  const char* where = "skinning_config_from_weights";
  SkinningConfig c = base;
  const Tensor& mlp = need(w, "skeleton_condition.mlp.weight", 2);
  const Tensor& basis = need(w, "skeleton_condition.basis", 2);
  c.dim = mlp.size(0);
  PUP_CHECK(basis.size(0) == 6 && basis.size(1) % 6 == 0, where, "'skeleton_condition.basis': got ",
            basis.str(), ", expected [6, 6 F]");
  c.point_embed_hidden = 2 * basis.size(1);
  PUP_CHECK(mlp.size(1) == c.point_embed_hidden + 6, where, "'skeleton_condition.mlp.weight': got ",
            mlp.str(), ", expected in_features ", c.point_embed_hidden + 6, " for the basis ", basis.str());
  c.part_feature_dim = need(w, "proj.0.weight", 2).size(1);
  c.depth = 0;
  while (w.count(str("blocks.", c.depth, ".ff_j.norm.weight"))) ++c.depth;
  PUP_CHECK(c.depth >= 1, where, "no 'blocks.0.*' tensors");
  c.use_taja = w.count("blocks.0.rel_pos_embedding.weight") > 0;
  if (c.use_taja) {
    const Tensor& emb = need(w, "blocks.0.rel_pos_embedding.weight", 2);
    const Tensor& proj = need(w, "blocks.0.rel_pos_proj.weight", 2);
    c.taja_bins = emb.size(0);
    c.rel_pos_dim = emb.size(1);
    c.heads = proj.size(0);
  }
  const Tensor& q = need(w, "blocks.0.self_attn_j.fn.to_q.weight", 2);
  PUP_CHECK(q.size(0) % c.heads == 0, where, "'blocks.0.self_attn_j.fn.to_q.weight': got ", q.str(),
            ", expected rows divisible by heads = ", c.heads);
  c.dim_head = q.size(0) / c.heads;
  const Tensor& net2 = need(w, "blocks.0.ff_j.fn.net.2.weight", 2);
  PUP_CHECK(net2.size(1) % c.dim == 0, where, "'blocks.0.ff_j.fn.net.2.weight': got ", net2.str(),
            ", expected in_features a multiple of dim = ", c.dim);
  c.ff_mult = net2.size(1) / c.dim;
  c.validate();
  return c;
}

// ---------------------------------------------------------------- layers

Tensor PointEmbed::reference_basis(int64_t hidden) {
  PUP_CHECK(hidden > 0 && hidden % 12 == 0, "PointEmbed", "hidden_dim: got ", hidden,
            ", expected a positive multiple of 12");
  const int64_t F = hidden / 12;
  std::vector<float> b(size_t(6 * 6 * F), 0.0f);
  for (int64_t i = 0; i < 6; ++i)
    for (int64_t k = 0; k < F; ++k)  // torch: pow(2, arange).float() * np.pi, in f32
      b[size_t(i * 6 * F + i * F + k)] = float(std::ldexp(1.0f, int(k))) * float(std::numbers::pi);
  return from_vector<float>(b, {6, 6 * F});
}

void PointEmbed::declare(const ParamScope& s, int64_t hidden, int64_t dim, bool shape_only) {
  basis = shape_only ? placeholder({6, hidden / 2}) : reference_basis(hidden);
  s.buffer("basis", &basis, {6, hidden / 2});
  declare_linear(mlp, s.scope("mlp"), hidden + 6, dim, true, shape_only);
}

Tensor PointEmbed::operator()(const Tensor& x) const {
  PUP_CHECK(x.dim() >= 1 && x.size(-1) == 6, "PointEmbed", "input shape: got ", shape_str(x.shape()),
            ", expected [..., 6]");
  Tensor b = basis.dtype() == x.dtype() ? basis : basis.to(x.dtype());
  Tensor proj = matmul(x, b);
  return mlp(concat({sin(proj), cos(proj), x}, -1));
}

void SkinAttention::declare(const ParamScope& s, const SkinningConfig& cfg, bool shape_only) {
  heads = cfg.heads;
  dim_head = cfg.dim_head;
  const int64_t inner = cfg.inner_dim();
  ParamScope fn = s.scope("fn");
  declare_linear(to_q, fn.scope("to_q"), cfg.dim, inner, false, shape_only);
  declare_linear(to_kv, fn.scope("to_kv"), cfg.dim, 2 * inner, false, shape_only);
  declare_linear(to_out, fn.scope("to_out"), inner, cfg.dim, true, shape_only);
  declare_ln(norm, s.scope("norm"), cfg.dim, cfg.layer_norm_eps, shape_only);
  declare_ln(norm_context, s.scope("norm_context"), cfg.dim, cfg.layer_norm_eps, shape_only);
}

Tensor SkinAttention::operator()(const Tensor& x, const Tensor& context, const Tensor& query_mask,
                                 const Tensor& key_mask, const Tensor& bias) const {
  Tensor q = split_heads(to_q(norm(x)), heads);
  std::vector<Tensor> kv = chunk(to_kv(norm_context(context)), 2, -1);
  Tensor k = split_heads(kv[0], heads), v = split_heads(kv[1], heads);
  Tensor b = bias.defined() ? permute(bias, {0, 3, 1, 2}) : Tensor();
  Tensor o = attention(q, k, v, b, key_mask, Tensor(), false, 1.0 / std::sqrt(double(dim_head)));
  if (query_mask.defined()) {
    PUP_CHECK(query_mask.dtype() == DType::Bool && query_mask.dim() == 2 && query_mask.size(1) == x.size(1),
              "SkinAttention", "query_mask: got ", query_mask.str(), ", expected bool [B|1, ", x.size(1), "]");
    // The reference's -FLT_MAX row: equal scores, so the mean of every value.
    Tensor uniform = mean(v, {2}, true);
    Tensor m = reshape(query_mask, {query_mask.size(0), 1, query_mask.size(1), 1});
    o = where(m, o, uniform);
  }
  return to_out(merge_heads(o));
}

void SkinFeedForward::declare(const ParamScope& s, const SkinningConfig& cfg, bool shape_only) {
  ParamScope net = s.scope("fn").scope("net");
  declare_linear(net0, net.scope("0"), cfg.dim, 2 * cfg.ff_mult * cfg.dim, true, shape_only);
  declare_linear(net2, net.scope("2"), cfg.ff_mult * cfg.dim, cfg.dim, true, shape_only);
  declare_ln(norm, s.scope("norm"), cfg.dim, cfg.layer_norm_eps, shape_only);
}

Tensor SkinFeedForward::operator()(const Tensor& x) const {
  std::vector<Tensor> ag = chunk(net0(norm(x)), 2, -1);  // GEGLU: value half first, gate second
  return net2(mul(ag[0], gelu(ag[1])));
}

void SkinningBlock::declare(const ParamScope& s, const SkinningConfig& cfg, bool shape_only) {
  use_taja = cfg.use_taja;
  taja_bins = cfg.taja_bins;
  if (use_taja) {
    rel_pos_scale = shape_only ? placeholder({1}) : full({1}, cfg.rel_pos_scale_init);
    s.param("rel_pos_scale", &rel_pos_scale, {1});
  }
  self_attn_j.declare(s.scope("self_attn_j"), cfg, shape_only);
  ff_j.declare(s.scope("ff_j"), cfg, shape_only);
  cross_attn_ps.declare(s.scope("cross_attn_ps"), cfg, shape_only);
  ff_ps.declare(s.scope("ff_ps"), cfg, shape_only);
  cross_attn_js.declare(s.scope("cross_attn_js"), cfg, shape_only);
  ff_js.declare(s.scope("ff_js"), cfg, shape_only);
  cross_attn_jp.declare(s.scope("cross_attn_jp"), cfg, shape_only);
  ff_jp.declare(s.scope("ff_jp"), cfg, shape_only);
  cross_attn_pj.declare(s.scope("cross_attn_pj"), cfg, shape_only);
  ff_pj.declare(s.scope("ff_pj"), cfg, shape_only);
  if (use_taja) {
    if (shape_only) rel_pos_embedding.weight = placeholder({cfg.taja_bins, cfg.rel_pos_dim});
    rel_pos_embedding.declare(s.scope("rel_pos_embedding"), cfg.taja_bins, cfg.rel_pos_dim);
    declare_linear(rel_pos_proj, s.scope("rel_pos_proj"), cfg.rel_pos_dim, cfg.heads, true, shape_only);
  }
}

Tensor SkinningBlock::taja_bias(const Tensor& valid, const Tensor& graph_dist) const {
  const char* kW = "SkinningBlock::taja_bias";
  PUP_CHECK(valid.dim() == 2 && valid.dtype() == DType::Bool, kW, "valid mask: got ", valid.str(),
            ", expected bool [B, Nj]");
  const int64_t B = valid.size(0), J = valid.size(1);
  PUP_CHECK(graph_dist.dim() == 3 && graph_dist.size(0) == B && graph_dist.size(1) == J &&
                graph_dist.size(2) == J,
            kW, "graph_dist: got ", graph_dist.str(), ", expected [", B, ", ", J, ", ", J, "]");
  std::vector<uint8_t> v = valid.to_vector<uint8_t>();
  std::vector<double> d = graph_dist.to_vector<double>();
  std::vector<int64_t> bins(size_t(B * J * J), 0);
  std::vector<uint8_t> both(size_t(B * J * J), 0);
  const double top = double(taja_bins - 1);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t i = 0; i < J; ++i)
      for (int64_t j = 0; j < J; ++j) {
        size_t e = size_t((b * J + i) * J + j);
        both[e] = v[size_t(b * J + i)] && v[size_t(b * J + j)];
        if (!both[e]) continue;  // torch.where(mask, dist, 0): padding's 999 never reaches a bin
        PUP_CHECK(!std::isnan(d[e]), kW, "graph_dist[", b, "][", i, "][", j, "]: got NaN, expected a hop count or inf");
        bins[e] = int64_t(std::min(std::max(d[e], 0.0), top));  // clamp, then .long() truncates
      }
  Tensor idx = from_vector<int64_t>(bins, {B, J, J});
  Tensor m = from_vector<uint8_t>(both, {B, J, J, 1}, DType::Bool);
  Tensor enc = mul(rel_pos_proj(rel_pos_embedding(idx)), rel_pos_scale);
  return where(m, enc, zeros({}, enc.dtype()));
}

std::pair<Tensor, Tensor> SkinningBlock::operator()(const Tensor& point, const Tensor& joint,
                                                    const Tensor& shape, const Tensor& valid,
                                                    const Tensor& graph_dist, SkinBlockTrace* tr) const {
  Tensor bias = use_taja ? taja_bias(valid, graph_dist) : Tensor();

  Tensor a_j = self_attn_j(joint, joint, Tensor(), valid, bias);
  Tensor j1 = add(a_j, joint);
  Tensor f_j = ff_j(j1);
  Tensor joint_enhance = add(f_j, j1);

  Tensor a_ps = cross_attn_ps(point, shape);
  Tensor p1 = add(a_ps, point);
  Tensor f_ps = ff_ps(p1);
  Tensor point_context = add(f_ps, p1);

  Tensor a_js = cross_attn_js(joint_enhance, shape, valid);
  Tensor j2 = add(a_js, joint_enhance);
  Tensor f_js = ff_js(j2);
  Tensor joint_context = add(f_js, j2);

  Tensor a_jp = cross_attn_jp(joint_context, point_context, valid);
  Tensor j3 = add(a_jp, joint_context);
  Tensor f_jp = ff_jp(j3);
  Tensor joint_refine = add(f_jp, j3);

  Tensor a_pj = cross_attn_pj(point_context, joint_refine, Tensor(), valid);
  Tensor p2 = add(a_pj, point_context);
  Tensor f_pj = ff_pj(p2);
  Tensor point_final = add(f_pj, p2);

  if (tr) {
    *tr = SkinBlockTrace{bias,  a_j,  f_j,  joint_enhance, a_ps, f_ps, point_context, a_js,
                         f_js,  joint_context, a_jp, f_jp, joint_refine, a_pj, f_pj, point_final};
  }
  return {point_final, joint_refine};
}

Tensor skinning_cosine(const Tensor& point, const Tensor& joint) {
  auto unit = [](const Tensor& x) { return div(x, clamp_min(norm(x, 2, {-1}, true), 1e-12)); };
  return matmul(unit(point), transpose(unit(joint), -1, -2));
}

Tensor skinning_softmax(const Tensor& cos, const Tensor& alpha) {
  return softmax(mul(cos, add(abs(alpha), 1e-9)), -1);
}

Tensor as_joint_mask(const Tensor& valid) {
  PUP_CHECK(valid.defined(), "as_joint_mask", "valid mask: got an undefined tensor");
  if (valid.dtype() == DType::Bool) return valid;
  return ne(valid, zeros({}, valid.dtype()));
}

// ---------------------------------------------------------------- network

void SkinningNet::declare(const ParamScope& s, const SkinningConfig& cfg, bool shape_only) {
  cfg.validate();
  cfg_ = cfg;
  scale = shape_only ? placeholder({}) : scalar(cfg.scale_init);
  s.param("scale", &scale, {});
  skeleton_condition.declare(s.scope("skeleton_condition"), cfg.point_embed_hidden, cfg.dim, shape_only);
  point_embed_pe.declare(s.scope("point_embed_pe"), cfg.point_embed_hidden, cfg.dim, shape_only);
  declare_linear(proj0, s.scope("proj.0"), cfg.part_feature_dim, cfg.dim, true, shape_only);
  declare_linear(proj2, s.scope("proj.2"), cfg.dim, cfg.dim, true, shape_only);
  blocks = std::vector<SkinningBlock>(size_t(cfg.depth));  // allocated before registering
  for (int64_t b = 0; b < cfg.depth; ++b) blocks[size_t(b)].declare(s.scope(str("blocks.", b)), cfg, shape_only);
}

Tensor SkinningNet::point_tokens(const Tensor& part_features, const Tensor& query_points_normal,
                                 SkinningTrace* trace) const {
  Tensor pr = proj2(silu(proj0(part_features)));
  Tensor pe = point_embed_pe(query_points_normal);
  if (trace) {
    trace->proj_out = pr;
    trace->point_pe_out = pe;
  }
  return add(pr, pe);
}

Tensor SkinningNet::joint_tokens(const Tensor& bone_coor) const { return skeleton_condition(bone_coor); }

Tensor SkinningNet::forward(const Tensor& part_features, const Tensor& query_points_normal,
                            const Tensor& bone_coor, const Tensor& shape_context, const Tensor& valid_in,
                            const Tensor& graph_dist, SkinningTrace* trace) const {
  const char* where = "SkinningNet::forward";
  for (const Tensor* t : {&part_features, &query_points_normal, &bone_coor, &shape_context, &valid_in, &graph_dist})
    PUP_CHECK(t->defined(), where, "every input must be defined");
  const bool unbatched = part_features.dim() == 2;
  auto batch = [&](const Tensor& t, int64_t rank) {
    PUP_CHECK(t.dim() == rank + (unbatched ? 0 : 1), where, "input ", t.str(), ": expected ",
              rank + (unbatched ? 0 : 1), " axes like the other inputs (",
              unbatched ? "unbatched" : "batched", ")");
    return unbatched ? unsqueeze(t, 0) : t;
  };
  Tensor pf = batch(part_features, 2), q = batch(query_points_normal, 2), bc = batch(bone_coor, 2);
  Tensor sc = batch(shape_context, 2), valid = batch(as_joint_mask(valid_in), 1), gd = batch(graph_dist, 2);
  const int64_t B = pf.size(0), Np = pf.size(1), Nj = bc.size(1);
  PUP_CHECK(pf.size(2) == cfg_.part_feature_dim, where, "part_features: got ", pf.str(),
            ", expected [B, Np, ", cfg_.part_feature_dim, "]");
  PUP_CHECK(q.size(0) == B && q.size(1) == Np && q.size(2) == 6, where, "query_points_normal: got ",
            q.str(), ", expected [", B, ", ", Np, ", 6]");
  PUP_CHECK(bc.size(0) == B && bc.size(2) == 6, where, "bone_coor: got ", bc.str(), ", expected [", B, ", Nj, 6]");
  PUP_CHECK(sc.size(0) == B && sc.size(2) == cfg_.dim, where, "shape_context: got ", sc.str(),
            ", expected [", B, ", Ns, ", cfg_.dim, "]");
  PUP_CHECK(valid.size(0) == B && valid.size(1) == Nj, where, "valid mask: got ", shape_str(valid.shape()),
            ", expected [", B, ", ", Nj, "]");

  Tensor P = point_tokens(pf, q, trace);
  Tensor J = joint_tokens(bc);
  if (trace) {
    trace->joint_embed = J;
    trace->blocks.assign(blocks.size(), SkinBlockTrace{});
  }
  for (size_t b = 0; b < blocks.size(); ++b) {
    auto pj = blocks[b](P, J, sc, valid, gd, trace ? &trace->blocks[b] : nullptr);
    P = pj.first;
    J = pj.second;
  }
  Tensor cos = skinning_cosine(P, J);
  Tensor w = skinning_softmax(cos, scale);
  if (trace) {
    trace->cos_scores = cos;
    trace->weights = w;
  }
  return unbatched ? squeeze(w, 0) : w;
}

}  // namespace pup::nn
