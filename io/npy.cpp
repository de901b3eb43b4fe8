// NumPy .npy files (the format of CoTracker's cached tracks). The header is a Python dict literal;
// we parse only the three keys the format defines, strictly, and check the declared size against
// the file before allocating anything.
#include <algorithm>
#include <bit>
#include <cstring>
#include <limits>
#include <string_view>

#include "core/error.h"
#include "io/atomic_file.h"
#include "io/file_bytes.h"
#include "io/frames.h"

namespace pup::io {

static_assert(std::endian::native == std::endian::little, "npy reading assumes a little-endian host");

namespace {

constexpr const char* kRead = "read_npy";
constexpr const char* kWrite = "write_npy";
constexpr char kMagic[] = "\x93NUMPY";
// A header or shape beyond these is a corrupt file, not a real array.
constexpr uint32_t kMaxHeader = 1u << 20;
constexpr int kMaxDims = 32;

template <class... A>
[[noreturn]] void bad(const std::string& file, const A&... parts) {
  fail(kRead, str("'", file, "': ", parts...));
}

struct Parser {
  std::string_view s;
  size_t i = 0;
  const std::string& file;
  void ws() {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t' || s[i] == '\n' || s[i] == '\r')) ++i;
  }
  bool eat(char c) {
    ws();
    if (i < s.size() && s[i] == c) {
      ++i;
      return true;
    }
    return false;
  }
  void expect(char c) {
    if (!eat(c)) bad(file, "malformed header at byte ", i, ": expected '", c, "' in ", s);
  }
  std::string quoted() {
    ws();
    if (i >= s.size() || (s[i] != '\'' && s[i] != '"')) bad(file, "malformed header: expected a string at byte ", i);
    char q = s[i++];
    size_t j = s.find(q, i);
    if (j == std::string_view::npos) bad(file, "malformed header: unterminated string");
    std::string r(s.substr(i, j - i));
    i = j + 1;
    return r;
  }
  int64_t integer() {
    ws();
    size_t j = i;
    while (j < s.size() && s[j] >= '0' && s[j] <= '9') ++j;
    if (j == i || j - i > 18) bad(file, "malformed shape entry at byte ", i, " (expected a non-negative integer)");
    int64_t v = 0;
    for (size_t k = i; k < j; ++k) v = v * 10 + (s[k] - '0');
    // Python 2 era writers append L to longs.
    if (j < s.size() && s[j] == 'L') ++j;
    i = j;
    return v;
  }
  bool boolean() {
    ws();
    if (s.substr(i, 4) == "True") return i += 4, true;
    if (s.substr(i, 5) == "False") return i += 5, false;
    bad(file, "malformed header: fortran_order must be True or False");
  }
};

struct Descr {
  DType dtype;     // in memory
  int src_bytes;   // per element in the file
  bool is_signed;  // integer sources
  bool floating;
};

Descr parse_descr(const std::string& d, const std::string& file) {
  if (d.size() < 3) bad(file, "dtype '", d, "' is not supported (expected <f4, <f8, <f2, <i4, <i8, |u1 or |b1)");
  char order = d[0];
  std::string k = d.substr(1);
  bool single = k == "u1" || k == "b1" || k == "i1";
  if (order == '>' && !single)
    bad(file, "dtype '", d, "' is big-endian; convert it with arr.astype(arr.dtype.newbyteorder('<'))");
  if (order != '<' && order != '|' && order != '=' && !(order == '>' && single))
    bad(file, "dtype '", d, "': unknown byte order '", order, "'");
  if (k == "f4") return {DType::F32, 4, true, true};
  if (k == "f8") return {DType::F64, 8, true, true};
  if (k == "f2") return {DType::F16, 2, true, true};
  if (k == "i8") return {DType::I64, 8, true, false};
  if (k == "i4") return {DType::I64, 4, true, false};
  if (k == "i2") return {DType::I64, 2, true, false};
  if (k == "i1") return {DType::I64, 1, true, false};
  if (k == "u1") return {DType::U8, 1, false, false};
  if (k == "b1") return {DType::Bool, 1, false, false};
  bad(file, "dtype '", d, "' is not supported (expected <f4, <f8, <f2, <i4, <i8, |u1 or |b1)");
}

}  // namespace

Tensor read_npy(const std::string& path) {
  std::vector<uint8_t> bytes = read_file_bytes(path, kRead);
  const size_t n = bytes.size();
  if (n < 10 || std::memcmp(bytes.data(), kMagic, 6) != 0) bad(path, "not a .npy file (no \\x93NUMPY magic)");
  const int major = bytes[6], minor = bytes[7];
  if (major < 1 || major > 3 || minor != 0)
    bad(path, "format version ", major, ".", minor, " is not supported (expected 1.0, 2.0 or 3.0)");
  size_t pos = 8;
  uint32_t hlen = 0;
  if (major == 1) {
    hlen = uint32_t(bytes[8]) | uint32_t(bytes[9]) << 8;
    pos = 10;
  } else {
    if (n < 12) bad(path, "truncated header");
    std::memcpy(&hlen, &bytes[8], 4);
    pos = 12;
  }
  if (hlen > kMaxHeader) bad(path, "header length ", hlen, " bytes is absurd (corrupt file)");
  if (pos + hlen > n) bad(path, "truncated: header of ", hlen, " bytes but the file has ", n - pos, " after the prefix");
  std::string header(reinterpret_cast<const char*>(&bytes[pos]), hlen);
  pos += hlen;

  Parser p{header, 0, path};
  std::string descr;
  bool fortran = false, have_descr = false, have_order = false, have_shape = false;
  Shape shape;
  p.expect('{');
  while (!p.eat('}')) {
    std::string key = p.quoted();
    p.expect(':');
    if (key == "descr") {
      descr = p.quoted();
      have_descr = true;
    } else if (key == "fortran_order") {
      fortran = p.boolean();
      have_order = true;
    } else if (key == "shape") {
      p.expect('(');
      while (!p.eat(')')) {
        shape.push_back(p.integer());
        if (int(shape.size()) > kMaxDims) bad(path, "shape has more than ", kMaxDims, " dimensions");
        if (!p.eat(',')) {
          p.expect(')');
          break;
        }
      }
      have_shape = true;
    } else {
      bad(path, "unknown header key '", key, "' (structured dtypes are not supported)");
    }
    if (!p.eat(',')) {
      p.expect('}');
      break;
    }
  }
  if (!have_descr || !have_order || !have_shape) bad(path, "header lacks one of 'descr', 'fortran_order', 'shape'");
  Descr d = parse_descr(descr, path);

  // Shape product with overflow checks, then against the bytes actually present.
  uint64_t count = 1;
  for (int64_t s : shape) {
    if (s != 0 && count > uint64_t(std::numeric_limits<int64_t>::max()) / uint64_t(s))
      bad(path, "shape ", shape_str(shape), " is absurd (element count overflows)");
    count *= uint64_t(s);
  }
  const uint64_t avail = n - pos;
  if (count > avail / uint64_t(d.src_bytes))
    bad(path, "truncated: shape ", shape_str(shape), " of '", descr, "' needs ", count * uint64_t(d.src_bytes),
        " data bytes, the file has ", avail);

  // Fortran order is the C-order array of the reversed shape, transposed.
  Shape mem_shape = shape;
  if (fortran) std::reverse(mem_shape.begin(), mem_shape.end());
  Tensor t = empty(mem_shape, d.dtype);
  const uint8_t* src = &bytes[pos];
  if (d.dtype == DType::I64 && d.src_bytes != 8) {
    int64_t* o = t.data<int64_t>();
    for (uint64_t i = 0; i < count; ++i) {
      const uint8_t* e = src + i * uint64_t(d.src_bytes);
      if (d.src_bytes == 4) {
        int32_t v;
        std::memcpy(&v, e, 4);
        o[i] = v;
      } else if (d.src_bytes == 2) {
        int16_t v;
        std::memcpy(&v, e, 2);
        o[i] = v;
      } else {
        o[i] = int8_t(e[0]);
      }
    }
  } else if (count > 0) {
    std::memcpy(t.raw_data(), src, count * uint64_t(d.src_bytes));
    if (d.dtype == DType::Bool) {
      uint8_t* o = t.data<uint8_t>();
      for (uint64_t i = 0; i < count; ++i) o[i] = o[i] != 0;
    }
  }
  if (!fortran || shape.size() < 2) return fortran ? t.contiguous() : t;
  Shape strides(shape.size());
  int64_t st = 1;
  for (size_t k = 0; k < shape.size(); ++k) {
    strides[k] = st;
    st *= std::max<int64_t>(shape[k], 1);
  }
  return make_view(t, shape, strides, 0).contiguous();
}

void write_npy(const std::string& path, const Tensor& t, const std::vector<std::string>& inputs) {
  PUP_CHECK(t.defined(), kWrite, "'", path, "': undefined tensor");
  Tensor c = t.detach();
  const char* descr = nullptr;
  switch (c.dtype()) {
    case DType::F32: descr = "<f4"; break;
    case DType::F64: descr = "<f8"; break;
    case DType::F16: descr = "<f2"; break;
    // NumPy has no bfloat16: widened to f32, which is exact.
    case DType::BF16: c = c.to(DType::F32), descr = "<f4"; break;
    case DType::I32: descr = "<i4"; break;
    case DType::I64: descr = "<i8"; break;
    case DType::U8: descr = "|u1"; break;
    case DType::Bool: descr = "|b1"; break;
  }
  c = c.contiguous();
  std::string shape = "(";
  for (size_t k = 0; k < c.shape().size(); ++k) shape += std::to_string(c.shape()[k]) + (c.shape().size() == 1 ? "," : k + 1 < c.shape().size() ? ", " : "");
  shape += ")";
  std::string header = std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': " + shape + ", }";
  // Prefix + header + '\n' padded with spaces to a multiple of 64, as numpy writes it.
  size_t prefix = 10;
  size_t total = (prefix + header.size() + 1 + 63) / 64 * 64;
  int major = 1;
  if (total - prefix > 65535) {
    major = 2;
    prefix = 12;
    total = (prefix + header.size() + 1 + 63) / 64 * 64;
  }
  header.append(total - prefix - header.size() - 1, ' ');
  header += '\n';
  std::string out(kMagic, 6);
  out += char(major);
  out += char(0);
  uint32_t hl = uint32_t(header.size());
  if (major == 1) {
    out += char(hl & 0xff);
    out += char(hl >> 8);
  } else {
    out.append(reinterpret_cast<const char*>(&hl), 4);
  }
  out += header;
  const size_t nb = size_t(c.numel()) * dtype_size(c.dtype());
  if (nb) out.append(static_cast<const char*>(c.raw_data()), nb);
  write_file_atomic(path, out, AtomicWriteOptions{inputs});
}

}  // namespace pup::io
