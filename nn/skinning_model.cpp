#include "nn/skinning_model.h"

#include "core/autograd.h"
#include "core/error.h"
#include "core/ops/view.h"

namespace pup::nn {

SkinningModelConfig skinning_model_config_from_weights(const TensorMap& w, const SkinningModelConfig& base) {
  SkinningModelConfig c = base;
  c.net = skinning_config_from_weights(w, base.net);
  c.partfield = partfield_config_from_weights(w, "point_embed", base.partfield);
  c.michelangelo = michelangelo_config_from_weights(w, "point_encoder", base.michelangelo);
  return c;
}

SkinningModel::SkinningModel(const SkinningModelConfig& cfg, bool shape_only) : cfg_(cfg) {
  const char* kW = "SkinningModel";
  PUP_CHECK(cfg.michelangelo.width == cfg.net.dim, kW, "Michelangelo width: got ", cfg.michelangelo.width,
            ", expected the skinning dim ", cfg.net.dim, " (its tokens are the blocks' context as they are)");
  PUP_CHECK(cfg.partfield.part_channels() == cfg.net.part_feature_dim, kW, "PartField part channels: got ",
            cfg.partfield.part_channels(), ", expected proj.0's in_features ", cfg.net.part_feature_dim);
  net.declare(registry.scope(""), cfg.net, shape_only);
  point_encoder.declare(registry.scope("point_encoder"), cfg.michelangelo, shape_only);
  point_embed.declare(registry.scope("point_embed"), cfg.partfield);
}

void SkinningModel::load(const TensorMap& checkpoint) { registry.bind(checkpoint); }

SkinningPrediction SkinningModel::predict(const Tensor& query_points_normal, const Tensor& pc_w_norm,
                                          const Tensor& bone_coor, const Tensor& valid, const Tensor& graph_dist,
                                          SkinningTrace* trace) const {
  const char* kW = "SkinningModel::predict";
  for (const Tensor* t : {&query_points_normal, &pc_w_norm, &bone_coor, &valid, &graph_dist})
    PUP_CHECK(t->defined(), kW, "every input must be defined");
  NoGrad ng;
  const bool unbatched = query_points_normal.dim() == 2;
  auto b = [&](const Tensor& t) { return unbatched ? unsqueeze(t, 0) : t; };
  SkinningPrediction p;
  p.part_features = point_embed.point_features(b(query_points_normal));
  p.shape_context = point_encoder.encode(b(pc_w_norm)).context();
  p.weights = net.forward(p.part_features, b(query_points_normal), b(bone_coor), p.shape_context, b(valid),
                          b(graph_dist), trace);
  if (unbatched) {
    p.weights = squeeze(p.weights, 0);
    p.part_features = squeeze(p.part_features, 0);
    p.shape_context = squeeze(p.shape_context, 0);
  }
  return p;
}

}  // namespace pup::nn
