// libFuzzer target: RigNet rig txt on arbitrary bytes, checked against a 64-vertex mesh (the
// reader's bounded mode) and then unbounded (weights sized by the largest vertex index).
#include <cstddef>
#include <cstdint>

#include "core/error.h"
#include "fuzz/fuzz_file.h"
#include "io/rig_txt.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string& path = pup::fuzz::write_scratch(data, size, ".txt");
  for (int64_t nv : {int64_t(64), int64_t(-1)}) {
    try {
      pup::io::RigTxt r = pup::io::read_rig_txt(path, nv);
      pup::rig::validate(r.skeleton, "fuzz");
    } catch (const pup::Error&) {
    }
  }
  return 0;
}
