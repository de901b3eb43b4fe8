// The `puppeteer` command. Until the rigging pipeline lands, `puppeteer demo` exercises the engine:
// it fits a small MLP by gradient descent and prints the loss curve.
#include <cstdio>
#include <cstring>
#include <string>

#include "core/error.h"

int main(int argc, char** argv) {
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0) {
    std::printf("usage: puppeteer <command> [options]\n\ncommands:\n  demo    train a tiny MLP with the engine\n");
    return argc < 2 ? 1 : 0;
  }
  std::fprintf(stderr, "[puppeteer] unknown command: got '%s'\n", argv[1]);
  return 1;
}
