#pragma once
// Fixture config.json files as the models' config readers take them (string -> string), shared by
// the golden tests. Tests may use nlohmann/json; the libraries outside io/ may not.
#include <catch2/catch.hpp>

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>

namespace pup::test {

inline nlohmann::json read_json(const std::string& path) {
  std::ifstream f(path);
  INFO("reading " << path);
  REQUIRE(f.good());
  return nlohmann::json::parse(f);
}

// Top-level booleans and numbers (integers exactly, floats as JSON text); nested values skipped.
inline std::map<std::string, std::string> json_scalars(const nlohmann::json& j, bool with_floats = true) {
  std::map<std::string, std::string> kv;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const auto& v = it.value();
    if (v.is_boolean()) kv[it.key()] = v.get<bool>() ? "true" : "false";
    else if (v.is_number_integer()) kv[it.key()] = std::to_string(v.get<int64_t>());
    else if (with_floats && v.is_number()) kv[it.key()] = v.dump();
  }
  return kv;
}

// Every leaf: nested keys joined by dots, lists as JSON text, strings unquoted.
inline void flatten_json(const nlohmann::json& j, const std::string& prefix, std::map<std::string, std::string>& kv) {
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string key = prefix.empty() ? it.key() : prefix + "." + it.key();
    const auto& v = it.value();
    if (v.is_object()) flatten_json(v, key, kv);
    else if (v.is_boolean()) kv[key] = v.get<bool>() ? "true" : "false";
    else if (v.is_number_integer()) kv[key] = std::to_string(v.get<int64_t>());
    else if (v.is_number() || v.is_array()) kv[key] = v.dump();
    else if (v.is_string()) kv[key] = v.get<std::string>();
  }
}

}  // namespace pup::test
