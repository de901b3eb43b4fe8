// libFuzzer target: read_obj on arbitrary bytes, then the mesh checks the CLI runs on what it read.
#include <cstddef>
#include <cstdint>

#include "core/error.h"
#include "fuzz/fuzz_file.h"
#include "io/mesh_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string& path = pup::fuzz::write_scratch(data, size, ".obj");
  try {
    pup::rig::Mesh m = pup::io::read_obj(path);
    pup::rig::validate(m);
  } catch (const pup::Error&) {
  }
  return 0;
}
