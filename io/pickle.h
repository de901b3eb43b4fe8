#pragma once
// A pickle reader that never runs anything. It executes the opcode stream of protocols 0..5 (the
// binary opcodes torch.save emits, plus the common text ones) into an inert tree of values; a
// global is only a name, a call is only a record of callable + arguments. A few globals whose
// meaning is pure data (OrderedDict, torch.Size, _codecs.encode) are folded into plain values so
// later opcodes (SETITEMS on an OrderedDict) work; everything else stays a placeholder for the
// caller to interpret or reject.
//
// Hostile input is bounded: the VM is a loop (no recursion), the stack, mark stack, memo, node
// count and nesting depth have limits, and every length is checked against the bytes that remain
// before anything is allocated. Values live in one arena addressed by index, so shared, cyclic or
// deeply nested structures are freed without recursion.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace pup::io {

enum class PickleKind : uint8_t {
  None,
  Bool,
  Int,     // fits int64
  BigInt,  // wider integer: `text` holds its little-endian two's-complement bytes
  Float,
  Str,     // UTF-8 bytes as stored
  Bytes,
  List,
  Tuple,
  Dict,    // `items` holds key, value, key, value... in insertion order; repeated keys: last wins
  Set,
  Global,  // `text` module, `text2` name
  Call,    // REDUCE/NEWOBJ/INST/OBJ of `a` (callable) with `b` (argument tuple)
  PersId,  // persistent id: `a` the id value, resolved by the caller
};

// Globals whose meaning readers of torch checkpoints need; anything else is Unknown.
enum class KnownGlobal : uint8_t {
  Unknown,
  OrderedDict,
  RebuildTensorV2,         // torch._utils._rebuild_tensor_v2
  RebuildTensor,           // torch._utils._rebuild_tensor
  RebuildParameter,        // torch._utils._rebuild_parameter
  RebuildParameterState,   // torch._utils._rebuild_parameter_with_state
  RebuildFromTypeV2,       // torch._tensor._rebuild_from_type_v2
  Storage,                 // torch.<T>Storage: `storage` names the element type
  TorchSize,
  CodecsEncode,
};

// Element type of a torch.<T>Storage global.
enum class TorchStorageType : uint8_t { None, Float, Double, Half, BFloat16, Long, Int, Short, Char, Byte, Bool };

inline constexpr uint32_t kNoValue = 0xFFFFFFFFu;

struct PickleValue {
  PickleKind kind = PickleKind::None;
  KnownGlobal known = KnownGlobal::Unknown;
  TorchStorageType storage = TorchStorageType::None;
  bool newobj = false;  // Call made by NEWOBJ/NEWOBJ_EX (cls.__new__) rather than REDUCE
  uint32_t depth = 0;   // nesting depth as far as the opcodes built it (a lower bound after mutation)
  int64_t i = 0;        // Int, Bool
  double f = 0;         // Float
  std::string text, text2;
  std::vector<uint32_t> items;  // List/Tuple/Set elements, Dict pairs, Call APPEND/SETITEM payload
  uint32_t a = kNoValue, b = kNoValue, c = kNoValue;  // Call: callable, args, kwargs; PersId: a
  uint32_t state = kNoValue;                          // BUILD argument
};

struct PickleLimits {
  size_t max_stack = 100000;       // values on the stack plus open marks
  size_t max_memo = 1u << 22;
  size_t max_values = 1u << 22;  // each costs ~120 bytes
  uint32_t max_depth = 1000;       // containers inside containers
};

class Pickle {
 public:
  std::vector<PickleValue> values;
  uint32_t root = kNoValue;
  size_t end = 0;  // offset just past the STOP opcode: where a following pickle starts
  int protocol = 0;

  const PickleValue& operator[](uint32_t id) const { return values.at(id); }
  // Short human-readable rendering for error messages, cut off at `max_depth` and `max_items`.
  std::string describe(uint32_t id, int max_depth = 2, size_t max_items = 4) const;
  // Dict lookup by string key (the last occurrence, as Python's dict would keep); kNoValue if absent.
  uint32_t dict_get(uint32_t dict, const std::string& key) const;
  // "module.name" of a Global, or "" for other kinds.
  std::string global_name(uint32_t id) const;
};

// Runs the pickle starting at data[0]; `label` (usually the file name) prefixes errors.
Pickle load_pickle(const uint8_t* data, size_t size, const std::string& label, const PickleLimits& limits = {});

}  // namespace pup::io
