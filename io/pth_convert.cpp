#include "io/pth_convert.h"

#include <filesystem>
#include <map>
#include <utility>
#include <vector>

#include "core/error.h"
#include "io/atomic_file.h"
#include "io/pth.h"
#include "io/safetensors.h"
#include "io/sha256.h"
#include "io/weights.h"

namespace pup::io {

PthConvertResult convert_pth_to_safetensors(const std::string& in, const std::string& out,
                                            const PthConvertOptions& opts) {
  PUP_CHECK(is_floating(opts.float_dtype), "convert", "dtype: got ", dtype_name(opts.float_dtype),
            ", expected f32, f64, bf16 or f16");
  // Checked before any work, so a typo cannot cost the source file.
  PUP_CHECK(in != out && !same_file(in, out), "convert", "output '", out, "' is the input file");
  PthOptions po;
  po.key = opts.key;
  po.verify_crc = true;
  PthCheckpoint ck = load_pth(in, po);
  ModelCheck check;
  if (opts.variant != "none") check = check_model_weights(ck.tensors, opts.variant, in);

  std::vector<std::pair<std::string, Tensor>> tensors;
  tensors.reserve(ck.order.size());
  for (const std::string& name : ck.order) {
    Tensor t = ck.tensors.at(name);
    if (is_floating(t.dtype()) && t.dtype() != opts.float_dtype) t = t.to(opts.float_dtype);
    tensors.emplace_back(name, t);
  }
  PthConvertResult r;
  r.tensors = tensors.size();
  r.source_sha256 = sha256_file_hex(in);
  r.source_format = ck.format;
  r.variant = check.variant;
  std::map<std::string, std::string> meta{
      {"format", "pt"},
      {"converted_by", "puppeteer convert"},
      {"source_file", std::filesystem::path(in).filename().string()},
      {"source_sha256", r.source_sha256},
      {"source_format", ck.format},
      {"source_key", opts.key},
      {"dtype", dtype_name(opts.float_dtype)},
  };
  meta.insert(check.metadata.begin(), check.metadata.end());
  write_safetensors(out, tensors, meta);
  return r;
}

}  // namespace pup::io
