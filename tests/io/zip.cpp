// Zip container pieces of the .pth reader: CRC-32, the DEFLATE decoder, the archive reader, and
// SHA-256 (recorded by `puppeteer convert`). Reference numbers come from Python's zlib, zipfile and
// hashlib (independent implementations); the generating snippets are quoted next to each vector.
#include <catch2/catch.hpp>

#include <cstring>
#include <string>
#include <vector>

#include "core/error.h"
#include "io/crc32.h"
#include "io/inflate.h"
#include "io/sha256.h"
#include "io/zip_reader.h"
#include "zip_build.h"

using namespace pup;
using namespace pup::io;
using pup::test::from_hex;

namespace {

const uint8_t* u8(const std::string& s) { return reinterpret_cast<const uint8_t*>(s.data()); }

std::string inflate_str(const std::string& z, size_t n) {
  auto v = inflate_raw(u8(z), z.size(), n, "test");
  return std::string(v.begin(), v.end());
}

// Same generator as the Python that produced kTextDeflate: words picked by a 31-bit LCG.
std::string lcg_text(size_t n) {
  static const char* words[] = {"rig", "bone", "joint", "skin", "weight", "mesh", "pose", "the", "a", "of"};
  uint64_t x = 12345;
  std::string out;
  while (out.size() < n) {
    x = (x * 1103515245 + 12345) % (uint64_t(1) << 31);
    out += words[(x >> 16) % 10];
    out += ((x >> 8) % 7) ? ' ' : '\n';
  }
  out.resize(n);
  return out;
}

// zlib.compressobj(9, zlib.DEFLATED, -15) of lcg_text(3000): a dynamic-Huffman block.
const char* kTextDeflate =
    "6d565b6edc300cfce7297c351670b2dba2eb221ba0d7aff89ca15c20ebd8129fc321253d54be1fe7a1873d7f9fefc7f1e37a"
    "9dc7cfebf9fa3ebe9e9ffc797db09c1eef5fcf576eb9d49feb7dc69b09c8b6666f12d27fcfe7e72395f2dd6d993f28c44eaa"
    "f8be3f5c608542eb1e4f7c5b78f1e63190d0cd9b6b2d43a6629ed59e626fbe93a24bc0a4a5f23601d1da0dec2a24b7e03f5b"
    "47fe6bcbff23c444706d989484fb5cbc63e4ca88a76092eb437255a94ee2e2fe30574b6120991a30177faeef0f9435352a24"
    "4d37709a86dd17b1a1f2b540891f0c3e2d9b541a5a1eca78736f149d36611cd5ac929677b9c167883434204a3cb096c0f96a"
    "fa168a9b8c3567bd2208450961226411435a0ff929a707567a0e55a130b56714252cf045290bd7526a91209b4c08951a2cdf"
    "2b000f1b930144f65c1acf815bd715c17583a78fadc796a0d3483668a9b59b75681edadd6a295d504863b414b9ca1ba10a92"
    "31c83519caa7bbc8a2d9dea655a9533dd95a42c05f0ed2de58557ac92945ab293a13f06924dc6b455b1f4e37ba4519e740c8"
    "d8222d8a9ff0ed262fee14a105c7061a81ab1ac787fd9a62b9b38d70b788b6d2113178ed9359b731855a60f41527c103e080"
    "8232939aaf3a4a976c72639d87475b8c8d22544863f4ae6a30640d826cb383dbb9293c3820dc3ecae73301d929ca9c9c1bd6"
    "80232092a630e51c21226aad783af78604f314536334fae8d839f94675f80c6aa83c981c18941337cc7607603449230f52a7"
    "a4d0046a383d634fa1099d3adb20ace5fff11ac86b97b1bb44eec75a0d553ab9e8dc69eb7360e91cb83c89ba209cbf14cc55"
    "7e99551843e54e3e3a1695862a66cc7ef5f2074795149ab7a40eb566c4760057d59003f8b53aabc9c897129618618c148307"
    "b8e4a4f3e01f5d8ff6bbe138504613c8764cb63adaaecbc8634738c6790562ecbffe01"
    ;

// zipfile: 'a/stored.txt' stored, 'a/deflated.txt' deflated, and an archive comment that contains
// a decoy end-of-central-directory signature followed by 18 zero bytes.
const char* kPythonZip =
    "504b0304140000000000000021007877a60f0c0000000c0000000c000000612f73746f7265642e74787473746f726564"
    "206279746573504b030414000000080000002100a94430d1080000005a0000000e000000612f6465666c617465642e74"
    "78744b4c4a4ea40d0200504b01021403140000000000000021007877a60f0c0000000c0000000c000000000000000000"
    "0000800100000000612f73746f7265642e747874504b0102140314000000080000002100a94430d1080000005a000000"
    "0e0000000000000000000000800136000000612f6465666c617465642e747874504b0506000000000200020076000000"
    "6a0000001f006e6f746520504b050600000000000000000000000000000000000020656e64";

}  // namespace

TEST_CASE("io.zip: crc32 matches zlib and its bitwise twin") {
  const char* s = "123456789";
  CHECK(crc32(s, 9) == 0xCBF43926u);  // the standard check value
  CHECK(crc32("", 0) == 0u);
  std::string t = lcg_text(3000);
  CHECK(crc32(t.data(), t.size()) == 0x395df502u);  // zlib.crc32(lcg_text(3000))
  // Every length 0..40 and every start offset (the 8-byte loop and the tail), and chaining.
  for (size_t off = 0; off < 8; ++off)
    for (size_t n = 0; n + off <= 40; ++n) CHECK(crc32(t.data() + off, n) == crc32_naive(t.data() + off, n));
  CHECK(crc32(t.data() + 100, 900, crc32(t.data(), 100)) == crc32(t.data(), 1000));
}

TEST_CASE("io.zip: inflate fixed, dynamic and stored blocks") {
  CHECK(inflate_str(from_hex("0300"), 0).empty());  // zlib raw of b"": a fixed block holding only end-of-block
  // zlib level 6 of b"hello hello hello hello, deflate!": fixed Huffman with back-references.
  CHECK(inflate_str(from_hex("cb48cdc9c957c8402775145252d372124b521501"), 33) == "hello hello hello hello, deflate!");
  std::string t = lcg_text(3000);
  CHECK(inflate_str(from_hex(kTextDeflate), 3000) == t);
  // Stored blocks (hand-built): an empty non-final one, then two that span the 65535-byte limit.
  std::string big = lcg_text(70000);
  std::string z = std::string("\x00\x00\x00\xff\xff", 5) + pup::test::deflate_stored(big);
  CHECK(inflate_str(z, big.size()) == big);
}

TEST_CASE("io.zip: inflate rejects malformed streams with clear errors") {
  std::string t = lcg_text(3000), z = from_hex(kTextDeflate);
  CHECK_THROWS_WITH(inflate_str(z, 2999), Catch::Contains("exceeds the declared size"));
  CHECK_THROWS_WITH(inflate_str(z, 3001), Catch::Contains("decoded size: got 3000 bytes, expected 3001"));
  CHECK_THROWS_WITH(inflate_str(z.substr(0, z.size() / 2), 3000), Catch::Contains("truncated"));
  CHECK_THROWS_WITH(inflate_str(from_hex("07"), 10), Catch::Contains("invalid block type 3"));
  CHECK_THROWS_WITH(inflate_str(std::string("\x01\x05\x00\x00\x00", 5), 5), Catch::Contains("length check failed"));
  CHECK_THROWS_WITH(inflate_str(std::string("\x01\x05\x00\xfa\xff" "ab", 7), 5), Catch::Contains("stored block truncated"));
  // Fixed block whose first symbol is a match at distance 1 with nothing written yet:
  // length code 257 (0000001) then distance code 0 (00000), packed LSB first after the 3 header bits.
  CHECK_THROWS_WITH(inflate_str(std::string("\x03\x02\x00", 3), 3), Catch::Contains("distance reaches before the start"));
  // Every truncation and many single-byte corruptions: an error or a result, never a crash.
  for (size_t cut = 0; cut < z.size(); cut += 7) CHECK_THROWS_AS(inflate_str(z.substr(0, cut), 3000), pup::Error);
  for (size_t i = 0; i < z.size(); i += 3) {
    std::string c = z;
    c[i] = char(c[i] ^ 0x5A);
    try {
      inflate_str(c, 3000);
    } catch (const pup::Error&) {
    }
  }
}

TEST_CASE("io.zip: reads a zipfile-made archive with a decoy signature in its comment") {
  std::string img = from_hex(kPythonZip);
  ZipReader zr(u8(img), img.size(), "py.zip");
  REQUIRE(zr.entries().size() == 2);
  const ZipEntry* s = zr.find("a/stored.txt");
  const ZipEntry* d = zr.find("a/deflated.txt");
  REQUIRE(s);
  REQUIRE(d);
  CHECK(zr.find("a/missing") == nullptr);
  CHECK(s->method == 0);
  CHECK(d->method == 8);
  REQUIRE(zr.stored_data(*s) != nullptr);
  CHECK(std::string(reinterpret_cast<const char*>(zr.stored_data(*s)), 12) == "stored bytes");
  CHECK(zr.stored_data(*d) == nullptr);
  auto v = zr.extract(*d);
  std::string abc;
  for (int i = 0; i < 30; ++i) abc += "abc";
  CHECK(std::string(v.begin(), v.end()) == abc);
  zr.verify_stored_crc(*s);
}

TEST_CASE("io.zip: ZIP64 extras and end records, local padding, deflate") {
  using pup::test::ZipItem;
  std::string big = lcg_text(5000);
  std::string img = pup::test::build_zip({{"x/data.pkl", "pickle", false, true, 0},
                                          {"x/data/0", big, false, true, 37},
                                          {"x/data/1", big, true, false, 0}},
                                         true, "c");
  ZipReader zr(u8(img), img.size(), "z64.zip");
  REQUIRE(zr.entries().size() == 3);
  const ZipEntry* e0 = zr.find("x/data/0");
  REQUIRE(e0);
  CHECK(e0->uncompressed_size == 5000);
  CHECK(e0->data_offset == e0->local_header_offset + 30 + 8 + 37);
  CHECK(std::memcmp(zr.stored_data(*e0), big.data(), big.size()) == 0);
  auto v = zr.extract(*zr.find("x/data/1"));
  CHECK(std::string(v.begin(), v.end()) == big);
  auto p = zr.extract(*zr.find("x/data.pkl"));
  CHECK(std::string(p.begin(), p.end()) == "pickle");
}

TEST_CASE("io.zip: damaged archives give errors naming the archive") {
  using pup::test::ZipItem;
  std::string good = pup::test::build_zip({{"a/b", "0123456789", false, false, 0}, {"a/c", "xyz", true, false, 0}});
  auto open = [](const std::string& img) { ZipReader zr(u8(img), img.size(), "bad.zip"); };
  open(good);
  CHECK_THROWS_WITH(open("PK"), Catch::Contains("[bad.zip] zip: file too small"));
  CHECK_THROWS_WITH(open(std::string(100, 'x')), Catch::Contains("no end-of-central-directory"));
  // Truncating anywhere loses the end record or makes a record point past the end.
  for (size_t cut = 0; cut < good.size(); ++cut) CHECK_THROWS_AS(open(good.substr(0, cut)), pup::Error);

  size_t eocd = good.size() - 22;
  std::string c = good;
  c[eocd + 19] = char(0x7f);  // central directory offset far past the end
  CHECK_THROWS_WITH(open(c), Catch::Contains("central directory out of range"));
  c = good;
  c[eocd + 10] = 50;  // 50 entries claimed in a 2-entry directory
  c[eocd + 8] = 50;
  CHECK_THROWS_WITH(open(c), Catch::Contains("does not fit a central directory"));
  c = good;
  c[0] = 'Q';  // local header signature of the first entry
  CHECK_THROWS_WITH(open(c), Catch::Contains("bad local header signature for 'a/b'"));
  c = good;
  c[18] = char(0xff);  // compressed size in the local header is ignored, the central one rules...
  open(c);
  size_t cd = good.find(std::string("PK\x01\x02", 4));
  c = good;
  c[cd + 20] = char(0xf0);  // ...and a central compressed size past the end is caught
  c[cd + 24] = char(0xf0);
  CHECK_THROWS_WITH(open(c), Catch::Contains("data of 'a/b' runs past the end"));

  ZipReader zr(u8(good), good.size(), "bad.zip");
  ZipEntry e = *zr.find("a/c");
  e.crc32 ^= 1;
  CHECK_THROWS_WITH(zr.extract(e), Catch::Contains("CRC mismatch in 'a/c'"));
  e = *zr.find("a/c");
  e.uncompressed_size = uint64_t(1) << 40;
  CHECK_THROWS_WITH(zr.extract(e), Catch::Contains("inflates to"));
  e.uncompressed_size = 100000;
  CHECK_THROWS_WITH(zr.extract(e), Catch::Contains("beyond what DEFLATE can encode"));
  e.method = 12;
  CHECK_THROWS_WITH(zr.extract(e), Catch::Contains("compression method 12"));

  std::string dup = pup::test::build_zip({{"a", "1", false, false, 0}, {"a", "2", false, false, 0}});
  CHECK_THROWS_WITH(open(dup), Catch::Contains("duplicate entry 'a'"));
}

TEST_CASE("io.zip: sha256 matches FIPS 180-4 vectors") {
  CHECK(sha256_hex("", 0) == "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  CHECK(sha256_hex("abc", 3) == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  std::string two = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";  // 56 bytes: padding spills
  CHECK(sha256_hex(two.data(), two.size()) == "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  std::string mil(1000000, 'a');
  Sha256 h;  // fed in uneven pieces
  for (size_t pos = 0; pos < mil.size();) {
    size_t k = std::min<size_t>(mil.size() - pos, 1 + pos % 97);
    h.update(mil.data() + pos, k);
    pos += k;
  }
  CHECK(h.hex_digest() == "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}
