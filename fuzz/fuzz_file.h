#pragma once
// The path-based readers take files, so a fuzz input is written to a private scratch file first
// (in /dev/shm when there is one: no disk traffic per execution). The extension is the one the
// reader dispatches on.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

namespace pup::fuzz {

inline std::string scratch_path(const char* ext) {
  const char* dir = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp";
  return std::string(dir) + "/pup_fuzz_" + std::to_string(getpid()) + ext;
}

// Writes the bytes to the scratch file for `ext` and returns its path (the same each call, so the
// fuzzer does not litter the directory).
inline const std::string& write_scratch(const uint8_t* data, size_t size, const char* ext) {
  static std::string path;
  path = scratch_path(ext);
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) __builtin_trap();  // a harness failure, not a finding
  if (size && std::fwrite(data, 1, size, f) != size) __builtin_trap();
  std::fclose(f);
  return path;
}

}  // namespace pup::fuzz
