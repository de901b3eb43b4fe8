// libFuzzer target: read_flo (io/frames.h) on arbitrary bytes; every element of the tensor it
// returns is read, so a header that promises more data than the file holds shows up under ASan.
#include <cstddef>
#include <cstdint>

#include "core/dtype.h"
#include "core/error.h"
#include "fuzz/fuzz_file.h"
#include "io/frames.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string& path = pup::fuzz::write_scratch(data, size, ".flo");
  try {
    pup::Tensor t = pup::io::read_flo(path);
    if (t.numel() > 0) {
      pup::Tensor c = t.contiguous();
      const uint8_t* p = static_cast<const uint8_t*>(c.raw_data());
      volatile uint8_t sink = 0;
      for (size_t i = 0, n = size_t(c.numel()) * pup::dtype_size(c.dtype()); i < n; ++i) sink = sink ^ p[i];
    }
  } catch (const pup::Error&) {
  }
  return 0;
}
