#include "io/inflate.h"

#include <array>

#include "core/error.h"

namespace pup::io {

namespace {

constexpr int kMaxBits = 15;  // longest code DEFLATE allows
constexpr int kMaxLitLen = 288, kMaxDist = 30;

constexpr std::array<uint16_t, 29> kLenBase{3,  4,  5,  6,  7,  8,  9,  10, 11,  13,  15,  17,  19,  23, 27,
                                            31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258};
constexpr std::array<uint8_t, 29> kLenExtra{0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2,
                                            2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
constexpr std::array<uint16_t, 30> kDistBase{1,   2,   3,   4,   5,   7,    9,    13,   17,   25,
                                             33,  49,  65,  97,  129, 193,  257,  385,  513,  769,
                                             1025, 1537, 2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577};
constexpr std::array<uint8_t, 30> kDistExtra{0, 0, 0, 0, 1, 1, 2, 2,  3,  3,  4,  4,  5,  5,  6,
                                             6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13};

// Reads bits LSB-first, one input byte at a time, so that after aligning to a byte boundary no
// look-ahead bytes are buffered and a stored block starts exactly at `pos`.
class BitReader {
 public:
  BitReader(const uint8_t* d, size_t n, const std::string& where) : d_(d), n_(n), where_(where) {}

  uint32_t bits(int count) {
    while (cnt_ < count) {
      PUP_CHECK(pos_ < n_, where_, "deflate stream truncated: input ended at byte ", n_);
      buf_ |= uint64_t(d_[pos_++]) << cnt_;
      cnt_ += 8;
    }
    uint32_t v = uint32_t(buf_ & ((uint64_t(1) << count) - 1));
    buf_ >>= count;
    cnt_ -= count;
    return v;
  }
  void align() {
    buf_ = 0;
    cnt_ = 0;
  }
  size_t pos() const { return pos_; }
  size_t size() const { return n_; }
  const uint8_t* data() const { return d_; }
  void skip_bytes(size_t k) { pos_ += k; }
  const std::string& where() const { return where_; }

 private:
  const uint8_t* d_;
  size_t n_, pos_ = 0;
  uint64_t buf_ = 0;
  int cnt_ = 0;
  const std::string& where_;
};

// Canonical Huffman code: number of codes per length and the symbols in code order.
struct Huffman {
  std::array<uint16_t, kMaxBits + 1> count{};
  std::array<uint16_t, kMaxLitLen> symbol{};
};

// Incomplete codes are accepted (a lone distance code is legal) and fail only if a missing code
// is actually read; over-subscribed ones cannot be decoded consistently and are refused.
void build(Huffman& h, const uint8_t* lengths, int n, const std::string& where) {
  h.count.fill(0);
  for (int i = 0; i < n; ++i) h.count[lengths[i]]++;
  int left = 1;
  for (int len = 1; len <= kMaxBits; ++len) {
    left = left * 2 - h.count[len];
    PUP_CHECK(left >= 0, where, "deflate: over-subscribed Huffman code lengths");
  }
  std::array<uint16_t, kMaxBits + 2> offs{};
  for (int len = 1; len <= kMaxBits; ++len) offs[len + 1] = uint16_t(offs[len] + h.count[len]);
  for (int i = 0; i < n; ++i)
    if (lengths[i]) h.symbol[offs[lengths[i]]++] = uint16_t(i);
}

int decode(BitReader& br, const Huffman& h) {
  int code = 0, first = 0, index = 0;
  for (int len = 1; len <= kMaxBits; ++len) {
    code |= int(br.bits(1));
    int cnt = h.count[len];
    if (code - first < cnt) return h.symbol[index + code - first];
    index += cnt;
    first = (first + cnt) << 1;
    code <<= 1;
  }
  fail(br.where(), "deflate: invalid Huffman code in stream");
}

class Inflater {
 public:
  Inflater(BitReader& br, std::vector<uint8_t>& out, size_t limit) : br_(br), out_(out), limit_(limit) {}

  void run() {
    bool last = false;
    while (!last) {
      last = br_.bits(1);
      uint32_t type = br_.bits(2);
      if (type == 0) {
        stored();
      } else if (type == 1) {
        fixed();
      } else if (type == 2) {
        dynamic();
      } else {
        fail(br_.where(), "deflate: invalid block type 3");
      }
    }
  }

 private:
  void room(size_t n) {
    PUP_CHECK(n <= limit_ - out_.size(), br_.where(),
              "deflate: output exceeds the declared size: got more than ", limit_, " bytes");
  }

  void stored() {
    br_.align();
    PUP_CHECK(br_.size() - br_.pos() >= 4, br_.where(), "deflate: stored block header truncated");
    const uint8_t* p = br_.data() + br_.pos();
    uint32_t len = p[0] | p[1] << 8, nlen = p[2] | p[3] << 8;
    PUP_CHECK(len == (~nlen & 0xFFFFu), br_.where(), "deflate: stored block length check failed: got ",
              len, " and complement ", nlen);
    br_.skip_bytes(4);
    PUP_CHECK(br_.size() - br_.pos() >= len, br_.where(), "deflate: stored block truncated: needs ", len,
              " bytes, ", br_.size() - br_.pos(), " left");
    room(len);
    out_.insert(out_.end(), br_.data() + br_.pos(), br_.data() + br_.pos() + len);
    br_.skip_bytes(len);
  }

  void fixed() {
    static const auto codes = [] {
      std::array<Huffman, 2> hc;
      uint8_t len[kMaxLitLen];
      int i = 0;
      for (; i < 144; ++i) len[i] = 8;
      for (; i < 256; ++i) len[i] = 9;
      for (; i < 280; ++i) len[i] = 7;
      for (; i < 288; ++i) len[i] = 8;
      std::string where = "inflate";
      build(hc[0], len, 288, where);
      for (i = 0; i < kMaxDist; ++i) len[i] = 5;
      build(hc[1], len, kMaxDist, where);
      return hc;
    }();
    codes_block(codes[0], codes[1]);
  }

  void dynamic() {
    int nlen = int(br_.bits(5)) + 257, ndist = int(br_.bits(5)) + 1, ncode = int(br_.bits(4)) + 4;
    PUP_CHECK(nlen <= 286 && ndist <= 30, br_.where(), "deflate: bad code counts: got ", nlen,
              " literal/length and ", ndist, " distance codes, expected at most 286 and 30");
    static constexpr uint8_t kOrder[19] = {16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15};
    uint8_t lengths[kMaxLitLen + kMaxDist] = {};
    for (int i = 0; i < ncode; ++i) lengths[kOrder[i]] = uint8_t(br_.bits(3));
    Huffman lencode;
    build(lencode, lengths, 19, br_.where());
    int i = 0;
    while (i < nlen + ndist) {
      int sym = decode(br_, lencode);
      if (sym < 16) {
        lengths[i++] = uint8_t(sym);
        continue;
      }
      uint8_t value = 0;
      int repeat;
      if (sym == 16) {
        PUP_CHECK(i > 0, br_.where(), "deflate: repeat of a previous length with no previous length");
        value = lengths[i - 1];
        repeat = 3 + int(br_.bits(2));
      } else if (sym == 17) {
        repeat = 3 + int(br_.bits(3));
      } else {
        repeat = 11 + int(br_.bits(7));
      }
      PUP_CHECK(i + repeat <= nlen + ndist, br_.where(), "deflate: code length repeat runs past the table");
      while (repeat--) lengths[i++] = value;
    }
    PUP_CHECK(lengths[256] != 0, br_.where(), "deflate: block has no end-of-block code");
    Huffman lit, dist;
    build(lit, lengths, nlen, br_.where());
    build(dist, lengths + nlen, ndist, br_.where());
    codes_block(lit, dist);
  }

  void codes_block(const Huffman& lit, const Huffman& dist) {
    for (;;) {
      int sym = decode(br_, lit);
      if (sym < 256) {
        room(1);
        out_.push_back(uint8_t(sym));
        continue;
      }
      if (sym == 256) return;
      sym -= 257;
      PUP_CHECK(sym < 29, br_.where(), "deflate: invalid length symbol ", sym + 257);
      size_t len = kLenBase[sym] + br_.bits(kLenExtra[sym]);
      int ds = decode(br_, dist);
      PUP_CHECK(ds < 30, br_.where(), "deflate: invalid distance symbol ", ds);
      size_t d = kDistBase[ds] + br_.bits(kDistExtra[ds]);
      PUP_CHECK(d <= out_.size(), br_.where(), "deflate: distance reaches before the start: got ", d,
                ", expected at most ", out_.size());
      room(len);
      size_t from = out_.size() - d;
      // Byte by byte on purpose: a copy may overlap the bytes it produces (runs).
      for (size_t k = 0; k < len; ++k) out_.push_back(out_[from + k]);
    }
  }

  BitReader& br_;
  std::vector<uint8_t>& out_;
  size_t limit_;
};

}  // namespace

std::vector<uint8_t> inflate_raw(const uint8_t* data, size_t size, size_t expected_size,
                                 const std::string& where) {
  std::vector<uint8_t> out;
  out.reserve(expected_size);
  BitReader br(data, size, where);
  Inflater(br, out, expected_size).run();
  PUP_CHECK(out.size() == expected_size, where, "deflate: decoded size: got ", out.size(),
            " bytes, expected ", expected_size);
  return out;
}

}  // namespace pup::io
