#pragma once
// Named tensors in a stable order: what checkpoint readers produce and models bind by name.
#include <map>
#include <string>

#include "core/tensor.h"

namespace pup {

using TensorMap = std::map<std::string, Tensor>;

}  // namespace pup
