#pragma once
// Reading model hyper-parameters given as strings (a fixture's config.json flattened, or
// safetensors metadata). `where` names the config in errors: "[SkinningConfig] 'depth': got ...".
#include <cstdint>
#include <cstdlib>
#include <string>

#include "core/error.h"

namespace pup::nn {

inline int64_t config_int(const char* where, const std::string& key, const std::string& v) {
  char* end = nullptr;
  long long r = std::strtoll(v.c_str(), &end, 10);
  PUP_CHECK(!v.empty() && end && *end == '\0', where, "'", key, "': got \"", v, "\", expected an integer");
  return int64_t(r);
}

inline double config_double(const char* where, const std::string& key, const std::string& v) {
  char* end = nullptr;
  double r = std::strtod(v.c_str(), &end);
  PUP_CHECK(!v.empty() && end && *end == '\0', where, "'", key, "': got \"", v, "\", expected a number");
  return r;
}

inline bool config_bool(const char* where, const std::string& key, const std::string& v) {
  if (v == "true" || v == "True" || v == "1") return true;
  if (v == "false" || v == "False" || v == "0") return false;
  fail(where, str("'", key, "': got \"", v, "\", expected true or false"));
}

}  // namespace pup::nn
