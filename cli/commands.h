#pragma once
// Subcommands of `puppeteer`. Each takes the arguments after its name and returns the exit code:
// 0 ok, 1 usage, 2 bad input, 3 internal error.
namespace pup::cli {

int run_demo(int argc, char** argv);
int run_rig(int argc, char** argv);
int run_weights_doc(int argc, char** argv);
int run_convert(int argc, char** argv);
int run_skeleton(int argc, char** argv);
int run_skin(int argc, char** argv);
int run_train(int argc, char** argv);
int run_animate(int argc, char** argv);
int run_inspect(int argc, char** argv);
int run_eval(int argc, char** argv);
int run_batch(int argc, char** argv);

}  // namespace pup::cli
