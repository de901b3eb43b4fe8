#include "io/file_bytes.h"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "core/error.h"

namespace pup::io {

std::vector<uint8_t> read_file_bytes(const std::string& path, const std::string& where) {
  std::error_code ec;
  PUP_CHECK(!std::filesystem::is_directory(path, ec), where, "'", path, "' is a directory, expected a file");
  FILE* f = std::fopen(path.c_str(), "rb");
  PUP_CHECK(f != nullptr, where, "'", path, "': cannot open: ", std::strerror(errno));
  std::vector<uint8_t> out;
  uint8_t buf[1 << 16];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) out.insert(out.end(), buf, buf + n);
  bool err = std::ferror(f) != 0;
  std::fclose(f);
  PUP_CHECK(!err, where, "'", path, "': read error");
  return out;
}

std::string lower_extension(const std::string& path) {
  std::string e = std::filesystem::path(path).extension().string();
  for (char& c : e) c = char(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

std::string sniff_image_mime(const uint8_t* d, size_t n) {
  static const uint8_t png[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  if (n >= 8 && std::memcmp(d, png, 8) == 0) return "image/png";
  if (n >= 3 && d[0] == 0xFF && d[1] == 0xD8 && d[2] == 0xFF) return "image/jpeg";
  return "";
}

std::vector<std::string_view> split_tokens(std::string_view line) {
  std::vector<std::string_view> t;
  size_t i = 0, n = line.size();
  while (i < n) {
    while (i < n && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r' || line[i] == '\f' || line[i] == '\v'))
      ++i;
    size_t b = i;
    while (i < n && !(line[i] == ' ' || line[i] == '\t' || line[i] == '\r' || line[i] == '\f' || line[i] == '\v'))
      ++i;
    if (i > b) t.push_back(line.substr(b, i - b));
  }
  return t;
}

namespace {
template <class T>
bool parse_fp(std::string_view s, T* out) {
  if (s.empty()) return false;
  const char* b = s.data();
  const char* e = b + s.size();
  if (*b == '+') ++b;  // from_chars rejects a leading '+', which some writers emit
  auto r = std::from_chars(b, e, *out);
  if (r.ec == std::errc::result_out_of_range) {
    // Denormal or huge literals: fall back to strtod, which saturates instead of failing.
    std::string tmp(b, e);
    char* end = nullptr;
    double v = std::strtod(tmp.c_str(), &end);
    if (end != tmp.c_str() + tmp.size()) return false;
    *out = T(v);
    return true;
  }
  return r.ec == std::errc() && r.ptr == e;
}
}  // namespace

bool parse_float(std::string_view s, float* out) { return parse_fp(s, out); }
bool parse_double(std::string_view s, double* out) { return parse_fp(s, out); }

bool parse_int64(std::string_view s, int64_t* out) {
  if (s.empty()) return false;
  const char* b = s.data();
  const char* e = b + s.size();
  if (*b == '+') ++b;
  auto r = std::from_chars(b, e, *out);
  return r.ec == std::errc() && r.ptr == e;
}

}  // namespace pup::io
