#include "core/autograd.h"

#include <unordered_map>
#include <unordered_set>

#include "core/ops/elementwise.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"

namespace pup {

namespace {
thread_local bool g_grad_enabled = true;
}

Node::~Node() {
  // Steal the inputs of every node that dies with this one, and drop them from a flat list.
  std::vector<Tensor> pending = std::move(inputs);
  backward = nullptr;
  while (!pending.empty()) {
    Tensor t = std::move(pending.back());
    pending.pop_back();
    if (!t.defined() || t.impl_ptr().use_count() != 1) continue;
    std::shared_ptr<Node>& fn = t.impl()->grad_fn;
    if (fn && fn.use_count() == 1) {
      for (Tensor& in : fn->inputs) pending.push_back(std::move(in));
      fn->inputs.clear();
      fn->backward = nullptr;
    }
  }
}

bool grad_enabled() { return g_grad_enabled; }
NoGrad::NoGrad() : prev_(g_grad_enabled) { g_grad_enabled = false; }
NoGrad::~NoGrad() { g_grad_enabled = prev_; }

bool needs_grad(std::initializer_list<Tensor> inputs) {
  if (!g_grad_enabled) return false;
  for (const Tensor& t : inputs)
    if (t.defined() && t.requires_grad()) return true;
  return false;
}
bool needs_grad(const std::vector<Tensor>& inputs) {
  if (!g_grad_enabled) return false;
  for (const Tensor& t : inputs)
    if (t.defined() && t.requires_grad()) return true;
  return false;
}

void attach(Tensor& out, const char* name, std::vector<Tensor> inputs, BackwardFn fn) {
  auto node = std::make_shared<Node>();
  node->name = name;
  node->inputs = std::move(inputs);
  node->backward = std::move(fn);
  out.impl()->requires_grad = true;
  out.impl()->grad_fn = std::move(node);
}

Tensor sum_to(const Tensor& g, const Shape& shape) {
  if (g.shape() == shape) return g;
  int64_t lead = g.dim() - int64_t(shape.size());
  PUP_CHECK(lead >= 0, "sum_to", "cannot reduce ", shape_str(g.shape()), " to ", shape_str(shape));
  std::vector<int64_t> axes;
  for (int64_t d = 0; d < g.dim(); ++d) {
    if (d < lead) axes.push_back(d);
    else if (shape[d - lead] == 1 && g.shape()[d] != 1) axes.push_back(d);
    else
      PUP_CHECK(shape[d - lead] == g.shape()[d], "sum_to", "cannot reduce ", shape_str(g.shape()),
                " to ", shape_str(shape));
  }
  Tensor r = sum(g, axes, true);
  return reshape(r, shape);
}

void run_backward(const Tensor& root, const Tensor& cotangent, bool retain_graph) {
  const char* where = "backward";
  PUP_CHECK(root.defined(), where, "undefined tensor");
  PUP_CHECK(root.requires_grad(), where,
            "the tensor does not require grad (no input of its graph requires grad)");
  Tensor seed = cotangent;
  if (!seed.defined()) {
    PUP_CHECK(root.numel() == 1, where, "a non-scalar output ", root.str(),
              " needs an explicit cotangent");
    seed = ones(root.shape(), root.dtype());
  }
  PUP_CHECK(seed.shape() == root.shape(), where, "cotangent shape: got ", shape_str(seed.shape()),
            ", expected ", shape_str(root.shape()));
  PUP_CHECK(seed.dtype() == root.dtype(), where, "cotangent dtype: got ", dtype_name(seed.dtype()),
            ", expected ", dtype_name(root.dtype()));

  // Topological order by iterative DFS (graphs can be deep: a 400-token decode or 500 steps).
  std::vector<TensorImpl*> order;
  std::unordered_set<TensorImpl*> seen;
  std::unordered_map<TensorImpl*, std::shared_ptr<TensorImpl>> keep;  // hold inputs alive
  std::vector<std::pair<TensorImpl*, size_t>> stack{{root.impl(), 0}};
  seen.insert(root.impl());
  while (!stack.empty()) {
    auto& [t, i] = stack.back();
    Node* n = t->grad_fn.get();
    if (n && n->released)
      fail(where, str("the graph through '", n->name,
                      "' was already released by an earlier backward; pass retain_graph=true"));
    if (n && i < n->inputs.size()) {
      const Tensor& in = n->inputs[i++];
      if (in.defined() && in.requires_grad() && seen.insert(in.impl()).second) {
        keep[in.impl()] = in.impl_ptr();
        stack.push_back({in.impl(), 0});
      }
      continue;
    }
    order.push_back(t);
    stack.pop_back();
  }

  NoGrad no_grad;  // gradients are values, not graphs
  std::unordered_map<TensorImpl*, Tensor> grads;
  grads[root.impl()] = seed;
  for (auto it = order.rbegin(); it != order.rend(); ++it) {
    TensorImpl* t = *it;
    auto gi = grads.find(t);
    if (gi == grads.end()) continue;
    Tensor g = gi->second;
    grads.erase(gi);
    Node* n = t->grad_fn.get();
    if (!n) {
      if (t->grad) {
        Tensor acc = add(Tensor(t->grad), g);
        t->grad = acc.impl_ptr();
      } else {
        t->grad = g.contiguous().clone().impl_ptr();  // own copy: later in-place updates stay local
      }
      continue;
    }
    std::vector<Tensor> gin = n->backward(g);
    PUP_CHECK(gin.size() == n->inputs.size(), where, "node '", n->name, "' returned ", gin.size(),
              " gradients, expected ", n->inputs.size());
    for (size_t k = 0; k < gin.size(); ++k) {
      const Tensor& in = n->inputs[k];
      if (!in.defined() || !in.requires_grad() || !gin[k].defined()) continue;
      Tensor gk = sum_to(gin[k], in.shape());
      PUP_CHECK(gk.dtype() == in.dtype(), where, "node '", n->name, "' gradient ", k, " dtype ",
                dtype_name(gk.dtype()), ", expected ", dtype_name(in.dtype()));
      auto [pos, fresh] = grads.try_emplace(in.impl(), gk);
      if (!fresh) pos->second = add(pos->second, gk);
    }
    if (!retain_graph) {
      n->released = true;
      n->inputs.clear();
      n->backward = nullptr;
    }
  }
}

}  // namespace pup
