#pragma once
// Test-only zip writer: builds archives with the features a reader must handle (ZIP64 extras and
// end records, local-header padding, deflated entries) byte by byte, so tests can also break them.
#include <cstdint>
#include <string>
#include <vector>

#include "io/crc32.h"

namespace pup::test {

struct ZipItem {
  std::string name;
  std::string data;
  bool deflate = false;       // method 8, encoded as DEFLATE stored blocks
  bool zip64 = false;         // 32-bit sizes/offset saturated, real values in a ZIP64 extra field
  size_t local_padding = 0;   // extra bytes in the local header (torch pads data to 64 bytes)
};

inline void put16(std::string& s, uint32_t v) {
  s.push_back(char(v & 0xFF));
  s.push_back(char((v >> 8) & 0xFF));
}
inline void put32(std::string& s, uint32_t v) {
  put16(s, v & 0xFFFF);
  put16(s, v >> 16);
}
inline void put64(std::string& s, uint64_t v) {
  put32(s, uint32_t(v));
  put32(s, uint32_t(v >> 32));
}

// A valid DEFLATE stream made of stored blocks (no compression needed to exercise method 8).
inline std::string deflate_stored(const std::string& data) {
  std::string out;
  size_t pos = 0;
  do {
    size_t n = std::min<size_t>(data.size() - pos, 65535);
    bool last = pos + n == data.size();
    out.push_back(char(last ? 1 : 0));
    put16(out, uint32_t(n));
    put16(out, uint32_t(~n & 0xFFFF));
    out.append(data, pos, n);
    pos += n;
  } while (pos < data.size());
  return out;
}

inline std::string build_zip(const std::vector<ZipItem>& items, bool zip64_eocd = false,
                             const std::string& comment = "") {
  std::string out, central;
  for (const ZipItem& it : items) {
    std::string payload = it.deflate ? deflate_stored(it.data) : it.data;
    uint32_t crc = pup::io::crc32(it.data.data(), it.data.size());
    uint64_t offset = out.size();
    put32(out, 0x04034b50);
    put16(out, 20);
    put16(out, 0);
    put16(out, it.deflate ? 8 : 0);
    put32(out, 0);
    put32(out, crc);
    put32(out, uint32_t(payload.size()));
    put32(out, uint32_t(it.data.size()));
    put16(out, uint32_t(it.name.size()));
    put16(out, uint32_t(it.local_padding));
    out += it.name;
    out.append(it.local_padding, '\0');
    out += payload;

    std::string extra;
    if (it.zip64) {
      put16(extra, 1);
      put16(extra, 24);
      put64(extra, it.data.size());
      put64(extra, payload.size());
      put64(extra, offset);
    }
    put32(central, 0x02014b50);
    put16(central, 20);
    put16(central, 20);
    put16(central, 0);
    put16(central, it.deflate ? 8 : 0);
    put32(central, 0);
    put32(central, crc);
    put32(central, it.zip64 ? 0xFFFFFFFFu : uint32_t(payload.size()));
    put32(central, it.zip64 ? 0xFFFFFFFFu : uint32_t(it.data.size()));
    put16(central, uint32_t(it.name.size()));
    put16(central, uint32_t(extra.size()));
    put16(central, 0);
    put16(central, 0);
    put16(central, 0);
    put32(central, 0);
    put32(central, it.zip64 ? 0xFFFFFFFFu : uint32_t(offset));
    central += it.name;
    central += extra;
  }
  uint64_t cd_off = out.size();
  out += central;
  if (zip64_eocd) {
    uint64_t z64 = out.size();
    put32(out, 0x06064b50);
    put64(out, 44);
    put16(out, 45);
    put16(out, 45);
    put32(out, 0);
    put32(out, 0);
    put64(out, items.size());
    put64(out, items.size());
    put64(out, central.size());
    put64(out, cd_off);
    put32(out, 0x07064b50);
    put32(out, 0);
    put64(out, z64);
    put32(out, 1);
  }
  put32(out, 0x06054b50);
  put16(out, 0);
  put16(out, 0);
  put16(out, zip64_eocd ? 0xFFFF : uint32_t(items.size()));
  put16(out, zip64_eocd ? 0xFFFF : uint32_t(items.size()));
  put32(out, zip64_eocd ? 0xFFFFFFFFu : uint32_t(central.size()));
  put32(out, zip64_eocd ? 0xFFFFFFFFu : uint32_t(cd_off));
  put16(out, uint32_t(comment.size()));
  out += comment;
  return out;
}

inline std::string from_hex(const std::string& h) {
  std::string out;
  auto nib = [](char c) { return c <= '9' ? c - '0' : c - 'a' + 10; };
  for (size_t i = 0; i + 1 < h.size(); i += 2) out.push_back(char(nib(h[i]) << 4 | nib(h[i + 1])));
  return out;
}

}  // namespace pup::test
