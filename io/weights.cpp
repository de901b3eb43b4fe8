#include "io/weights.h"

#include <cstdio>
#include <cstring>
#include <numeric>

#include "core/error.h"
#include "io/pth.h"
#include "io/safetensors.h"
#include "nn/skeleton_gpt.h"
#include "nn/skinning_model.h"

namespace pup::io {

namespace {

bool looks_like_pth(const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "rb");
  PUP_CHECK(f != nullptr, "load_weights", "'", path, "': cannot open the file");
  unsigned char head[8] = {0};
  size_t n = std::fread(head, 1, sizeof head, f);
  std::fclose(f);
  bool zip = n >= 4 && head[0] == 'P' && head[1] == 'K' && head[2] == 3 && head[3] == 4;
  bool pickle = n >= 2 && head[0] == 0x80 && head[1] >= 2 && head[1] <= 5;  // legacy: PROTO opcode
  return zip || pickle;
}

bool has(const TensorMap& w, const std::string& name) { return w.count(name) > 0; }

std::string detect(const TensorMap& w, const std::string& file) {
  if (has(w, "transformer.model.decoder.embed_tokens.weight")) {
    auto it = w.find("transformer.model.decoder.token_embed_positions.weight");
    PUP_CHECK(it != w.end(), file, "a skeleton checkpoint without token_embed_positions");
    bool bone = it->second.size(0) - 3 == 6;
    if (!bone) return "skeleton-joint";
    return has(w, "target_aware_pos_embed") ? "skeleton-bone" : "magicarticulate";
  }
  if (has(w, "blocks.0.self_attn_j.fn.to_q.weight") || has(w, "point_embed_pe.basis"))
    return has(w, "blocks.1.self_attn_j.fn.to_q.weight") ? "skin-depth2" : "skin-depth1";
  fail(file, "not a checkpoint of any model we run (no skeleton decoder or skinning network names); "
             "pass --variant to check against one anyway");
}

int64_t elements(const nn::ParamRegistry& reg) {
  int64_t n = 0;
  for (const auto& [name, t] : reg.state_dict()) n += t.numel();
  return n;
}

}  // namespace

TensorMap load_weights(const std::string& path) {
  if (looks_like_pth(path)) {
    // Every storage's CRC once, by read() so the pages land in the shared page cache and not in
    // this process (see io/pth.h); the tensors themselves are views of the file mapping.
    PthOptions o;
    o.verify_crc = true;
    return load_pth(path, o).tensors;
  }
  return read_safetensors(path).tensors;
}

std::vector<std::string> model_variants() {
  return {"skeleton-joint", "skeleton-bone", "magicarticulate", "skin-depth1", "skin-depth2"};
}

ModelCheck check_model_weights(const TensorMap& weights, const std::string& variant_in,
                               const std::string& file) {
  std::string variant = variant_in == "auto" ? detect(weights, file) : variant_in;
  ModelCheck r;
  r.variant = variant;
  r.metadata["puppeteer.variant"] = variant;
  try {
    if (variant == "skeleton-joint" || variant == "skeleton-bone" || variant == "magicarticulate") {
      nn::SkeletonGPTConfig base = variant == "skeleton-joint"  ? nn::SkeletonGPTConfig::joint_token()
                                   : variant == "skeleton-bone" ? nn::SkeletonGPTConfig::bone_token()
                                                                : nn::SkeletonGPTConfig::magicarticulate();
      // Head counts leave no trace in the shapes; for a reduced checkpoint keep them dividing the
      // widths so the names and shapes can be checked (they do not change either).
      auto width_of = [&](const char* name, int64_t axis) {
        auto it = weights.find(name);
        return it == weights.end() ? int64_t(0) : it->second.size(axis);
      };
      if (int64_t w = width_of("point_encoder.model.shape_model.encoder.query", 1); w > 0)
        base.encoder.heads = std::gcd(base.encoder.heads, w);
      if (int64_t h = width_of("transformer.model.decoder.embed_tokens.weight", 1); h > 0)
        base.decoder.num_heads = std::gcd(base.decoder.num_heads, h);
      nn::SkeletonGPTConfig cfg = nn::SkeletonGPTConfig::from_weights(weights, base);
      nn::SkeletonGPT model(cfg, true);
      model.registry.bind(weights);
      const auto& d = cfg.decoder;
      r.metadata["puppeteer.hidden_size"] = std::to_string(d.hidden_size);
      r.metadata["puppeteer.num_hidden_layers"] = std::to_string(d.num_layers);
      r.metadata["puppeteer.ffn_dim"] = std::to_string(d.ffn_dim);
      r.metadata["puppeteer.n_discrete_size"] = std::to_string(d.n_discrete);
      r.metadata["puppeteer.bone_per_token"] = std::to_string(d.tokens_per_group);
      r.metadata["puppeteer.max_groups"] = std::to_string(d.max_groups);
      r.metadata["puppeteer.seq_shuffle"] = d.indicators ? "true" : "false";
      r.metadata["puppeteer.cond_length"] = std::to_string(d.cond_length);
      r.metadata["puppeteer.cond_dim"] = std::to_string(d.cond_dim);
      r.parameters = elements(model.registry);
    } else if (variant == "skin-depth1" || variant == "skin-depth2") {
      nn::SkinningModelConfig base;
      base.net.depth = variant == "skin-depth2" ? 2 : 1;
      auto it = weights.find("point_encoder.model.shape_model.encoder.query");
      if (it != weights.end()) base.michelangelo.heads = std::gcd(base.michelangelo.heads, it->second.size(1));
      nn::SkinningModelConfig cfg = nn::skinning_model_config_from_weights(weights, base);
      PUP_CHECK(cfg.net.depth == base.net.depth, file, "skinning depth: got ", cfg.net.depth,
                ", expected ", base.net.depth, " for --variant ", variant);
      nn::SkinningModel model(cfg, true);
      model.load(weights);
      r.metadata["puppeteer.dim"] = std::to_string(cfg.net.dim);
      r.metadata["puppeteer.dim_head"] = std::to_string(cfg.net.dim_head);
      r.metadata["puppeteer.depth"] = std::to_string(cfg.net.depth);
      r.metadata["puppeteer.max_joints"] = std::to_string(cfg.net.max_joints);
      r.metadata["puppeteer.use_TAJA"] = cfg.net.use_taja ? "true" : "false";
      r.parameters = elements(model.registry);
    } else {
      fail(file, str("--variant: got '", variant, "', expected auto, skeleton-joint, skeleton-bone, "
                                                   "magicarticulate, skin-depth1 or skin-depth2"));
    }
  } catch (const Error& e) {
    std::string msg = e.what();
    if (msg.find(file) == std::string::npos) msg = "[" + file + "] " + msg;
    throw Error(msg);
  }
  return r;
}

}  // namespace pup::io
