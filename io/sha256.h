#pragma once
// SHA-256 (FIPS 180-4), for recording which source file a converted checkpoint came from.
#include <cstddef>
#include <cstdint>
#include <string>

namespace pup::io {

class Sha256 {
 public:
  Sha256();
  void update(const void* data, size_t n);
  std::string hex_digest();  // lowercase hex of the 32-byte digest; finishes the hash

 private:
  void block(const uint8_t* p);
  uint32_t h_[8];
  uint8_t buf_[64];
  size_t fill_ = 0;
  uint64_t total_ = 0;
};

std::string sha256_hex(const void* data, size_t n);
// Hashes a file in chunks; errors name the file.
std::string sha256_file_hex(const std::string& path);

}  // namespace pup::io
