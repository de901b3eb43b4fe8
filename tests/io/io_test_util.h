#pragma once
// Helpers for the io tests: a scratch directory, writing small files, and assembling glTF/GLB
// files by hand (JSON text + a binary blob) so each test states exactly what the file holds.
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <fstream>
#include <string>
#include <vector>

namespace pup::test {

inline std::filesystem::path scratch_root() {
  return std::filesystem::temp_directory_path() / ("pup_io_" + std::to_string(::getpid()));
}

// Removes this process's scratch files at exit (PUP_KEEP_TEST_FILES=1 keeps them to look at).
struct ScratchCleanup {
  ~ScratchCleanup() {
    std::error_code ec;
    if (!std::getenv("PUP_KEEP_TEST_FILES")) std::filesystem::remove_all(scratch_root(), ec);
  }
};
inline ScratchCleanup scratch_cleanup;

// A fresh directory per test process (ctest runs test cases in parallel processes).
inline std::string scratch_dir(const std::string& name) {
  namespace fs = std::filesystem;
  fs::path p = scratch_root() / name;
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

inline void write_file(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f.write(bytes.data(), std::streamsize(bytes.size()));
}

inline std::string read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

// `s` with the first occurrence of `from` (searched from `start`) replaced; throws when absent.
// (Built from substrings: GCC 12 warns falsely about std::string::replace at -O3.)
inline std::string replaced(const std::string& s, const std::string& from, const std::string& to, bool last = false) {
  size_t p = last ? s.rfind(from) : s.find(from);
  if (p == std::string::npos) throw std::runtime_error("replaced: '" + from + "' not found");
  return s.substr(0, p) + to + s.substr(p + from.size());
}

// A binary buffer assembled piece by piece; add() returns the 4-aligned offset of the piece.
struct Blob {
  std::string bytes;
  template <class T>
  size_t add(const std::vector<T>& v) {
    while (bytes.size() % 4) bytes.push_back('\0');
    size_t off = bytes.size();
    bytes.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
    return off;
  }
  void pad() {
    while (bytes.size() % 4) bytes.push_back('\0');
  }
};

inline std::string glb(std::string json, std::string bin) {
  while (json.size() % 4) json.push_back(' ');
  while (bin.size() % 4) bin.push_back('\0');
  std::string out = "glTF";
  auto u32 = [&](uint32_t x) { out.append(reinterpret_cast<const char*>(&x), 4); };
  uint32_t total = uint32_t(12 + 8 + json.size() + (bin.empty() ? 0 : 8 + bin.size()));
  u32(2);
  u32(total);
  u32(uint32_t(json.size()));
  u32(0x4E4F534A);
  out += json;
  if (!bin.empty()) {
    u32(uint32_t(bin.size()));
    u32(0x004E4942);
    out += bin;
  }
  return out;
}

inline std::string base64(const std::string& in) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    uint32_t v = (uint32_t(uint8_t(in[i])) << 16) | (uint32_t(uint8_t(in[i + 1])) << 8) | uint8_t(in[i + 2]);
    for (int k = 3; k >= 0; --k) out.push_back(t[(v >> (6 * k)) & 63]);
  }
  if (i + 1 == in.size()) {
    uint32_t v = uint32_t(uint8_t(in[i])) << 16;
    out += {t[(v >> 18) & 63], t[(v >> 12) & 63], '=', '='};
  } else if (i + 2 == in.size()) {
    uint32_t v = (uint32_t(uint8_t(in[i])) << 16) | (uint32_t(uint8_t(in[i + 1])) << 8);
    out += {t[(v >> 18) & 63], t[(v >> 12) & 63], t[(v >> 6) & 63], '='};
  }
  return out;
}

// A valid 2x2 RGB PNG (red, green / blue, white), small enough to embed in test files.
inline std::string tiny_png() {
  static const unsigned char b[] = {
      0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 0x00, 0x00, 0x00, 0x0d, 0x49, 0x48, 0x44, 0x52, 0x00, 0x00, 0x00,
      0x02, 0x00, 0x00, 0x00, 0x02, 0x08, 0x02, 0x00, 0x00, 0x00, 0xfd, 0xd4, 0x9a, 0x73, 0x00, 0x00, 0x00, 0x12, 0x49,
      0x44, 0x41, 0x54, 0x78, 0x9c, 0x63, 0xf8, 0xcf, 0xc0, 0xc0, 0x00, 0xc2, 0x0c, 0xff, 0x41, 0x00, 0x00, 0x26, 0xe8,
      0x06, 0xfa, 0x12, 0x40, 0x5f, 0xcc, 0x00, 0x00, 0x00, 0x00, 0x49, 0x45, 0x4e, 0x44, 0xae, 0x42, 0x60, 0x82};
  return std::string(reinterpret_cast<const char*>(b), sizeof b);
}

}  // namespace pup::test
