#pragma once
// A registry as a Markdown table for weights_format.md, with repeated layers folded:
// "layers.{0..23}.fc1.weight" instead of 24 rows, so the document stays readable and is generated
// from the code that binds the names (never typed by hand).
#include <string>
#include <vector>

#include "nn/module.h"

namespace pup::nn {

// Names kept: those starting with one of `include` (all when empty) and with none of `exclude`, so a
// shared sub-model (the Michelangelo encoder inside both checkpoints) is documented once.
struct ParamFilter {
  std::vector<std::string> include, exclude;
  bool keeps(const std::string& name) const;
};

std::string param_table_markdown(const ParamRegistry& reg, const ParamFilter& filter = {});

}  // namespace pup::nn
