#pragma once
// The one option parser of the subcommands. It consumes what every command shares (--help,
// -o/--output, --threads, --seed, --quiet, --json) and the positional arguments, and hands every
// other option back to the command's loop, which reads its value through value()/int_value()/
// choice(). Every mistake is a UsageError ("[command] ..."), which the commands turn into exit 1.
//
//   OptionParser p("rig", argc, argv);
//   while (p.next()) {
//     if (p.is("--joints")) joints = p.int_value(1);
//     else p.unknown();
//   }
//   if (p.help) ...
#include <cstdint>
#include <cstdio>
#include <initializer_list>
#include <optional>
#include <string>
#include <vector>

#include "cli/neural_models.h"  // UsageError
#include "nn/precision.h"
#include "rig/geometric_skeleton.h"

namespace pup::cli {

class OptionParser {
 public:
  OptionParser(std::string command, int argc, char** argv);

  // Advances to the next command-specific option and returns true, or returns false at the end
  // or at --help (then `help` is set and the rest is not read).
  bool next();
  const std::string& arg() const { return arg_; }
  bool is(const char* name, const char* alias = nullptr) const;

  // The value following the current option; throws when it is missing.
  std::string value();
  int64_t int_value(int64_t min = INT64_MIN, int64_t max = INT64_MAX);
  double double_value();
  // One of `allowed`, else a UsageError listing them.
  std::string choice(std::initializer_list<const char*> allowed);
  // Comma-separated list (empty items dropped).
  std::vector<std::string> list_value();
  [[noreturn]] void unknown() const;
  [[noreturn]] void fail(const std::string& what) const;

  // Checks the positional count; `what` names them in the error ("one input mesh").
  void expect_positional(size_t min, size_t max, const char* what) const;

  const std::string command;
  bool help = false, quiet = false, json = false;
  std::string output;
  std::optional<uint64_t> seed;
  int threads = 0;  // 0: not given (all cores); applied to OpenMP when parsed
  std::vector<std::string> positional;

 private:
  std::vector<std::string> args_;
  size_t i_ = 0;
  std::string arg_;
};

// Runs `body` (the parse; returns false for --help), printing a UsageError with the usage text
// on stderr. Returns 1 then, 0 when --help printed the usage on stdout, -1 to go on.
template <class F>
int parse_or_usage(const char* usage, F&& body) {
  try {
    if (!body()) {
      std::fputs(usage, stdout);
      return 0;
    }
  } catch (const UsageError& e) {
    std::fprintf(stderr, "%s\n\n%s", e.what(), usage);
    return 1;
  }
  return -1;
}

std::string join(const std::vector<std::string>& items, const char* sep);

// Option groups several commands take; each consumes the parser's current option when it is one
// of its own and returns whether it did.
// --joints N, --detail low|medium|high: the geometric skeleton.
bool geometric_option(OptionParser& p, rig::GeometricSkeletonOptions& o);
// --points N, --resolution N, --precision f32|bf16|int8: the neural models' inputs and weights.
bool neural_option(OptionParser& p, int64_t& points, int64_t& resolution, nn::Precision& precision);

}  // namespace pup::cli
