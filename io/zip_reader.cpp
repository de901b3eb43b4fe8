#include "io/zip_reader.h"

#include <cstring>

#include "core/error.h"
#include "io/crc32.h"
#include "io/inflate.h"

namespace pup::io {

namespace {

constexpr uint32_t kLocalSig = 0x04034b50, kCentralSig = 0x02014b50, kEocdSig = 0x06054b50;
constexpr uint32_t kZip64EocdSig = 0x06064b50, kZip64LocatorSig = 0x07064b50;
constexpr size_t kEocdSize = 22, kLocatorSize = 20, kZip64EocdSize = 56;
constexpr size_t kCentralSize = 46, kLocalSize = 30;
// DEFLATE cannot expand a bit to more than a 258-byte match: ~1032:1 is the format's ceiling, so a
// declared size beyond that is a lie told to make us allocate.
constexpr uint64_t kMaxDeflateRatio = 1032;

uint16_t rd16(const uint8_t* p) { return uint16_t(p[0] | p[1] << 8); }
uint32_t rd32(const uint8_t* p) { return uint32_t(p[0]) | uint32_t(p[1]) << 8 | uint32_t(p[2]) << 16 | uint32_t(p[3]) << 24; }
uint64_t rd64(const uint8_t* p) { return uint64_t(rd32(p)) | uint64_t(rd32(p + 4)) << 32; }

// [off, off + n) lies inside [0, size), without overflowing.
bool fits(uint64_t off, uint64_t n, uint64_t size) { return off <= size && n <= size - off; }

}  // namespace

ZipReader::ZipReader(const uint8_t* data, size_t size, std::string label, const ZipLimits& limits)
    : data_(data), size_(size), label_(std::move(label)), max_inflated_(limits.max_inflated_size) {
  parse(limits);
}

void ZipReader::parse(const ZipLimits& limits) {
  const std::string& L = label_;
  PUP_CHECK(size_ >= kEocdSize, L, "zip: file too small for an archive: got ", size_,
            " bytes, expected at least ", kEocdSize);
  // The record sits at the end, behind a comment of up to 65535 bytes; the last candidate whose
  // comment length reaches exactly the end of the file wins over stray signature bytes.
  size_t lowest = size_ - kEocdSize > 65535 ? size_ - kEocdSize - 65535 : 0;
  size_t eocd = SIZE_MAX;
  for (size_t p = size_ - kEocdSize + 1; p-- > lowest;) {
    if (rd32(data_ + p) != kEocdSig) continue;
    if (p + kEocdSize + rd16(data_ + p + 20) == size_) {
      eocd = p;
      break;
    }
    if (eocd == SIZE_MAX) eocd = p;
  }
  PUP_CHECK(eocd != SIZE_MAX, L, "zip: no end-of-central-directory record (not a zip archive or truncated)");
  const uint8_t* e = data_ + eocd;
  uint64_t disk = rd16(e + 4), cd_disk = rd16(e + 6), n_disk = rd16(e + 8), n_total = rd16(e + 10);
  uint64_t cd_size = rd32(e + 12), cd_off = rd32(e + 16);

  if (eocd >= kLocatorSize && rd32(data_ + eocd - kLocatorSize) == kZip64LocatorSig) {
    uint64_t z64 = rd64(data_ + eocd - kLocatorSize + 8);
    PUP_CHECK(fits(z64, kZip64EocdSize, eocd), L, "zip: ZIP64 end record offset out of range: got ", z64,
              ", expected at most ", eocd - kZip64EocdSize);
    const uint8_t* z = data_ + z64;
    PUP_CHECK(rd32(z) == kZip64EocdSig, L, "zip: bad ZIP64 end record signature at offset ", z64);
    disk = rd32(z + 16);
    cd_disk = rd32(z + 20);
    n_disk = rd64(z + 24);
    n_total = rd64(z + 32);
    cd_size = rd64(z + 40);
    cd_off = rd64(z + 48);
  }
  PUP_CHECK(disk == 0 && cd_disk == 0 && n_disk == n_total, L,
            "zip: multi-disk archives are not supported: got disk ", disk, " of central directory disk ", cd_disk);
  PUP_CHECK(fits(cd_off, cd_size, eocd), L, "zip: central directory out of range: offset ", cd_off, " size ",
            cd_size, ", expected to end by ", eocd);
  PUP_CHECK(n_total <= limits.max_entries, L, "zip: entry count: got ", n_total, ", expected at most ",
            limits.max_entries);
  PUP_CHECK(n_total <= cd_size / kCentralSize, L, "zip: entry count ", n_total,
            " does not fit a central directory of ", cd_size, " bytes");

  entries_.reserve(size_t(n_total));
  uint64_t p = cd_off, end = cd_off + cd_size;
  for (uint64_t i = 0; i < n_total; ++i) {
    PUP_CHECK(fits(p, kCentralSize, end), L, "zip: central directory entry ", i, " truncated");
    const uint8_t* c = data_ + p;
    PUP_CHECK(rd32(c) == kCentralSig, L, "zip: bad central directory signature for entry ", i, " at offset ", p);
    ZipEntry z;
    z.flags = rd16(c + 8);
    z.method = rd16(c + 10);
    z.crc32 = rd32(c + 16);
    z.compressed_size = rd32(c + 20);
    z.uncompressed_size = rd32(c + 24);
    uint64_t nlen = rd16(c + 28), xlen = rd16(c + 30), clen = rd16(c + 32);
    uint64_t start_disk = rd16(c + 34);
    z.local_header_offset = rd32(c + 42);
    PUP_CHECK(fits(p + kCentralSize, nlen + xlen + clen, end), L, "zip: central directory entry ", i,
              " runs past the directory");
    z.name.assign(reinterpret_cast<const char*>(c + kCentralSize), size_t(nlen));

    // ZIP64 extra field: 8-byte values replace, in this order, those 32-bit fields that are saturated.
    const uint8_t* x = c + kCentralSize + nlen;
    for (uint64_t q = 0; q + 4 <= xlen;) {
      uint16_t id = rd16(x + q), len = rd16(x + q + 2);
      PUP_CHECK(q + 4 + len <= xlen, L, "zip: extra field of entry '", z.name, "' runs past its header");
      if (id == 0x0001) {
        const uint8_t* v = x + q + 4;
        uint64_t used = 0;
        auto take = [&](uint64_t& field) {
          if (field != 0xFFFFFFFFu) return;
          PUP_CHECK(used + 8 <= len, L, "zip: ZIP64 extra field of entry '", z.name, "' too short");
          field = rd64(v + used);
          used += 8;
        };
        take(z.uncompressed_size);
        take(z.compressed_size);
        take(z.local_header_offset);
        if (start_disk == 0xFFFF && used + 4 <= len) start_disk = rd32(v + used);
      }
      q += 4 + len;
    }
    PUP_CHECK(start_disk == 0, L, "zip: entry '", z.name, "' starts on disk ", start_disk, ", expected 0");

    PUP_CHECK(fits(z.local_header_offset, kLocalSize, size_), L, "zip: local header of '", z.name,
              "' out of range: offset ", z.local_header_offset);
    const uint8_t* lh = data_ + z.local_header_offset;
    PUP_CHECK(rd32(lh) == kLocalSig, L, "zip: bad local header signature for '", z.name, "'");
    uint64_t lnlen = rd16(lh + 26), lxlen = rd16(lh + 28);
    PUP_CHECK(lnlen == nlen && fits(z.local_header_offset + kLocalSize, lnlen + lxlen, size_) &&
                  std::memcmp(lh + kLocalSize, z.name.data(), size_t(nlen)) == 0,
              L, "zip: local header of '", z.name, "' disagrees with the central directory");
    // Sizes come from the central directory: local ones may be zero when a data descriptor follows.
    z.data_offset = z.local_header_offset + kLocalSize + lnlen + lxlen;
    PUP_CHECK(fits(z.data_offset, z.compressed_size, size_), L, "zip: data of '", z.name,
              "' runs past the end of the file: offset ", z.data_offset, " size ", z.compressed_size,
              ", file has ", size_, " bytes");
    PUP_CHECK(index_.emplace(z.name, entries_.size()).second, L, "zip: duplicate entry '", z.name, "'");
    entries_.push_back(std::move(z));
    p += kCentralSize + nlen + xlen + clen;
  }
}

const ZipEntry* ZipReader::find(std::string_view name) const {
  auto it = index_.find(std::string(name));
  return it == index_.end() ? nullptr : &entries_[it->second];
}

const uint8_t* ZipReader::stored_data(const ZipEntry& e) const {
  if (e.method != 0 || (e.flags & 1) || e.compressed_size != e.uncompressed_size) return nullptr;
  return data_ + e.data_offset;
}

void ZipReader::verify_stored_crc(const ZipEntry& e) const {
  const uint8_t* d = stored_data(e);
  PUP_CHECK(d, label_, "zip: entry '", e.name, "' is not stored uncompressed");
  uint32_t got = crc32(d, size_t(e.uncompressed_size));
  PUP_CHECK(got == e.crc32, label_, "zip: CRC mismatch in '", e.name, "': got ", got, ", expected ", e.crc32);
}

std::vector<uint8_t> ZipReader::extract(const ZipEntry& e, bool verify_crc) const {
  PUP_CHECK(!(e.flags & 1), label_, "zip: entry '", e.name, "' is encrypted");
  std::vector<uint8_t> out;
  if (e.method == 0) {
    PUP_CHECK(e.compressed_size == e.uncompressed_size, label_, "zip: stored entry '", e.name,
              "' sizes differ: got ", e.compressed_size, " compressed, ", e.uncompressed_size, " uncompressed");
    out.assign(data_ + e.data_offset, data_ + e.data_offset + e.compressed_size);
  } else if (e.method == 8) {
    PUP_CHECK(e.uncompressed_size <= max_inflated_, label_, "zip: entry '", e.name, "' inflates to ",
              e.uncompressed_size, " bytes, expected at most ", max_inflated_);
    PUP_CHECK(e.uncompressed_size <= e.compressed_size * kMaxDeflateRatio + 1024, label_, "zip: entry '",
              e.name, "' claims ", e.uncompressed_size, " bytes from ", e.compressed_size,
              " compressed, beyond what DEFLATE can encode");
    out = inflate_raw(data_ + e.data_offset, size_t(e.compressed_size), size_t(e.uncompressed_size),
                      label_ + ": '" + e.name + "'");
  } else {
    fail(label_, str("zip: entry '", e.name, "' uses compression method ", e.method,
                     ", expected 0 (stored) or 8 (deflate)"));
  }
  if (verify_crc) {
    uint32_t got = crc32(out.data(), out.size());
    PUP_CHECK(got == e.crc32, label_, "zip: CRC mismatch in '", e.name, "': got ", got, ", expected ", e.crc32);
  }
  return out;
}

}  // namespace pup::io
