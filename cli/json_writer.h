#pragma once
// A JSON object written key by key in insertion order, for the commands' --json reports (the
// cli stays off the json library, which only io may include).
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "cli/neural_models.h"  // json_string

namespace pup::cli {

// %g with `digits` significant digits; null for NaN and infinities (JSON has neither).
inline std::string json_number(double v, int digits = 6) {
  if (!std::isfinite(v)) return "null";
  char b[64];
  std::snprintf(b, sizeof b, "%.*g", digits, v);
  return b;
}

class JsonObject {
 public:
  JsonObject& str(const std::string& k, const std::string& v) { return raw(k, "\"" + json_string(v) + "\""); }
  JsonObject& num(const std::string& k, double v, int digits = 6) { return raw(k, json_number(v, digits)); }
  JsonObject& integer(const std::string& k, int64_t v) { return raw(k, std::to_string(v)); }
  JsonObject& boolean(const std::string& k, bool v) { return raw(k, v ? "true" : "false"); }
  JsonObject& raw(const std::string& k, const std::string& json) {
    body_ += (body_.empty() ? "\"" : ",\"") + json_string(k) + "\":" + json;
    return *this;
  }
  std::string dump() const { return "{" + body_ + "}"; }

 private:
  std::string body_;
};

inline std::string json_array(const std::vector<std::string>& raw_items) {
  std::string s = "[";
  for (size_t i = 0; i < raw_items.size(); ++i) s += (i ? "," : "") + raw_items[i];
  return s + "]";
}
inline std::string json_quoted(const std::string& s) { return "\"" + json_string(s) + "\""; }

}  // namespace pup::cli
