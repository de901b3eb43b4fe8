#pragma once
// The whole SkinningNetStacked of a skin checkpoint: the skinning network (nn/skinning_net.h)
// plus its two frozen encoders, PartField under "point_embed.model.*" and Michelangelo under
// "point_encoder.model.*", in one registry whose names are exactly the checkpoint's.
//
//   part_features = PartField(query xyz)               [B,Np,part]
//   shape_context = Michelangelo(pc_w_norm).context()   [B,1+L,dim]  (head token, decoded latents)
//   weights       = SkinningNet(part_features, query, bone_coor, shape_context, valid, graph_dist)
#include <string>

#include "core/tensor.h"
#include "core/tensor_map.h"
#include "nn/michelangelo.h"
#include "nn/module.h"
#include "nn/partfield.h"
#include "nn/skinning_net.h"

namespace pup::nn {

// Defaults are the official full-size models (depth 1).
struct SkinningModelConfig {
  SkinningConfig net;
  PartFieldConfig partfield;
  MichelangeloConfig michelangelo;
};

// Each part's config from the checkpoint's shapes, starting from `base` for what shapes cannot
// tell (attention heads, eps, voxel resolutions, max_joints).
SkinningModelConfig skinning_model_config_from_weights(const TensorMap& checkpoint,
                                                       const SkinningModelConfig& base = {});

struct SkinningPrediction {
  Tensor weights;        // [B,Np,Nj] softmax over every joint slot
  Tensor part_features;  // [B,Np,part]
  Tensor shape_context;  // [B,1+L,dim]
};

// Not movable: the registry points into it. With shape_only the skinning network's and
// Michelangelo's slots are zero-stride placeholders (PartField allocates its own zeros).
class SkinningModel {
 public:
  explicit SkinningModel(const SkinningModelConfig& cfg = {}, bool shape_only = false);
  SkinningModel(const SkinningModel&) = delete;
  SkinningModel& operator=(const SkinningModel&) = delete;

  // Binds a checkpoint (pkg["model"] of the .pth, or the fixtures' weights): every name must be
  // registered and every registered name present, else one error lists them all.
  void load(const TensorMap& checkpoint);

  // Inference under NoGrad. query_points_normal [B,Np,6] (skinning frame), pc_w_norm [B,N,6],
  // bone_coor [B,Nj,6], valid [B,Nj] (bool or 0/1), graph_dist [B,Nj,Nj]; or all unbatched.
  SkinningPrediction predict(const Tensor& query_points_normal, const Tensor& pc_w_norm, const Tensor& bone_coor,
                             const Tensor& valid, const Tensor& graph_dist, SkinningTrace* trace = nullptr) const;

  const SkinningModelConfig& config() const { return cfg_; }

  ParamRegistry registry{"SkinningNetStacked"};
  SkinningNet net;
  MichelangeloEncoder point_encoder;
  PartField point_embed;

 private:
  SkinningModelConfig cfg_;
};

}  // namespace pup::nn
