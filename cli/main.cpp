// The `puppeteer` command: dispatches to one subcommand per file in cli/.
#include <cstdio>
#include <cstring>
#include <exception>

#include "cli/commands.h"
#include "core/error.h"
#include "core/kernels/omp_wait.h"
#include "io/atomic_file.h"

namespace {

struct Command {
  const char* name;
  const char* summary;
  int (*run)(int, char**);
};

const Command kCommands[] = {
    {"rig", "skeleton + skinning weights for a mesh, written as a rigged GLB", pup::cli::run_rig},
    {"skeleton", "a skeleton for a mesh from a SkeletonGPT checkpoint", pup::cli::run_skeleton},
    {"skin", "skinning weights for a mesh and skeleton from a skinning checkpoint", pup::cli::run_skin},
    {"train", "train the skeleton or skinning model on a folder of rigged assets", pup::cli::run_train},
    {"animate", "animate a rigged GLB from a video (joint rotations + root motion), animated GLB out", pup::cli::run_animate},
    {"demo", "fit a small MLP with the engine (a smoke test of the build)", pup::cli::run_demo},
    {"convert", "convert a PyTorch .pth checkpoint to safetensors", pup::cli::run_convert},
    {"inspect", "what a mesh, glTF, rig txt, safetensors or .pth file holds", pup::cli::run_inspect},
    {"eval", "score a rig against an artist's, or the geometric rigger over a folder of assets", pup::cli::run_eval},
    {"batch", "rig every mesh of a folder or list, one JSON line per asset", pup::cli::run_batch},
    {"weights-doc", "regenerate the tensor tables of weights_format.md from the models", pup::cli::run_weights_doc},
};

int usage(FILE* out) {
  std::fprintf(out, "usage: puppeteer <command> [options]\n\ncommands:\n");
  for (const Command& c : kCommands) std::fprintf(out, "  %-10s %s\n", c.name, c.summary);
  std::fprintf(out, "\n`puppeteer <command> --help` describes a command.\n");
  return out == stdout ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  pup::kernels::prefer_passive_omp_wait(argv);
  pup::io::install_interrupt_handlers();  // an interrupted run leaves no temporary or partial output
  if (argc < 2) return usage(stderr);
  if (!std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h")) return usage(stdout);
  for (const Command& c : kCommands) {
    if (std::strcmp(argv[1], c.name) != 0) continue;
    try {
      return c.run(argc - 2, argv + 2);
    } catch (const pup::Error& e) {
      std::fprintf(stderr, "puppeteer %s: %s\n", c.name, e.what());
      return 2;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "puppeteer %s: internal error: %s\n", c.name, e.what());
      return 3;
    }
  }
  std::fprintf(stderr, "[puppeteer] unknown command: got '%s'\n\n", argv[1]);
  return usage(stderr);
}
