#pragma once
// Training configuration files. Only io may include a JSON library, so train reads its own small
// JSON subset: objects, arrays, strings, numbers, booleans, null. A document becomes a flat map in
// the convention the nn config readers take (nested objects joined with '.', arrays kept as compact
// JSON text such as "[[64,1,8],[8,2,4]]", booleans "true"/"false", strings without quotes).
#include <cstdint>
#include <map>
#include <string>

namespace pup::train {

using FlatConfig = std::map<std::string, std::string>;

// Errors name `source` and the byte offset.
FlatConfig parse_flat_json(const std::string& text, const std::string& source = "config");
FlatConfig read_flat_json(const std::string& path);

// Entries under "<prefix>." with the prefix removed ("model.decoder.hidden_size" -> "hidden_size").
FlatConfig sub_config(const FlatConfig& c, const std::string& prefix);

// Typed reads with a default for absent keys; malformed values throw naming the key.
double config_double(const FlatConfig& c, const std::string& key, double def);
int64_t config_int(const FlatConfig& c, const std::string& key, int64_t def);
bool config_bool(const FlatConfig& c, const std::string& key, bool def);
std::string config_string(const FlatConfig& c, const std::string& key, const std::string& def);

// The map written back as a nested JSON document (checkpoint metadata, run directories).
std::string flat_to_json(const FlatConfig& c);

}  // namespace pup::train
