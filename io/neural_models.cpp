#include "io/neural_models.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <numeric>

#include "core/allocator.h"
#include "core/error.h"
#include "io/safetensors.h"
#include "io/weights.h"

namespace pup::io {

namespace {

struct Checkpoint {
  TensorMap tensors;
  std::map<std::string, std::string> metadata;
  std::string variant;
};

Checkpoint read_checkpoint(const std::string& path, const std::string& where) {
  PUP_CHECK(std::filesystem::is_regular_file(path), where, "weights '", path, "': no such file");
  Checkpoint c;
  io::SafetensorsFile st;
  bool safetensors = true;
  try {
    st = io::read_safetensors(path);
  } catch (const Error&) {
    safetensors = false;
  }
  if (safetensors) {
    c.tensors = std::move(st.tensors);
    c.metadata = std::move(st.metadata);
  } else {
    c.tensors = io::load_weights(path);  // .pth, or the safetensors error again
  }
  // Strict shape-only bind first: a wrong or broken file fails here with every name listed.
  c.variant = io::check_model_weights(c.tensors, "auto", path).variant;
  return c;
}

// Metadata keys "puppeteer.<part>.<key>" -> {key: value}.
std::map<std::string, std::string> part(const std::map<std::string, std::string>& md, const std::string& name) {
  std::map<std::string, std::string> kv;
  const std::string pre = "puppeteer." + name + ".";
  for (const auto& [k, v] : md)
    if (k.rfind(pre, 0) == 0) kv[k.substr(pre.size())] = v;
  return kv;
}

int64_t size_of(const TensorMap& w, const char* name, int64_t axis) {
  auto it = w.find(name);
  return it == w.end() || it->second.dim() <= axis ? 0 : it->second.size(axis);
}

// Heads the metadata did not give: the official count when it divides the width, else the
// largest divisor of both (the shapes cannot tell, so say so).
void fit_heads(int64_t& heads, int64_t width, bool given, const char* what, const std::string& path,
               std::vector<std::string>& warnings) {
  if (given || width <= 0 || width % heads == 0) return;
  int64_t h = std::gcd(heads, width);
  warnings.push_back(str("'", path, "': ", what, " is not in the file's metadata and the official ", heads,
                         " does not divide the width ", width, "; using ", h));
  heads = h;
}

// Packing after the checkpoint map is gone, so a heap weight (converted at bind) is freed as soon
// as its Linear has spilled it; the freed blocks then go back to the system, not to the cache.
void apply_precision(const nn::ParamRegistry& reg, TensorMap& checkpoint, nn::Precision precision,
                     const nn::PrecisionOptions& opts) {
  checkpoint.clear();
  nn::set_precision(reg, precision, opts);
  if (opts.release_f32 && precision != nn::Precision::F32) allocator_trim();
}

nn::PrecisionOptions default_options(nn::Precision precision) {
  nn::PrecisionOptions o;
  o.release_f32 = precision != nn::Precision::F32;
  return o;
}

}  // namespace

SkeletonModel load_skeleton_model(const std::string& path, const std::string& where, nn::Precision precision) {
  return load_skeleton_model(path, where, precision, default_options(precision));
}

SkinModel load_skin_model(const std::string& path, const std::string& where, nn::Precision precision) {
  return load_skin_model(path, where, precision, default_options(precision));
}

SkeletonModel load_skeleton_model(const std::string& path, const std::string& where, nn::Precision precision,
                                  const nn::PrecisionOptions& opts) {
  Checkpoint c = read_checkpoint(path, where);
  PUP_CHECK(c.variant.rfind("skeleton", 0) == 0 || c.variant == "magicarticulate", where, "weights '", path,
            "': a ", c.variant, " checkpoint, expected a skeleton checkpoint (skeleton-joint, skeleton-bone or "
            "magicarticulate)");
  nn::SkeletonGPTConfig base = c.variant == "skeleton-joint"  ? nn::SkeletonGPTConfig::joint_token()
                               : c.variant == "skeleton-bone" ? nn::SkeletonGPTConfig::bone_token()
                                                              : nn::SkeletonGPTConfig::magicarticulate();
  auto enc = part(c.metadata, "encoder"), dec = part(c.metadata, "decoder");
  base.encoder = nn::michelangelo_config_from_strings(enc, base.encoder);
  base.decoder = nn::SkeletonDecoderConfig::from_strings(dec, base.decoder);
  SkeletonModel r;
  r.variant = c.variant;
  fit_heads(base.encoder.heads, size_of(c.tensors, "point_encoder.model.shape_model.encoder.query", 1),
            enc.count("heads") > 0, "the encoder's head count", path, r.warnings);
  fit_heads(base.decoder.num_heads, size_of(c.tensors, "transformer.model.decoder.embed_tokens.weight", 1),
            dec.count("num_attention_heads") > 0, "the decoder's head count", path, r.warnings);
  nn::SkeletonGPTConfig cfg = nn::SkeletonGPTConfig::from_weights(c.tensors, base);
  r.model = std::make_unique<nn::SkeletonGPT>(cfg);
  r.model->registry.bind(c.tensors);
  apply_precision(r.model->registry, c.tensors, precision, opts);
  return r;
}

SkinModel load_skin_model(const std::string& path, const std::string& where, nn::Precision precision,
                          const nn::PrecisionOptions& opts) {
  Checkpoint c = read_checkpoint(path, where);
  PUP_CHECK(c.variant.rfind("skin", 0) == 0, where, "weights '", path, "': a ", c.variant,
            " checkpoint, expected a skinning checkpoint (skin-depth1 or skin-depth2)");
  nn::SkinningModelConfig base;
  auto net = part(c.metadata, "net"), pf = part(c.metadata, "partfield"), mich = part(c.metadata, "michelangelo");
  base.net = nn::skinning_config_from_strings(net, base.net);
  base.partfield = nn::partfield_config_from_strings(pf, base.partfield);
  base.michelangelo = nn::michelangelo_config_from_strings(mich, base.michelangelo);
  SkinModel r;
  r.variant = c.variant;
  fit_heads(base.michelangelo.heads, size_of(c.tensors, "point_encoder.model.shape_model.encoder.query", 1),
            mich.count("heads") > 0, "Michelangelo's head count", path, r.warnings);
  nn::SkinningModelConfig cfg = nn::skinning_model_config_from_weights(c.tensors, base);
  fit_heads(cfg.partfield.transformer_heads, cfg.partfield.transformer_dim, pf.count("transformer_heads") > 0,
            "PartField's head count", path, r.warnings);
  r.model = std::make_unique<nn::SkinningModel>(cfg);
  r.model->load(c.tensors);
  apply_precision(r.model->registry, c.tensors, precision, opts);
  return r;
}

}  // namespace pup::io
