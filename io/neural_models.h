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
SkeletonModel load_skeleton_model(const std::string& path, const std::string& where,
                                  nn::Precision precision = nn::Precision::F32);
SkinModel load_skin_model(const std::string& path, const std::string& where,
                          nn::Precision precision = nn::Precision::F32);

}  // namespace pup::io
