#pragma once
// What the commands share around the neural models: finding the checkpoints in a folder, integer
// options, JSON strings. The loading itself is io/neural_models.h.
#include <cstdint>
#include <stdexcept>
#include <string>

#include "io/neural_models.h"

namespace pup::cli {

using io::load_skeleton_model;
using io::load_skin_model;
using io::SkeletonModel;
using io::SkinModel;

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
