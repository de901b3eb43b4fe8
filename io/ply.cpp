// PLY (Stanford polygon files): the header declares elements and their typed properties; the body
// holds them in ascii or in binary of either byte order.
#include <bit>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <optional>

#include "core/error.h"
#include "io/file_bytes.h"
#include "io/mesh_io.h"

namespace pup::io {

namespace {

constexpr const char* kPly = "read_ply";

enum class Type { I8, U8, I16, U16, I32, U32, F32, F64 };

std::optional<Type> type_of(std::string_view s) {
  if (s == "char" || s == "int8") return Type::I8;
  if (s == "uchar" || s == "uint8") return Type::U8;
  if (s == "short" || s == "int16") return Type::I16;
  if (s == "ushort" || s == "uint16") return Type::U16;
  if (s == "int" || s == "int32") return Type::I32;
  if (s == "uint" || s == "uint32") return Type::U32;
  if (s == "float" || s == "float32") return Type::F32;
  if (s == "double" || s == "float64") return Type::F64;
  return std::nullopt;
}
size_t size_of(Type t) {
  switch (t) {
    case Type::I8:
    case Type::U8: return 1;
    case Type::I16:
    case Type::U16: return 2;
    case Type::I32:
    case Type::U32:
    case Type::F32: return 4;
    case Type::F64: return 8;
  }
  return 0;
}
bool is_integer(Type t) { return t != Type::F32 && t != Type::F64; }
double unit_scale(Type t) {  // colour channels stored as integers span the type's range
  switch (t) {
    case Type::U8: return 255.0;
    case Type::U16: return 65535.0;
    default: return 1.0;
  }
}

struct Property {
  std::string name;
  Type type = Type::F32;
  bool is_list = false;
  Type count_type = Type::U8;
};
struct Element {
  std::string name;
  uint64_t count = 0;
  std::vector<Property> props;
};

enum class Format { Ascii, BinaryLE, BinaryBE };

// Reads values one at a time from the body in whichever encoding the header declared.
class Body {
 public:
  Body(const std::vector<uint8_t>& b, size_t pos, Format f, int64_t line, const std::string& file)
      : b_(b), pos_(pos), f_(f), line_(line), file_(file) {}

  double read(Type t, const char* what) {
    if (f_ == Format::Ascii) return read_ascii(t, what);
    size_t n = size_of(t);
    PUP_CHECK(pos_ + n <= b_.size(), kPly, "'", file_, "': ", what, ": file ends at byte ", b_.size(),
              ", expected ", n, " more bytes at offset ", pos_, " (truncated)");
    uint8_t tmp[8];
    std::memcpy(tmp, b_.data() + pos_, n);
    pos_ += n;
    bool swap = (f_ == Format::BinaryBE) != (std::endian::native == std::endian::big);
    if (swap)
      for (size_t i = 0; i < n / 2; ++i) std::swap(tmp[i], tmp[n - 1 - i]);
    switch (t) {
      case Type::I8: return double(int8_t(tmp[0]));
      case Type::U8: return double(tmp[0]);
      case Type::I16: { int16_t v; std::memcpy(&v, tmp, 2); return v; }
      case Type::U16: { uint16_t v; std::memcpy(&v, tmp, 2); return v; }
      case Type::I32: { int32_t v; std::memcpy(&v, tmp, 4); return v; }
      case Type::U32: { uint32_t v; std::memcpy(&v, tmp, 4); return v; }
      case Type::F32: { float v; std::memcpy(&v, tmp, 4); return v; }
      case Type::F64: { double v; std::memcpy(&v, tmp, 8); return v; }
    }
    return 0;
  }
  // Where we are, for messages: a line in ascii, a byte offset in binary.
  std::string here() const { return f_ == Format::Ascii ? str("line ", line_) : str("byte ", pos_); }
  size_t remaining() const { return b_.size() - pos_; }

 private:
  double read_ascii(Type t, const char* what) {
    while (pos_ < b_.size() && std::isspace(b_[pos_])) {
      if (b_[pos_] == '\n') ++line_;
      ++pos_;
    }
    PUP_CHECK(pos_ < b_.size(), kPly, "'", file_, "': ", what, ": file ends at line ", line_,
              ", expected more values (truncated)");
    size_t s = pos_;
    while (pos_ < b_.size() && !std::isspace(b_[pos_])) ++pos_;
    std::string_view tok(reinterpret_cast<const char*>(b_.data()) + s, pos_ - s);
    double v;
    PUP_CHECK(parse_double(tok, &v), kPly, "'", file_, "' line ", line_, ": ", what, ": got '", tok,
              "', expected a number");
    if (is_integer(t))
      PUP_CHECK(v == std::floor(v), kPly, "'", file_, "' line ", line_, ": ", what, ": got '", tok,
                "', expected an integer");
    return v;
  }

  const std::vector<uint8_t>& b_;
  size_t pos_;
  Format f_;
  int64_t line_;
  const std::string& file_;
};

int prop_index(const Element& e, std::initializer_list<const char*> names) {
  for (const char* n : names)
    for (size_t i = 0; i < e.props.size(); ++i)
      if (!e.props[i].is_list && e.props[i].name == n) return int(i);
  return -1;
}

}  // namespace

rig::Mesh read_ply(const std::string& path) {
  std::vector<uint8_t> b = read_file_bytes(path, kPly);
  rig::Mesh m;
  m.source = path;
  // Header: text lines up to "end_header".
  size_t pos = 0;
  int64_t line = 0;
  Format fmt = Format::Ascii;
  bool have_format = false;
  std::vector<Element> elems;
  bool ended = false;
  while (pos < b.size()) {
    size_t e = pos;
    while (e < b.size() && b[e] != '\n') ++e;
    std::string_view l(reinterpret_cast<const char*>(b.data()) + pos, e - pos);
    ++line;
    pos = e < b.size() ? e + 1 : e;
    auto tok = split_tokens(l);
    if (line == 1) {
      PUP_CHECK(tok.size() == 1 && tok[0] == "ply", kPly, "'", path, "': first line: got '", l,
                "', expected 'ply'");
      continue;
    }
    if (tok.empty() || tok[0] == "comment" || tok[0] == "obj_info") continue;
    if (tok[0] == "format") {
      PUP_CHECK(tok.size() >= 2, kPly, "'", path, "' line ", line, ": format line without a format");
      if (tok[1] == "ascii") fmt = Format::Ascii;
      else if (tok[1] == "binary_little_endian") fmt = Format::BinaryLE;
      else if (tok[1] == "binary_big_endian") fmt = Format::BinaryBE;
      else fail(kPly, str("'", path, "' line ", line, ": format: got '", tok[1],
                          "', expected ascii, binary_little_endian or binary_big_endian"));
      have_format = true;
    } else if (tok[0] == "element") {
      int64_t n;
      PUP_CHECK(tok.size() == 3 && parse_int64(tok[2], &n) && n >= 0, kPly, "'", path, "' line ", line,
                ": got '", l, "', expected 'element <name> <count>'");
      elems.push_back({std::string(tok[1]), uint64_t(n), {}});
    } else if (tok[0] == "property") {
      PUP_CHECK(!elems.empty(), kPly, "'", path, "' line ", line, ": property before any element");
      Property p;
      if (tok.size() == 5 && tok[1] == "list") {
        auto ct = type_of(tok[2]), it = type_of(tok[3]);
        PUP_CHECK(ct && it && is_integer(*ct), kPly, "'", path, "' line ", line, ": list types: got '",
                  tok[2], " ", tok[3], "', expected an integer count type and a known item type");
        p = {std::string(tok[4]), *it, true, *ct};
      } else {
        auto t = tok.size() == 3 ? type_of(tok[1]) : std::nullopt;
        PUP_CHECK(t.has_value(), kPly, "'", path, "' line ", line, ": got '", l,
                  "', expected 'property <type> <name>' or 'property list <type> <type> <name>'");
        p = {std::string(tok[2]), *t, false, Type::U8};
      }
      elems.back().props.push_back(p);
    } else if (tok[0] == "end_header") {
      ended = true;
      break;
    } else {
      fail(kPly, str("'", path, "' line ", line, ": unknown header line '", l, "'"));
    }
  }
  PUP_CHECK(ended, kPly, "'", path, "': header has no end_header line (truncated or not PLY)");
  PUP_CHECK(have_format, kPly, "'", path, "': header has no format line");

  Body body(b, pos, fmt, line + 1, path);
  // Faces may come before vertices in a file; indices are checked against the declared count.
  int64_t declared_vertices = 0;
  for (const Element& el : elems)
    if (el.name == "vertex") declared_vertices = int64_t(el.count);
  for (const Element& el : elems) {
    // Refuse counts the rest of the file cannot hold before reserving memory for them.
    uint64_t min_bytes = 0;
    for (const Property& p : el.props) min_bytes += fmt == Format::Ascii ? 1 : size_of(p.is_list ? p.count_type : p.type);
    PUP_CHECK(min_bytes == 0 || el.count <= body.remaining() / min_bytes, kPly, "'", path, "': element '",
              el.name, "' count: got ", el.count, ", expected at most ", min_bytes ? body.remaining() / min_bytes : 0,
              " (what the remaining ", body.remaining(), " bytes can hold)");
    bool is_vertex = el.name == "vertex", is_face = el.name == "face";
    int ix = prop_index(el, {"x"}), iy = prop_index(el, {"y"}), iz = prop_index(el, {"z"});
    int inx = prop_index(el, {"nx"}), iny = prop_index(el, {"ny"}), inz = prop_index(el, {"nz"});
    int iu = prop_index(el, {"u", "s", "texture_u", "texture_s"});
    int iv = prop_index(el, {"v", "t", "texture_v", "texture_t"});
    int ir = prop_index(el, {"red", "r"}), ig = prop_index(el, {"green", "g"}), ib = prop_index(el, {"blue", "b"});
    int ia = prop_index(el, {"alpha", "a"});
    int ilist = -1;
    if (is_face)
      for (size_t i = 0; i < el.props.size(); ++i)
        if (el.props[i].is_list && (el.props[i].name == "vertex_indices" || el.props[i].name == "vertex_index"))
          ilist = int(i);
    if (is_vertex) {
      PUP_CHECK(ix >= 0 && iy >= 0 && iz >= 0, kPly, "'", path, "': vertex element lacks x, y or z");
      m.positions.reserve(el.count);
      if (inx >= 0 && iny >= 0 && inz >= 0) m.normals.reserve(el.count);
      if (iu >= 0 && iv >= 0) m.uvs.reserve(el.count);
      if (ir >= 0 && ig >= 0 && ib >= 0) m.colors.reserve(el.count);
    }
    if (is_face) PUP_CHECK(ilist >= 0, kPly, "'", path, "': face element has no vertex_indices list");
    std::vector<double> vals(el.props.size());
    std::vector<int64_t> poly;
    if (el.props.empty()) continue;  // no bytes per item: any count is read instantly, not looped over
    for (uint64_t k = 0; k < el.count; ++k) {
      for (size_t pi = 0; pi < el.props.size(); ++pi) {
        const Property& p = el.props[pi];
        if (!p.is_list) {
          vals[pi] = body.read(p.type, "element value");
          continue;
        }
        std::string where0 = body.here();
        double cnt = body.read(p.count_type, "list length");
        PUP_CHECK(cnt >= 0 && cnt <= double(body.remaining()), kPly, "'", path, "' ", where0, ": ", el.name, " ",
                  k, " list length: got ", cnt, ", expected at most what the file holds");
        bool keep = is_face && int(pi) == ilist;
        if (keep) poly.clear();
        for (int64_t c = 0; c < int64_t(cnt); ++c) {
          double v = body.read(p.type, "list item");
          if (!keep) continue;
          // Float-typed index lists exist; converting a huge or NaN value to int64 is undefined.
          PUP_CHECK(v == std::floor(v) && std::abs(v) < 9e18, kPly, "'", path, "' ", where0, ": face ", k,
                    " vertex index: got ", v, ", expected an integer");
          poly.push_back(int64_t(v));
        }
        if (keep) {
          PUP_CHECK(poly.size() >= 3, kPly, "'", path, "' ", where0, ": face ", k, " has ", poly.size(),
                    " corners, expected at least 3");
          for (size_t c = 0; c < poly.size(); ++c)
            PUP_CHECK(poly[c] >= 0 && poly[c] < declared_vertices, kPly, "'", path, "' ", where0, ": face ", k,
                      " vertex index: got ", poly[c], ", expected in [0, ", declared_vertices, ")");
          for (size_t c = 1; c + 1 < poly.size(); ++c)
            m.triangles.push_back({int32_t(poly[0]), int32_t(poly[c]), int32_t(poly[c + 1])});
        }
      }
      if (is_vertex) {
        rig::Vec3 p{float(vals[size_t(ix)]), float(vals[size_t(iy)]), float(vals[size_t(iz)])};
        for (int a = 0; a < 3; ++a)
          PUP_CHECK(std::isfinite(p[size_t(a)]), kPly, "'", path, "': vertex ", k,
                    " has a non-finite coordinate: got ", p[size_t(a)]);
        m.positions.push_back(p);
        if (inx >= 0 && iny >= 0 && inz >= 0)
          m.normals.push_back({float(vals[size_t(inx)]), float(vals[size_t(iny)]), float(vals[size_t(inz)])});
        if (iu >= 0 && iv >= 0) m.uvs.push_back({float(vals[size_t(iu)]), float(1.0 - vals[size_t(iv)])});
        if (ir >= 0 && ig >= 0 && ib >= 0) {
          std::array<float, 4> c{1, 1, 1, 1};
          int idx[4] = {ir, ig, ib, ia};
          for (int ch = 0; ch < 4; ++ch) {
            if (idx[ch] < 0) continue;
            double s = unit_scale(el.props[size_t(idx[ch])].type);
            c[size_t(ch)] = float(std::clamp(vals[size_t(idx[ch])] / s, 0.0, 1.0));
          }
          m.colors.push_back(c);
        }
      }
    }
  }
  PUP_CHECK(!m.positions.empty(), kPly, "'", path, "': no vertices");
  PUP_CHECK(!m.triangles.empty(), kPly, "'", path, "': no faces");
  add_default_material(m);
  rig::validate(m);
  return m;
}

}  // namespace pup::io
