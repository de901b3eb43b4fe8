// libFuzzer target: camera JSON text (both layouts) from arbitrary bytes.
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/error.h"
#include "io/camera_json.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    pup::io::parse_camera_json(std::string(reinterpret_cast<const char*>(data), size), "fuzz.json");
  } catch (const pup::Error&) {
  }
  return 0;
}
