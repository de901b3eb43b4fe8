#pragma once
// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320) as stored in zip headers.
#include <cstddef>
#include <cstdint>

namespace pup::io {

// Continues a running CRC: crc32(b, nb, crc32(a, na)) == crc32 of a followed by b.
uint32_t crc32(const void* data, size_t n, uint32_t crc = 0);
// Bit-at-a-time twin of crc32, kept as the reference the table version is tested against.
uint32_t crc32_naive(const void* data, size_t n, uint32_t crc = 0);

}  // namespace pup::io
