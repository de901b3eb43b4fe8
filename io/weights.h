#pragma once
// Loading model weights from whatever the user has: our safetensors or the official .pth
// directly, and checking a checkpoint against the model it is meant for, so a wrong file fails
// with every mismatched name listed at once instead of deep inside a forward.
#include <map>
#include <string>
#include <vector>

#include "core/tensor_map.h"

namespace pup::io {

// By content: a zip or legacy torch pickle is read as .pth (key "model", every storage's CRC
// checked once), else safetensors. Both are zero-copy views of a file mapping where aligned.
TensorMap load_weights(const std::string& path);

// The checkpoint kinds we run. "auto" detects the kind from the names and shapes.
std::vector<std::string> model_variants();  // "skeleton-joint", "skeleton-bone", "magicarticulate", "skin-depth1", "skin-depth2"

struct ModelCheck {
  std::string variant;                          // the kind checked against (detected for "auto")
  std::map<std::string, std::string> metadata;  // the model configuration as "puppeteer.*" keys
  int64_t parameters = 0;                       // elements of every bound tensor
};

// Builds the model of `variant` with its configuration read off the checkpoint's shapes and
// binds the tensors strictly: a missing, unexpected or wrong-shaped name throws one error naming
// `file` and listing them all. Nothing is copied.
ModelCheck check_model_weights(const TensorMap& weights, const std::string& variant,
                               const std::string& file);

}  // namespace pup::io
