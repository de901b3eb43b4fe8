#pragma once
// Loading the neural models from a checkpoint file (.pth or safetensors), for the commands and
// the embedding API alike.
//
// The shapes give every size but the attention head counts. Those come from safetensors metadata
// when the file has them ("puppeteer.encoder.heads", "puppeteer.decoder.num_attention_heads",
// "puppeteer.michelangelo.heads", "puppeteer.partfield.transformer_heads"; any key the part's
// config reader knows works, under the part's prefix), else the official values; a reduced
// checkpoint without them still runs (heads shrunk to divide the width) with a warning.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "nn/precision.h"
#include "nn/skeleton_gpt.h"
#include "nn/skinning_model.h"

namespace pup::io {

struct SkeletonModel {
  std::unique_ptr<nn::SkeletonGPT> model;
  std::string variant;
  std::vector<std::string> warnings;
};
struct SkinModel {
  std::unique_ptr<nn::SkinningModel> model;
  std::string variant;
  std::vector<std::string> warnings;
};

// Both throw pup::Error naming `path` for a missing file, a checkpoint of the other stage, or
// one that does not bind (every mismatched name listed). `precision` gives every Linear a packed
// bf16/int8 inference copy after binding (nn::set_precision); f32 keeps the weights as bound.
// bf16/int8 load for inference: the f32 weights of the packed layers are released
// (PrecisionOptions::release_f32), so the resident weights are about half (bf16) or a quarter
// (int8) of f32's. Pass options with release_f32 = false to keep them resident.
SkeletonModel load_skeleton_model(const std::string& path, const std::string& where,
                                  nn::Precision precision = nn::Precision::F32);
SkinModel load_skin_model(const std::string& path, const std::string& where,
                          nn::Precision precision = nn::Precision::F32);
SkeletonModel load_skeleton_model(const std::string& path, const std::string& where, nn::Precision precision,
                                  const nn::PrecisionOptions& opts);
SkinModel load_skin_model(const std::string& path, const std::string& where, nn::Precision precision,
                          const nn::PrecisionOptions& opts);

}  // namespace pup::io
