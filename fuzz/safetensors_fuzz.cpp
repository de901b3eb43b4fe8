// libFuzzer target: a safetensors image from arbitrary bytes. Every tensor handed out is read end
// to end, so a header whose offsets escape the data shows up as an ASan report, not silently.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <memory>

#include "core/dtype.h"
#include "core/error.h"
#include "io/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  auto buf = std::shared_ptr<uint8_t[]>(new uint8_t[size ? size : 1]);
  if (size) std::memcpy(buf.get(), data, size);
  try {
    pup::io::SafetensorsFile f = pup::io::parse_safetensors(buf.get(), size, buf, "fuzz.safetensors");
    volatile uint8_t sink = 0;
    for (const auto& [name, t] : f.tensors) {
      const uint8_t* p = static_cast<const uint8_t*>(t.raw_data());
      size_t n = size_t(t.numel()) * pup::dtype_size(t.dtype());
      for (size_t i = 0; i < n; ++i) sink = sink ^ p[i];
    }
  } catch (const pup::Error&) {
  }
  return 0;
}
