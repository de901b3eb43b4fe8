// `puppeteer weights-doc <weights_format.md> [--check]`: regenerates the tensor tables of the
// weights document from the models' registries, or with --check reports whether it is stale.
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include "cli/commands.h"
#include "core/error.h"
#include "io/atomic_file.h"
#include "io/weights_doc.h"

namespace pup::cli {

int run_weights_doc(int argc, char** argv) {
  const char* path = nullptr;
  bool check = false;
  for (int i = 0; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--help")) {
      std::printf("usage: puppeteer weights-doc <weights_format.md> [--check]\n"
                  "Rewrites the generated tensor tables in place; --check only compares (exit 2 if stale).\n");
      return 0;
    }
    if (!std::strcmp(argv[i], "--check")) check = true;
    else path = argv[i];
  }
  if (!path) {
    std::fprintf(stderr, "usage: puppeteer weights-doc <weights_format.md> [--check]\n");
    return 1;
  }
  std::ifstream in(path, std::ios::binary);
  PUP_CHECK(in.good(), path, "cannot open the file");
  std::stringstream ss;
  ss << in.rdbuf();
  std::string text = ss.str(), rendered = io::render_weights_doc(text);
  if (check) {
    if (rendered == text) return 0;
    std::fprintf(stderr, "%s is stale: run `puppeteer weights-doc %s`\n", path, path);
    return 2;
  }
  if (rendered != text) io::write_file_atomic(path, rendered);
  return 0;
}

}  // namespace pup::cli
