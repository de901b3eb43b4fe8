#include "cli/options.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "core/error.h"

namespace pup::cli {

OptionParser::OptionParser(std::string cmd, int argc, char** argv) : command(std::move(cmd)) {
  for (int k = 0; k < argc; ++k) args_.emplace_back(argv[k]);
}

bool OptionParser::next() {
  while (i_ < args_.size()) {
    arg_ = args_[i_++];
    if (arg_ == "--help" || arg_ == "-h") {
      help = true;
      return false;
    }
    if (arg_.size() < 2 || arg_[0] != '-') {  // "-" alone is a path (stdin/stdout by convention)
      positional.push_back(arg_);
      continue;
    }
    if (is("-o", "--output")) {
      output = value();
    } else if (is("--threads")) {
      threads = int(int_value(1, 1 << 16));
      omp_set_num_threads(threads);
    } else if (is("--seed")) {
      seed = uint64_t(int_value(0));
    } else if (is("--quiet")) {
      quiet = true;
    } else if (is("--json")) {
      json = true;
    } else {
      return true;
    }
  }
  return false;
}

bool OptionParser::is(const char* name, const char* alias) const {
  return arg_ == name || (alias && arg_ == alias);
}

std::string OptionParser::value() {
  if (i_ >= args_.size()) fail(str(arg_, " needs a value"));
  return args_[i_++];
}

int64_t OptionParser::int_value(int64_t min, int64_t max) {
  std::string opt = arg_, s = value();
  int64_t v = 0;
  try {
    v = parse_int_option(s, opt.c_str());
  } catch (const UsageError&) {
    fail(str(opt, ": got '", s, "', expected an integer"));
  }
  if (v < min || v > max) {
    if (max == INT64_MAX) fail(str(opt, ": got ", v, ", expected at least ", min));
    fail(str(opt, ": got ", v, ", expected ", min, "..", max));
  }
  return v;
}

double OptionParser::double_value() {
  std::string opt = arg_, s = value();
  char* end = nullptr;
  double v = std::strtod(s.c_str(), &end);
  if (s.empty() || *end != '\0' || !std::isfinite(v)) fail(str(opt, ": got '", s, "', expected a number"));
  return v;
}

std::string OptionParser::choice(std::initializer_list<const char*> allowed) {
  std::string opt = arg_, s = value();
  std::vector<std::string> names;
  for (const char* a : allowed) {
    if (s == a) return s;
    names.emplace_back(a);
  }
  std::string expected;
  for (size_t k = 0; k < names.size(); ++k)
    expected += (k == 0 ? "" : k + 1 == names.size() ? " or " : ", ") + names[k];
  fail(str(opt, ": got '", s, "', expected ", expected));
}

std::vector<std::string> OptionParser::list_value() {
  std::string s = value();
  std::vector<std::string> out;
  size_t start = 0;
  while (start <= s.size()) {
    size_t end = s.find(',', start);
    if (end == std::string::npos) end = s.size();
    if (end > start) out.push_back(s.substr(start, end - start));
    start = end + 1;
  }
  return out;
}

void OptionParser::unknown() const { fail(str("unknown option: got '", arg_, "'")); }

void OptionParser::fail(const std::string& what) const { throw UsageError(str("[", command, "] ", what)); }

void OptionParser::expect_positional(size_t min, size_t max, const char* what) const {
  if (positional.size() > max)
    fail(str("expected ", what, ", got ", positional.size(), " arguments ('", join(positional, "', '"), "')"));
  if (positional.size() < min) fail(str("needs ", what));
}

std::string join(const std::vector<std::string>& items, const char* sep) {
  std::string s;
  for (size_t k = 0; k < items.size(); ++k) s += (k ? sep : "") + items[k];
  return s;
}

bool geometric_option(OptionParser& p, rig::GeometricSkeletonOptions& o) {
  if (p.is("--joints")) {
    o.joints = int(p.int_value(1, 100000));
  } else if (p.is("--detail")) {
    const std::string d = p.choice({"low", "medium", "high"});
    o.detail = d == "low"    ? rig::GeometricSkeletonOptions::Detail::Low
               : d == "high" ? rig::GeometricSkeletonOptions::Detail::High
                             : rig::GeometricSkeletonOptions::Detail::Medium;
  } else {
    return false;
  }
  return true;
}

bool neural_option(OptionParser& p, int64_t& points, int64_t& resolution, nn::Precision& precision) {
  if (p.is("--points")) points = p.int_value(1);
  else if (p.is("--resolution")) resolution = p.int_value(1);
  else if (p.is("--precision")) precision = nn::parse_precision(p.choice({"f32", "bf16", "int8"}));
  else return false;
  return true;
}

}  // namespace pup::cli
