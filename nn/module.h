#pragma once
// Binding model tensors to checkpoint entries by their official dotted names.
//
// A model registers each parameter/buffer slot (a Tensor member it owns) under the name the
// reference state_dict uses, with the shape it expects. bind() then checks a whole checkpoint at
// once and reports every missing, unexpected and wrong-shaped name in one error, so a key-mapping
// mistake shows up completely on the first run instead of one name per attempt.
//
// Slots are raw pointers into the model: a model must not be moved or copied after registering
// (ParamRegistry itself is neither copyable nor movable, so a model holding one by value inherits
// that), and layers kept in a std::vector must be allocated before they register.
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "core/tensor_map.h"
#include "nn/precision.h"

namespace pup::nn {

enum class SlotKind { Parameter, Buffer };

struct SlotInfo {
  std::string name;
  Shape shape;  // -1 entries accept any size (dimensions fixed only by the checkpoint)
  DType dtype;
  SlotKind kind;
  bool optional;  // absent from the checkpoint is fine (the slot keeps its initial value)
};

struct BindOptions {
  // Checkpoint entries the model does not use: exact names and name prefixes.
  std::vector<std::string> ignore;
  std::vector<std::string> ignore_prefixes;
  bool allow_unexpected = false;  // ignore every unused entry
  // Floating entries (bf16/f16/f64) are converted to a slot's floating dtype; without it a dtype
  // mismatch is reported like a wrong shape.
  bool convert_float = true;
  // Parameters come out requiring grad (training); buffers never do.
  bool requires_grad = false;
};

class ParamRegistry;

// Registration under a dotted prefix, so a sub-layer registers "q_proj.weight" and ends up as
// "transformer.model.decoder.layers.0.self_attn.q_proj.weight".
class ParamScope {
 public:
  ParamScope(ParamRegistry& reg, std::string prefix) : reg_(&reg), prefix_(std::move(prefix)) {}
  ParamScope scope(const std::string& sub) const;
  Tensor& param(const std::string& name, Tensor* slot, const Shape& shape, DType t = DType::F32) const;
  Tensor& buffer(const std::string& name, Tensor* slot, const Shape& shape, DType t = DType::F32) const;
  Tensor& optional_param(const std::string& name, Tensor* slot, const Shape& shape,
                         DType t = DType::F32) const;
  Tensor& optional_buffer(const std::string& name, Tensor* slot, const Shape& shape,
                          DType t = DType::F32) const;
  const std::string& prefix() const { return prefix_; }
  // See ParamRegistry::add_precision_hook.
  void precision_hook(std::function<bool(Precision)> hook) const;
  void precision_hook(std::function<bool(Precision, const PrecisionOptions&)> hook) const;

 private:
  std::string full(const std::string& name) const;
  ParamRegistry* reg_;
  std::string prefix_;
};

class ParamRegistry {
 public:
  // `owner` names the model in error messages ("SkeletonGPT").
  explicit ParamRegistry(std::string owner = "model") : owner_(std::move(owner)) {}
  ParamRegistry(const ParamRegistry&) = delete;
  ParamRegistry& operator=(const ParamRegistry&) = delete;

  // Registers `slot` under `name`. An undefined slot with a fully known shape is initialised to
  // zeros; a defined one must already have the expected shape and dtype. The same slot may be
  // registered under two names (tied weights: both names bind it, and must agree in shape).
  // Returns *slot.
  Tensor& add(const std::string& name, Tensor* slot, const Shape& shape, DType t, SlotKind kind,
              bool optional = false);
  Tensor& param(const std::string& name, Tensor* slot, const Shape& shape, DType t = DType::F32) {
    return add(name, slot, shape, t, SlotKind::Parameter);
  }
  Tensor& buffer(const std::string& name, Tensor* slot, const Shape& shape, DType t = DType::F32) {
    return add(name, slot, shape, t, SlotKind::Buffer);
  }
  ParamScope scope(const std::string& prefix) { return ParamScope(*this, prefix); }

  // Validates everything first and assigns nothing on error. Bound tensors share the checkpoint's
  // storage where no conversion was needed (zero-copy from a mapped file).
  void bind(const TensorMap& checkpoint, const BindOptions& opts = {});

  // Registration order.
  std::vector<SlotInfo> list() const;
  // Each distinct parameter slot once (tied names collapse), registration order: what an
  // optimizer updates in place. Re-binding replaces the slots, so fetch these after bind().
  std::vector<Tensor> parameters() const;
  std::vector<std::pair<std::string, Tensor>> named_parameters() const;
  // Every registered name with its current tensor (parameters and buffers): a checkpoint writer's input.
  std::vector<std::pair<std::string, Tensor>> state_dict() const;
  // "name  f32[64, 64]  param" lines, for documentation and debugging.
  std::string describe() const;

  // Layers that can keep an inference-only low-precision copy of their weights (nn::Linear)
  // register a hook when they declare; set_precision(registry, p) runs them. The hook returns
  // whether the layer converted. Kept on the registry so no list of layers outlives its model.
  void add_precision_hook(std::function<bool(Precision)> hook) { precision_hooks_.push_back(std::move(hook)); }
  const std::vector<std::function<bool(Precision)>>& precision_hooks() const { return precision_hooks_; }
  // Hooks that also take the options (nn::Linear's, for release_f32); run after the plain ones.
  void add_precision_hook(std::function<bool(Precision, const PrecisionOptions&)> hook) {
    precision_option_hooks_.push_back(std::move(hook));
  }
  const std::vector<std::function<bool(Precision, const PrecisionOptions&)>>& precision_option_hooks() const {
    return precision_option_hooks_;
  }

  size_t size() const { return slots_.size(); }
  const std::string& owner() const { return owner_; }

 private:
  struct Slot {
    SlotInfo info;
    Tensor* tensor;
  };
  std::string owner_;
  std::vector<Slot> slots_;
  std::vector<std::function<bool(Precision)>> precision_hooks_;
  std::vector<std::function<bool(Precision, const PrecisionOptions&)>> precision_option_hooks_;
};

}  // namespace pup::nn
