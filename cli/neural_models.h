#pragma once
// Loading the neural models for the commands from a checkpoint file (.pth or safetensors).
//
// The shapes give every size but the attention head counts. Those come from safetensors metadata
// when the file has them ("puppeteer.encoder.heads", "puppeteer.decoder.num_attention_heads",
// "puppeteer.michelangelo.heads", "puppeteer.partfield.transformer_heads"; any key the part's
// config reader knows works, under the part's prefix), else the official values; a reduced
// checkpoint without them still runs (heads shrunk to divide the width) with a warning.
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "nn/precision.h"
#include "nn/skeleton_gpt.h"
#include "nn/skinning_model.h"

namespace pup::cli {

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

}  // namespace pup::cli

namespace pup::cli {

// The skeleton and skin checkpoints among DIR's .pth / .safetensors files (told apart by their
// names and shapes, first in name order wins); throws naming DIR when either is missing.
struct CheckpointPaths {
  std::string skeleton, skin;
};
CheckpointPaths find_checkpoints(const std::string& dir, const std::string& where);

// Integer option values; throws UsageError (exit 1) naming the option.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
int64_t parse_int_option(const std::string& value, const char* option);

// The contents of a JSON string literal (quotes and backslashes escaped, control bytes dropped).
std::string json_string(const std::string& s);

}  // namespace pup::cli
