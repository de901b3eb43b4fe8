#include "nn/module.h"

#include <map>
#include <set>
#include <sstream>

#include "core/error.h"

namespace pup::nn {

namespace {

bool shape_fits(const Shape& got, const Shape& want) {
  if (got.size() != want.size()) return false;
  for (size_t i = 0; i < got.size(); ++i)
    if (want[i] != -1 && want[i] != got[i]) return false;
  return true;
}

bool has_wildcard(const Shape& s) {
  for (int64_t d : s)
    if (d == -1) return true;
  return false;
}

bool starts_with(const std::string& s, const std::string& p) { return s.compare(0, p.size(), p) == 0; }

}  // namespace

std::string ParamScope::full(const std::string& name) const {
  return prefix_.empty() ? name : prefix_ + "." + name;
}
ParamScope ParamScope::scope(const std::string& sub) const { return ParamScope(*reg_, full(sub)); }
void ParamScope::precision_hook(std::function<bool(Precision)> hook) const { reg_->add_precision_hook(std::move(hook)); }
void ParamScope::precision_hook(std::function<bool(Precision, const PrecisionOptions&)> hook) const {
  reg_->add_precision_hook(std::move(hook));
}
Tensor& ParamScope::param(const std::string& name, Tensor* slot, const Shape& shape, DType t) const {
  return reg_->add(full(name), slot, shape, t, SlotKind::Parameter);
}
Tensor& ParamScope::buffer(const std::string& name, Tensor* slot, const Shape& shape, DType t) const {
  return reg_->add(full(name), slot, shape, t, SlotKind::Buffer);
}
Tensor& ParamScope::optional_param(const std::string& name, Tensor* slot, const Shape& shape, DType t) const {
  return reg_->add(full(name), slot, shape, t, SlotKind::Parameter, true);
}
Tensor& ParamScope::optional_buffer(const std::string& name, Tensor* slot, const Shape& shape, DType t) const {
  return reg_->add(full(name), slot, shape, t, SlotKind::Buffer, true);
}

Tensor& ParamRegistry::add(const std::string& name, Tensor* slot, const Shape& shape, DType t,
                           SlotKind kind, bool optional) {
  const char* where = "ParamRegistry::add";
  PUP_CHECK(!name.empty(), where, owner_, ": empty name");
  PUP_CHECK(slot != nullptr, where, owner_, ": '", name, "' has a null slot");
  for (int64_t d : shape)
    PUP_CHECK(d >= -1, where, owner_, ": '", name, "' shape: got ", shape_str(shape),
              ", expected sizes >= 0 or -1 (any)");
  for (const Slot& s : slots_) {
    PUP_CHECK(s.info.name != name, where, owner_, ": '", name, "' registered twice");
    if (s.tensor == slot)
      PUP_CHECK(s.info.shape == shape && s.info.dtype == t && s.info.kind == kind, where, owner_,
                ": '", name, "' ties to '", s.info.name, "' but declares ", dtype_name(t), shape_str(shape),
                ", expected ", dtype_name(s.info.dtype), shape_str(s.info.shape), " of the same kind");
  }
  if (slot->defined()) {
    PUP_CHECK(shape_fits(slot->shape(), shape) && slot->dtype() == t, where, owner_, ": '", name,
              "' initial value: got ", slot->str(), ", expected ", dtype_name(t), shape_str(shape));
  } else if (!has_wildcard(shape)) {
    *slot = zeros(shape, t);
  }
  slots_.push_back({SlotInfo{name, shape, t, kind, optional}, slot});
  return *slot;
}

void ParamRegistry::bind(const TensorMap& ckpt, const BindOptions& opts) {
  std::vector<std::string> missing, unexpected, wrong;
  std::set<std::string> used;
  // Per distinct slot, the checkpoint entry that fills it (first registered name wins for ties).
  std::map<Tensor*, std::pair<const Slot*, Tensor>> chosen;
  for (const Slot& s : slots_) {
    auto it = ckpt.find(s.info.name);
    if (it == ckpt.end()) {
      if (!s.info.optional)
        missing.push_back(s.info.name + "  expected " + dtype_name(s.info.dtype) + shape_str(s.info.shape));
      continue;
    }
    used.insert(s.info.name);
    const Tensor& v = it->second;
    if (!v.defined()) {
      wrong.push_back("undefined  " + s.info.name);
      continue;
    }
    bool shape_ok = shape_fits(v.shape(), s.info.shape);
    bool dtype_ok = v.dtype() == s.info.dtype ||
                    (opts.convert_float && is_floating(v.dtype()) && is_floating(s.info.dtype));
    if (!shape_ok || !dtype_ok) {
      wrong.push_back(std::string(shape_ok ? "dtype" : "shape") + "  " + s.info.name + ": got " + v.str() +
                      ", expected " + dtype_name(s.info.dtype) + shape_str(s.info.shape));
      continue;
    }
    auto c = chosen.find(s.tensor);
    if (c == chosen.end()) {
      chosen.emplace(s.tensor, std::make_pair(&s, v));
    } else if (c->second.second.shape() != v.shape()) {
      wrong.push_back("tied  " + s.info.name + ": got " + v.str() + ", expected " + c->second.second.str() +
                      " as its tie '" + c->second.first->info.name + "'");
    }
  }
  for (const auto& [name, v] : ckpt) {
    if (used.count(name) || opts.allow_unexpected) continue;
    bool ignored = false;
    for (const auto& n : opts.ignore) ignored = ignored || n == name;
    for (const auto& p : opts.ignore_prefixes) ignored = ignored || starts_with(name, p);
    if (!ignored) unexpected.push_back(name + "  got " + (v.defined() ? v.str() : "undefined"));
  }
  if (!missing.empty() || !unexpected.empty() || !wrong.empty()) {
    std::ostringstream os;
    os << owner_ << ": checkpoint does not match the model (" << missing.size() << " missing, "
       << unexpected.size() << " unexpected, " << wrong.size() << " wrong shape/dtype)";
    for (const auto& m : missing) os << "\n  missing     " << m;
    for (const auto& u : unexpected) os << "\n  unexpected  " << u;
    for (const auto& w : wrong) os << "\n  wrong " << w;
    fail("ParamRegistry::bind", os.str());
  }
  for (auto& [slot, pick] : chosen) {
    const Slot& s = *pick.first;
    // detach: a fresh TensorImpl, so setting requires_grad never touches the caller's map entry.
    Tensor v = pick.second.dtype() == s.info.dtype ? pick.second.detach() : pick.second.to(s.info.dtype).detach();
    if (s.info.kind == SlotKind::Parameter && opts.requires_grad) v.requires_grad_(true);
    *slot = v;
  }
}

std::vector<SlotInfo> ParamRegistry::list() const {
  std::vector<SlotInfo> r;
  for (const Slot& s : slots_) r.push_back(s.info);
  return r;
}

std::vector<std::pair<std::string, Tensor>> ParamRegistry::named_parameters() const {
  std::vector<std::pair<std::string, Tensor>> r;
  std::set<Tensor*> seen;
  for (const Slot& s : slots_)
    if (s.info.kind == SlotKind::Parameter && s.tensor->defined() && seen.insert(s.tensor).second)
      r.emplace_back(s.info.name, *s.tensor);
  return r;
}

std::vector<Tensor> ParamRegistry::parameters() const {
  std::vector<Tensor> r;
  for (auto& [n, t] : named_parameters()) r.push_back(t);
  return r;
}

std::vector<std::pair<std::string, Tensor>> ParamRegistry::state_dict() const {
  std::vector<std::pair<std::string, Tensor>> r;
  for (const Slot& s : slots_)
    if (s.tensor->defined()) r.emplace_back(s.info.name, *s.tensor);
  return r;
}

std::string ParamRegistry::describe() const {
  std::ostringstream os;
  for (const Slot& s : slots_) {
    os << s.info.name << "  " << dtype_name(s.info.dtype) << shape_str(s.info.shape) << "  "
       << (s.info.kind == SlotKind::Parameter ? "param" : "buffer") << (s.info.optional ? " optional" : "")
       << "\n";
  }
  return os.str();
}

}  // namespace pup::nn
