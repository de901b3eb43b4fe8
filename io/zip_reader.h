#pragma once
// Reading zip archives held in memory (usually a file mapping): the end-of-central-directory record
// (ZIP64 when present), the central directory, and each entry's local header. Every offset and size
// is checked against the image before use, so a damaged or hostile archive gives an error naming
// the archive, never an out-of-bounds read or an oversized allocation.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

namespace pup::io {

struct ZipEntry {
  std::string name;
  uint16_t method = 0;  // 0 stored, 8 deflated; others are listed but cannot be extracted
  uint16_t flags = 0;
  uint32_t crc32 = 0;
  uint64_t compressed_size = 0;
  uint64_t uncompressed_size = 0;
  uint64_t local_header_offset = 0;
  uint64_t data_offset = 0;  // first byte of the (compressed) data, from the local header
};

struct ZipLimits {
  uint64_t max_entries = uint64_t(1) << 20;
  // A deflated entry is inflated into memory; refuse before allocating beyond this.
  uint64_t max_inflated_size = uint64_t(16) << 30;
};

class ZipReader {
 public:
  // `data` must stay valid for the reader's lifetime; `label` (the file name) prefixes errors.
  ZipReader(const uint8_t* data, size_t size, std::string label, const ZipLimits& limits = {});

  const std::vector<ZipEntry>& entries() const { return entries_; }
  const ZipEntry* find(std::string_view name) const;
  const std::string& label() const { return label_; }

  // The entry's bytes inside the image when it is stored uncompressed, else nullptr.
  const uint8_t* stored_data(const ZipEntry& e) const;
  // The entry's bytes (a copy; inflated when deflated). The CRC is checked when `verify_crc`.
  std::vector<uint8_t> extract(const ZipEntry& e, bool verify_crc = true) const;
  // Checks the CRC of a stored entry in place; throws naming the entry on a mismatch.
  void verify_stored_crc(const ZipEntry& e) const;

 private:
  void parse(const ZipLimits& limits);

  const uint8_t* data_;
  size_t size_;
  std::string label_;
  uint64_t max_inflated_;
  std::vector<ZipEntry> entries_;
  std::unordered_map<std::string, size_t> index_;
};

}  // namespace pup::io
