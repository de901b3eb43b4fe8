// `puppeteer demo`: trains a two-layer MLP on a seeded regression task and prints the loss curve.
// It touches tensors, autograd, matmul and the RNG end to end, so a broken build shows up here.
#include <cstdio>
#include <cstring>
#include <string>

#include "cli/commands.h"
#include "core/pup.h"

namespace pup::cli {

int run_demo(int argc, char** argv) {
  int steps = 200;
  for (int i = 0; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--help")) {
      std::printf("usage: puppeteer demo [--steps N]\n");
      return 0;
    }
    if (!std::strcmp(argv[i], "--steps") && i + 1 < argc) steps = std::stoi(argv[++i]);
  }
  Generator gen(1);
  Tensor x = uniform({256, 2}, -1, 1, gen);
  Tensor y = sin(add(mul(select(x, 1, 0), 3.0), mul(select(x, 1, 1), 2.0)));
  y = unsqueeze(y, 1);
  Tensor w1 = normal({32, 2}, 0, 0.7, gen).requires_grad_(), b1 = zeros({32}).requires_grad_();
  Tensor w2 = normal({1, 32}, 0, 0.2, gen).requires_grad_(), b2 = zeros({1}).requires_grad_();
  std::vector<Tensor> params{w1, b1, w2, b2};
  double first = 0, last = 0;
  for (int s = 0; s < steps; ++s) {
    Tensor pred = linear(tanh(linear(x, w1, b1)), w2, b2);
    Tensor loss = mean(square(sub(pred, y)));
    for (auto& p : params) p.zero_grad();
    loss.backward();
    NoGrad ng;
    for (auto& p : params) copy_into(p, sub(p, mul(p.grad(), 0.1)));
    last = loss.item();
    if (s == 0) first = last;
    if (s % 50 == 0 || s == steps - 1) std::printf("step %4d  loss %.6f\n", s, last);
  }
  std::printf("loss %.6f -> %.6f\n", first, last);
  return last < first ? 0 : 3;
}

}  // namespace pup::cli
