// libFuzzer target: the pickle VM on arbitrary bytes. Any input must either load or throw
// pup::Error; a crash, hang, leak or sanitizer report is a bug. Built by fuzz/run.sh, not by the
// normal build (it needs clang's -fsanitize=fuzzer).
#include <cstddef>
#include <cstdint>

#include "core/error.h"
#include "io/pickle.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    pup::io::load_pickle(data, size, "fuzz");
  } catch (const pup::Error&) {
  }
  return 0;
}
