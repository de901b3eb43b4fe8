// `puppeteer convert <in.pth> -o <out.safetensors> [--dtype f32|bf16|f16] [--key NAME]`: turns an
// official PyTorch checkpoint into safetensors once, so later runs map it instead of unpickling.
#include <cstdio>
#include <cstring>
#include <string>

#include "cli/commands.h"
#include "core/dtype.h"
#include "io/pth_convert.h"

namespace pup::cli {

namespace {

int convert_usage(FILE* out) {
  std::fprintf(out,
               "usage: puppeteer convert <in.pth> -o <out.safetensors> [--dtype f32|bf16|f16] [--key NAME] [--variant V]\n"
               "\n"
               "Reads a torch.save checkpoint (zip or legacy format; nothing in it is executed) and writes\n"
               "its state dict as safetensors, atomically and never over the input.\n"
               "  -o PATH        output file (required)\n"
               "  --dtype T      storage type of floating tensors: f32 (default), bf16 or f16\n"
               "  --key NAME     top-level entry holding the state dict (default: model; \"\" = whole file)\n"
               "  --variant V    model the weights must bind: auto (default), skeleton-joint, skeleton-bone,\n"
               "                 magicarticulate, skin-depth1, skin-depth2, or none to skip the check\n");
  return out == stdout ? 0 : 1;
}

}  // namespace

int run_convert(int argc, char** argv) {
  std::string in, out;
  io::PthConvertOptions opts;
  for (int i = 0; i < argc; ++i) {
    const char* a = argv[i];
    bool has_value = i + 1 < argc;
    if (!std::strcmp(a, "--help") || !std::strcmp(a, "-h")) return convert_usage(stdout);
    if (!std::strcmp(a, "-o") && has_value) {
      out = argv[++i];
    } else if (!std::strcmp(a, "--dtype") && has_value) {
      std::string t = argv[++i];
      if (t == "f32") {
        opts.float_dtype = DType::F32;
      } else if (t == "bf16") {
        opts.float_dtype = DType::BF16;
      } else if (t == "f16") {
        opts.float_dtype = DType::F16;
      } else {
        std::fprintf(stderr, "[puppeteer convert] --dtype: got '%s', expected f32, bf16 or f16\n", t.c_str());
        return 1;
      }
    } else if (!std::strcmp(a, "--key") && has_value) {
      opts.key = argv[++i];
    } else if (!std::strcmp(a, "--variant") && has_value) {
      opts.variant = argv[++i];
    } else if (a[0] == '-' && a[1] != '\0') {
      std::fprintf(stderr, "[puppeteer convert] unknown or incomplete option: got '%s'\n", a);
      return convert_usage(stderr);
    } else if (in.empty()) {
      in = a;
    } else {
      std::fprintf(stderr, "[puppeteer convert] extra argument: got '%s', expected one input file\n", a);
      return convert_usage(stderr);
    }
  }
  if (in.empty() || out.empty()) return convert_usage(stderr);
  io::PthConvertResult r = io::convert_pth_to_safetensors(in, out, opts);
  std::printf("%s (%s, sha256 %s, %s): %zu tensors -> %s [%s]\n", in.c_str(), r.source_format.c_str(),
              r.source_sha256.c_str(), r.variant.empty() ? "not checked" : r.variant.c_str(), r.tensors,
              out.c_str(), dtype_name(opts.float_dtype));
  return 0;
}

}  // namespace pup::cli
