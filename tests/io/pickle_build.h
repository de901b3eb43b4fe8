#pragma once
// Test-only pickle emitter: writes opcodes by hand so tests can build exactly the streams torch
// writes, and the broken or hostile ones it never does.
#include <cstdint>
#include <string>
#include <vector>

namespace pup::test {

struct PickleBuilder {
  std::string b;

  PickleBuilder& op(char c) {
    b.push_back(c);
    return *this;
  }
  PickleBuilder& byte(uint8_t v) {
    b.push_back(char(v));
    return *this;
  }
  PickleBuilder& le(uint64_t v, int n) {
    for (int i = 0; i < n; ++i) b.push_back(char((v >> (8 * i)) & 0xFF));
    return *this;
  }
  PickleBuilder& proto(int p) { return byte(0x80).byte(uint8_t(p)); }
  PickleBuilder& str(const std::string& s) {
    op('X').le(s.size(), 4);
    b += s;
    return *this;
  }
  PickleBuilder& integer(int64_t v) {
    if (v >= 0 && v < 256) return op('K').byte(uint8_t(v));
    if (v >= 0 && v < 65536) return op('M').le(uint64_t(v), 2);
    if (v >= INT32_MIN && v <= INT32_MAX) return op('J').le(uint64_t(uint32_t(int32_t(v))), 4);
    return byte(0x8a).byte(8).le(uint64_t(v), 8);
  }
  PickleBuilder& global(const std::string& module, const std::string& name) {
    op('c');
    b += module + "\n" + name + "\n";
    return *this;
  }
  PickleBuilder& ints_tuple(const std::vector<int64_t>& v) {
    op('(');
    for (int64_t x : v) integer(x);
    return op('t');
  }
  PickleBuilder& mark() { return op('('); }
  PickleBuilder& stop() { return op('.'); }
  PickleBuilder& empty_ordered_dict() { return global("collections", "OrderedDict").op(')').op('R'); }

  // torch._utils._rebuild_tensor_v2(('storage', torch.<type>, key, 'cpu', numel), offset, size,
  // stride, False, OrderedDict()), optionally wrapped in _rebuild_parameter as nn.Parameter is.
  PickleBuilder& tensor(const std::string& storage_type, const std::string& key, int64_t numel, int64_t offset,
                        const std::vector<int64_t>& size, const std::vector<int64_t>& stride, bool parameter = false,
                        const std::string& pid_extra = "") {
    if (parameter) global("torch._utils", "_rebuild_parameter").mark();
    global("torch._utils", "_rebuild_tensor_v2").mark();
    mark().str("storage").global("torch", storage_type).str(key).str("cpu").integer(numel);
    b += pid_extra;  // legacy ids carry a sixth field: None or (view_key, offset, size)
    op('t').op('Q');
    integer(offset).ints_tuple(size).ints_tuple(stride).byte(0x89).empty_ordered_dict().op('t').op('R');
    if (parameter) byte(0x89).empty_ordered_dict().op('t').op('R');
    return *this;
  }
};

}  // namespace pup::test
