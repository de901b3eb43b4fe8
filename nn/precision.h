#pragma once
// The storage precision of a model's large weight matrices. f32 is the parity reference; bf16
// halves and int8 (per-output-channel scales) quarters the bytes streamed per decoded token.
// Accumulation is always f32.
#include <cstdint>
#include <string>

#include "core/error.h"

namespace pup::nn {

class ParamRegistry;

enum class Precision { F32, BF16, INT8 };

inline const char* precision_name(Precision p) {
  switch (p) {
    case Precision::F32: return "f32";
    case Precision::BF16: return "bf16";
    case Precision::INT8: return "int8";
  }
  return "?";
}

inline Precision parse_precision(const std::string& s) {
  if (s == "f32" || s == "fp32") return Precision::F32;
  if (s == "bf16") return Precision::BF16;
  if (s == "int8") return Precision::INT8;
  throw Error(str("[precision] unknown precision: got '", s, "', expected f32, bf16 or int8"));
}

inline int64_t precision_bytes(Precision p) { return p == Precision::F32 ? 4 : p == Precision::BF16 ? 2 : 1; }

// Gives every nn::Linear declared into `reg` a packed copy of its weight in `p`
// (F32 drops the copies). Call after bind(): packing reads the bound weights. Embeddings, convolutions
// and attention weights outside Linear stay f32. Returns the number of Linear layers converted.
int64_t set_precision(const ParamRegistry& reg, Precision p);

struct PrecisionOptions {
  // Inference only: once a Linear has its packed copy, its f32 weight stops occupying memory. The
  // weight stays a valid f32 tensor (everything that reads it directly still works), but it is
  // backed by a file whose pages are dropped from the process: the checkpoint's own mapping when
  // the weight is a clean view of it, else an unlinked spill file (PUP_SPILL_DIR, TMPDIR or /tmp)
  // the weight is copied to. A read faults the pages back in from the page cache. Weights that
  // require grad are left alone (an optimizer holds them).
  bool release_f32 = false;
};
int64_t set_precision(const ParamRegistry& reg, Precision p, const PrecisionOptions& opts);

}  // namespace pup::nn
