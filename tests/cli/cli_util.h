#pragma once
// Running the built `puppeteer` binary from a test, and a scratch folder per test process.
#include <catch2/catch.hpp>

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <string>

namespace pup::test {

struct Run {
  int code = -1;
  std::string out;  // stdout and stderr together
};

inline Run puppeteer(const std::string& args) {
  std::string cmd = std::string(PUP_BINARY_DIR) + "/puppeteer " + args + " 2>&1";
  Run r;
  FILE* p = popen(cmd.c_str(), "r");
  REQUIRE(p != nullptr);
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  int st = pclose(p);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

// `name` inside a folder of the temporary directory private to this test process.
inline std::filesystem::path scratch(const std::string& tag, const std::string& name) {
  std::filesystem::path d = std::filesystem::temp_directory_path() / ("pup_" + tag + "_" + std::to_string(getpid()));
  std::filesystem::create_directories(d);
  return d / name;
}

}  // namespace pup::test
