// libFuzzer target: read_gltf on arbitrary bytes (.glb when the magic says so, else JSON glTF),
// animations included, then the mesh checks the CLI runs on what it read.
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "core/error.h"
#include "fuzz/fuzz_file.h"
#include "io/gltf.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  bool glb = size >= 4 && std::memcmp(data, "glTF", 4) == 0;
  const std::string& path = pup::fuzz::write_scratch(data, size, glb ? ".glb" : ".gltf");
  try {
    pup::io::GltfModel m = pup::io::read_gltf(path);
    pup::rig::validate(m.mesh);
  } catch (const pup::Error&) {
  }
  return 0;
}
