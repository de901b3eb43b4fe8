#pragma once
// Locating ../shared. Fixture tests skip with a message when it is absent (the build never needs
// it); CI has it, so CI runs them. PUP_SHARED in the environment overrides the compiled-in path.
#include <cstdlib>
#include <filesystem>
#include <string>

namespace pup::test {

inline std::string shared_dir() {
  if (const char* e = std::getenv("PUP_SHARED")) return e;
  return PUP_SHARED_DIR;
}

inline bool have_shared(const std::string& rel) {
  return std::filesystem::exists(std::filesystem::path(shared_dir()) / rel);
}

}  // namespace pup::test

// Returns from the test with a warning when ../shared/<rel> is missing.
#define REQUIRE_SHARED_OR_SKIP(rel)                                                     \
  do {                                                                                  \
    if (!::pup::test::have_shared(rel)) {                                               \
      WARN("skipped: " << ::pup::test::shared_dir() << "/" << (rel) << " not present"); \
      return;                                                                           \
    }                                                                                   \
  } while (0)
