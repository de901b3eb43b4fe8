// libFuzzer target: decode_image (stb_image behind our checks) on arbitrary bytes. The pixel cap is
// lowered so the fuzzer explores headers instead of spending its time decoding large rasters.
#include <cstddef>
#include <cstdint>

#include "core/error.h"
#include "io/image.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    pup::io::Image img = pup::io::decode_image(data, size, "fuzz", int64_t(1) << 22);
    if (img.pixels.size() != size_t(img.width) * size_t(img.height) * size_t(img.channels)) __builtin_trap();
  } catch (const pup::Error&) {
  }
  return 0;
}
