#pragma once
// A DEFLATE decoder (RFC 1951) for zip entries; zlib is not among our dependencies and torch.save
// writes stored entries, so this only has to be correct and safe, not fast.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace pup::io {

// Decodes a raw DEFLATE stream (no zlib or gzip wrapper) that must produce exactly
// `expected_size` bytes. Output beyond that is refused as it is produced, so a crafted stream can
// never allocate more than the caller agreed to. Errors name `where`.
std::vector<uint8_t> inflate_raw(const uint8_t* data, size_t size, size_t expected_size,
                                 const std::string& where);

}  // namespace pup::io
