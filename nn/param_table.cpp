#include "nn/param_table.h"

#include <cctype>
#include <map>
#include <sstream>
#include <vector>

namespace pup::nn {

namespace {

// "a.12.b.3.c" -> pattern "a.{}.b.{}.c" and indices {12, 3}.
std::pair<std::string, std::vector<int64_t>> split_indices(const std::string& name) {
  std::string pat;
  std::vector<int64_t> idx;
  size_t i = 0;
  while (i < name.size()) {
    bool seg_start = i == 0 || name[i - 1] == '.';
    size_t j = i;
    while (j < name.size() && std::isdigit(static_cast<unsigned char>(name[j]))) ++j;
    if (seg_start && j > i && (j == name.size() || name[j] == '.')) {
      idx.push_back(std::stoll(name.substr(i, j - i)));
      pat += "{}";
      i = j;
    } else {
      pat += name[i++];
    }
  }
  return {pat, idx};
}

std::string range_text(const std::vector<int64_t>& v) {
  // Contiguous runs print as {a..b}; anything else lists the values.
  bool contiguous = !v.empty();
  for (size_t i = 1; i < v.size(); ++i) contiguous = contiguous && v[i] == v[i - 1] + 1;
  if (v.size() == 1) return std::to_string(v[0]);
  if (contiguous) return "{" + std::to_string(v.front()) + ".." + std::to_string(v.back()) + "}";
  std::string s = "{";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? "," : "") + std::to_string(v[i]);
  return s + "}";
}

}  // namespace

bool ParamFilter::keeps(const std::string& name) const {
  auto starts = [&](const std::string& p) { return name.compare(0, p.size(), p) == 0; };
  bool in = include.empty();
  for (const std::string& p : include) in = in || starts(p);
  for (const std::string& p : exclude) in = in && !starts(p);
  return in;
}

std::string param_table_markdown(const ParamRegistry& reg, const ParamFilter& filter) {
  // Group rows by (pattern, shape, kind); fold the first index position over the group.
  struct Group {
    std::string pattern;
    Shape shape;
    SlotKind kind;
    std::vector<std::vector<int64_t>> indices;
  };
  std::vector<Group> groups;
  std::map<std::string, size_t> where;
  int64_t total = 0, count = 0;
  for (const SlotInfo& s : reg.list()) {
    if (!filter.keeps(s.name)) continue;
    ++count;
    auto [pat, idx] = split_indices(s.name);
    std::string key = pat + "|" + shape_str(s.shape) + (s.kind == SlotKind::Buffer ? "b" : "p");
    auto it = where.find(key);
    if (it == where.end()) {
      where[key] = groups.size();
      groups.push_back({pat, s.shape, s.kind, {idx}});
    } else {
      groups[it->second].indices.push_back(idx);
    }
    int64_t n = 1;
    for (int64_t d : s.shape) n *= d < 0 ? 0 : d;
    total += n;
  }
  std::ostringstream os;
  os << "| name | shape | kind |\n|---|---|---|\n";
  for (const Group& g : groups) {
    // Each index position collapses to the set of values it takes across the group.
    size_t npos = g.indices.front().size();
    std::vector<std::vector<int64_t>> values(npos);
    for (size_t p = 0; p < npos; ++p) {
      std::map<int64_t, bool> seen;
      for (const auto& ix : g.indices) seen[ix[p]] = true;
      for (auto& [v, _] : seen) values[p].push_back(v);
    }
    std::string name;
    size_t p = 0;
    for (size_t i = 0; i < g.pattern.size(); ++i) {
      if (g.pattern.compare(i, 2, "{}") == 0) {
        name += range_text(values[p++]);
        ++i;
      } else {
        name += g.pattern[i];
      }
    }
    os << "| `" << name << "` | " << shape_str(g.shape) << " | "
       << (g.kind == SlotKind::Buffer ? "buffer" : "param") << " |\n";
  }
  os << "\n" << count << " tensors, " << total << " elements.\n";
  return os.str();
}

}  // namespace pup::nn
