#include "train/config.h"

#include <cctype>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <vector>

#include "core/error.h"

namespace pup::train {

namespace {

struct Parser {
  const std::string& s;
  const std::string& src;
  size_t i = 0;
  FlatConfig out;

  [[noreturn]] void fail(const std::string& what) const {
    PUP_CHECK(false, "train.config", src, ": ", what, " at byte ", i);
    std::abort();
  }
  void ws() {
    while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
  }
  char peek() {
    ws();
    if (i >= s.size()) fail("unexpected end of document");
    return s[i];
  }
  void expect(char c) {
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++i;
  }
  std::string string_body() {
    expect('"');
    std::string r;
    while (true) {
      if (i >= s.size()) fail("unterminated string");
      char c = s[i++];
      if (c == '"') break;
      if (c == '\\') {
        if (i >= s.size()) fail("unterminated escape");
        char e = s[i++];
        switch (e) {
          case 'n': r += '\n'; break;
          case 't': r += '\t'; break;
          case 'r': r += '\r'; break;
          case 'b': r += '\b'; break;
          case 'f': r += '\f'; break;
          case 'u': {
            if (i + 4 > s.size()) fail("short \\u escape");
            unsigned cp = unsigned(std::strtoul(s.substr(i, 4).c_str(), nullptr, 16));
            i += 4;
            // Only the ASCII range is needed by configs; others are kept as UTF-8 of the BMP point.
            if (cp < 0x80) r += char(cp);
            else if (cp < 0x800) { r += char(0xC0 | (cp >> 6)); r += char(0x80 | (cp & 0x3F)); }
            else { r += char(0xE0 | (cp >> 12)); r += char(0x80 | ((cp >> 6) & 0x3F)); r += char(0x80 | (cp & 0x3F)); }
            break;
          }
          default: r += e;
        }
      } else {
        r += c;
      }
    }
    return r;
  }
  // Any value as compact JSON text (for array contents).
  std::string compact() {
    char c = peek();
    if (c == '"') {
      std::string b = string_body();
      return "\"" + b + "\"";
    }
    if (c == '[' || c == '{') {
      char close = c == '[' ? ']' : '}';
      ++i;
      std::string r(1, c);
      if (peek() == close) {
        ++i;
        return r + close;
      }
      while (true) {
        if (c == '{') {
          r += "\"" + string_body() + "\":";
          expect(':');
        }
        r += compact();
        char n = peek();
        ++i;
        if (n == close) return r + close;
        if (n != ',') fail("expected ',' or a closing bracket");
        r += ',';
      }
    }
    return scalar();
  }
  std::string scalar() {
    ws();
    size_t b = i;
    while (i < s.size() && (std::isalnum(static_cast<unsigned char>(s[i])) || s[i] == '-' || s[i] == '+' || s[i] == '.'))
      ++i;
    if (b == i) fail("expected a value");
    return s.substr(b, i - b);
  }
  void value(const std::string& key) {
    char c = peek();
    if (c == '{') {
      object(key);
    } else if (c == '"') {
      out[key] = string_body();
    } else if (c == '[') {
      out[key] = compact();
    } else {
      std::string v = scalar();
      if (v != "null") out[key] = v;
    }
  }
  void object(const std::string& prefix) {
    expect('{');
    if (peek() == '}') {
      ++i;
      return;
    }
    while (true) {
      std::string k = string_body();
      expect(':');
      value(prefix.empty() ? k : prefix + "." + k);
      char n = peek();
      ++i;
      if (n == '}') return;
      if (n != ',') fail("expected ',' or '}'");
    }
  }
};

}  // namespace

FlatConfig parse_flat_json(const std::string& text, const std::string& source) {
  Parser p{text, source, 0, {}};
  p.object("");
  p.ws();
  PUP_CHECK(p.i == text.size(), "train.config", source, ": trailing characters at byte ", p.i);
  return p.out;
}

FlatConfig read_flat_json(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  PUP_CHECK(bool(f), "train.config", "cannot open '", path, "'");
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_flat_json(ss.str(), path);
}

FlatConfig sub_config(const FlatConfig& c, const std::string& prefix) {
  FlatConfig r;
  const std::string p = prefix + ".";
  for (const auto& [k, v] : c)
    if (k.compare(0, p.size(), p) == 0) r[k.substr(p.size())] = v;
  return r;
}

double config_double(const FlatConfig& c, const std::string& key, double def) {
  auto it = c.find(key);
  if (it == c.end()) return def;
  char* end = nullptr;
  double v = std::strtod(it->second.c_str(), &end);
  PUP_CHECK(end && *end == 0 && !it->second.empty(), "train.config", key, ": got '", it->second,
            "', expected a number");
  return v;
}

int64_t config_int(const FlatConfig& c, const std::string& key, int64_t def) {
  auto it = c.find(key);
  if (it == c.end()) return def;
  double v = config_double(c, key, 0);
  PUP_CHECK(v == double(int64_t(v)), "train.config", key, ": got '", it->second, "', expected an integer");
  return int64_t(v);
}

bool config_bool(const FlatConfig& c, const std::string& key, bool def) {
  auto it = c.find(key);
  if (it == c.end()) return def;
  if (it->second == "true" || it->second == "1") return true;
  if (it->second == "false" || it->second == "0") return false;
  PUP_CHECK(false, "train.config", key, ": got '", it->second, "', expected true or false");
  return def;
}

std::string config_string(const FlatConfig& c, const std::string& key, const std::string& def) {
  auto it = c.find(key);
  return it == c.end() ? def : it->second;
}

namespace {

bool looks_literal(const std::string& v) {
  if (v == "true" || v == "false") return true;
  if (!v.empty() && (v[0] == '[' || v[0] == '{')) return true;
  char* end = nullptr;
  std::strtod(v.c_str(), &end);
  return !v.empty() && end && *end == 0;
}

std::string quote(const std::string& v) {
  std::string r = "\"";
  for (char c : v) {
    if (c == '"' || c == '\\') r += '\\';
    if (c == '\n') { r += "\\n"; continue; }
    r += c;
  }
  return r + "\"";
}

}  // namespace

std::string flat_to_json(const FlatConfig& c) {
  // The map is sorted, so keys sharing a prefix are adjacent: open and close objects as the
  // dotted paths change.
  std::string r = "{";
  std::vector<std::string> open;
  bool first = true;
  for (const auto& [k, v] : c) {
    std::vector<std::string> parts;
    size_t b = 0;
    for (size_t e; (e = k.find('.', b)) != std::string::npos; b = e + 1) parts.push_back(k.substr(b, e - b));
    std::string leaf = k.substr(b);
    size_t common = 0;
    while (common < open.size() && common < parts.size() && open[common] == parts[common]) ++common;
    while (open.size() > common) {
      r += "}";
      open.pop_back();
      first = false;
    }
    for (size_t p = common; p < parts.size(); ++p) {
      if (!first) r += ",";
      r += quote(parts[p]) + ":{";
      open.push_back(parts[p]);
      first = true;
    }
    if (!first) r += ",";
    r += quote(leaf) + ":" + (looks_literal(v) ? v : quote(v));
    first = false;
  }
  while (!open.empty()) {
    r += "}";
    open.pop_back();
  }
  return r + "}";
}

}  // namespace pup::train
