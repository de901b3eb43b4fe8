// libFuzzer target: a whole .pth checkpoint (zip or legacy) from arbitrary bytes, through the zip
// reader, inflate, the pickle VM and tensor rebuilding. Seeds: ../shared/fixtures/torch_pth.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <memory>

#include "core/error.h"
#include "io/pth.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // A private copy: parse_pth may hand out zero-copy tensors that keep the buffer alive.
  auto buf = std::shared_ptr<uint8_t[]>(new uint8_t[size ? size : 1]);
  if (size) std::memcpy(buf.get(), data, size);
  try {
    pup::io::parse_pth(buf.get(), size, buf, "fuzz.pth");
  } catch (const pup::Error&) {
  }
  return 0;
}
