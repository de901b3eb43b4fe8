#pragma once
// .pth -> .safetensors conversion behind `puppeteer convert`: kept in io/ so it is testable
// without the command line.
#include <cstddef>
#include <string>

#include "core/dtype.h"

namespace pup::io {

struct PthConvertOptions {
  std::string key = "model";     // see PthOptions::key
  DType float_dtype = DType::F32;  // floating tensors are stored as this; integer ones keep theirs
  // The model the checkpoint must bind (see io/weights.h): "auto" detects it, "none" skips the
  // check. Every missing, unexpected or wrong-shaped name is reported in one error.
  std::string variant = "auto";
};

struct PthConvertResult {
  size_t tensors = 0;
  std::string source_sha256;
  std::string source_format;  // "zip" or "legacy"
  std::string variant;        // the model checked against ("" when skipped)
};

// Reads `in` (CRCs verified), checks it against its model, converts, and writes `out` atomically with metadata naming the
// source file, its sha256, format and key, and the dtype. Refuses to write onto `in`.
PthConvertResult convert_pth_to_safetensors(const std::string& in, const std::string& out,
                                            const PthConvertOptions& opts = {});

}  // namespace pup::io
