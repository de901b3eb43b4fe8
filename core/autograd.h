#pragma once
// Reverse-mode autograd on a tape built as ops run. Each differentiable result holds a Node with
// its inputs and a backward closure that captures only what the backward needs. Ops return
// gradients shaped like their output's broadcast operands; the engine sums them down to each
// input's shape, so broadcasting's backward lives in one place.
#include <functional>
#include <vector>

#include "core/tensor.h"

namespace pup {

using BackwardFn = std::function<std::vector<Tensor>(const Tensor& grad_out)>;

struct Node {
  const char* name = "";
  std::vector<Tensor> inputs;  // one gradient slot per input; undefined results mean "none"
  BackwardFn backward;
  bool released = false;
  Node() = default;
  Node(const Node&) = delete;
  Node& operator=(const Node&) = delete;
  ~Node();  // iterative, so dropping a 100k-deep graph does not recurse 100k frames
};

bool grad_enabled();

// RAII scopes. NoGrad: inference, no nodes, nothing retained.
class NoGrad {
 public:
  NoGrad();
  ~NoGrad();
  NoGrad(const NoGrad&) = delete;
  NoGrad& operator=(const NoGrad&) = delete;

 private:
  bool prev_;
};

// True when grad mode is on and some input requires grad: the cheap test ops run before they
// build a closure.
bool needs_grad(std::initializer_list<Tensor> inputs);
bool needs_grad(const std::vector<Tensor>& inputs);

// Makes `out` a differentiable result of `inputs`. Call only when needs_grad(inputs).
void attach(Tensor& out, const char* name, std::vector<Tensor> inputs, BackwardFn fn);

// The sweep behind Tensor::backward. Leaves accumulate into .grad(); without retain_graph the
// visited nodes are released, and a second sweep through them is an error.
void run_backward(const Tensor& root, const Tensor& cotangent, bool retain_graph);

// Reduce a broadcast gradient back to `shape` (sums leading axes and axes of size 1).
Tensor sum_to(const Tensor& g, const Shape& shape);

}  // namespace pup
