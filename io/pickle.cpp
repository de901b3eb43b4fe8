#include "io/pickle.h"

#include <charconv>
#include <cstdlib>
#include <cstring>
#include <string_view>
#include <unordered_map>

#include "core/error.h"

namespace pup::io {

namespace {

constexpr size_t kMaxLine = 4096;  // GLOBAL/INT/PUT text arguments; real ones are short

struct KnownName {
  const char* module;
  const char* name;
  KnownGlobal known;
  TorchStorageType storage;
};

const KnownName kKnown[] = {
    {"collections", "OrderedDict", KnownGlobal::OrderedDict, TorchStorageType::None},
    {"torch._utils", "_rebuild_tensor_v2", KnownGlobal::RebuildTensorV2, TorchStorageType::None},
    {"torch._utils", "_rebuild_tensor", KnownGlobal::RebuildTensor, TorchStorageType::None},
    {"torch._utils", "_rebuild_parameter", KnownGlobal::RebuildParameter, TorchStorageType::None},
    {"torch._utils", "_rebuild_parameter_with_state", KnownGlobal::RebuildParameterState, TorchStorageType::None},
    {"torch._tensor", "_rebuild_from_type_v2", KnownGlobal::RebuildFromTypeV2, TorchStorageType::None},
    {"torch", "Size", KnownGlobal::TorchSize, TorchStorageType::None},
    {"_codecs", "encode", KnownGlobal::CodecsEncode, TorchStorageType::None},
    {"torch", "FloatStorage", KnownGlobal::Storage, TorchStorageType::Float},
    {"torch", "DoubleStorage", KnownGlobal::Storage, TorchStorageType::Double},
    {"torch", "HalfStorage", KnownGlobal::Storage, TorchStorageType::Half},
    {"torch", "BFloat16Storage", KnownGlobal::Storage, TorchStorageType::BFloat16},
    {"torch", "LongStorage", KnownGlobal::Storage, TorchStorageType::Long},
    {"torch", "IntStorage", KnownGlobal::Storage, TorchStorageType::Int},
    {"torch", "ShortStorage", KnownGlobal::Storage, TorchStorageType::Short},
    {"torch", "CharStorage", KnownGlobal::Storage, TorchStorageType::Char},
    {"torch", "ByteStorage", KnownGlobal::Storage, TorchStorageType::Byte},
    {"torch", "BoolStorage", KnownGlobal::Storage, TorchStorageType::Bool},
};

const char* kind_name(PickleKind k) {
  switch (k) {
    case PickleKind::None: return "None";
    case PickleKind::Bool: return "bool";
    case PickleKind::Int: return "int";
    case PickleKind::BigInt: return "big int";
    case PickleKind::Float: return "float";
    case PickleKind::Str: return "str";
    case PickleKind::Bytes: return "bytes";
    case PickleKind::List: return "list";
    case PickleKind::Tuple: return "tuple";
    case PickleKind::Dict: return "dict";
    case PickleKind::Set: return "set";
    case PickleKind::Global: return "global";
    case PickleKind::Call: return "call";
    case PickleKind::PersId: return "persistent id";
  }
  return "?";
}

// Python's latin-1 codec as used by protocol-2 pickles of bytes: every code point must be < 256.
bool utf8_to_latin1(const std::string& s, std::string& out) {
  out.clear();
  for (size_t i = 0; i < s.size();) {
    uint8_t c = uint8_t(s[i]);
    if (c < 0x80) {
      out.push_back(char(c));
      i += 1;
    } else if ((c & 0xE0) == 0xC0 && i + 1 < s.size() && (uint8_t(s[i + 1]) & 0xC0) == 0x80) {
      uint32_t cp = (c & 0x1Fu) << 6 | (uint8_t(s[i + 1]) & 0x3Fu);
      if (cp > 0xFF || cp < 0x80) return false;
      out.push_back(char(cp));
      i += 2;
    } else {
      return false;
    }
  }
  return true;
}

class Vm {
 public:
  Vm(const uint8_t* d, size_t n, const std::string& label, const PickleLimits& lim)
      : d_(d), n_(n), L_(label), lim_(lim) {}

  Pickle run() {
    for (;;) {
      op_pos_ = pos_;
      PUP_CHECK(pos_ < n_, L_, "pickle: input ended at byte ", n_, " before the STOP opcode");
      uint8_t op = d_[pos_++];
      if (op == '.') {
        P_.root = pop("STOP");
        P_.end = pos_;
        return std::move(P_);
      }
      step(op);
    }
  }

 private:
  // ---- input -------------------------------------------------------------------------------
  [[noreturn]] void bad(const std::string& what) const {
    fail(L_, str("pickle: ", what, " (opcode at byte ", op_pos_, ")"));
  }
  const uint8_t* take(uint64_t k) {
    if (k > n_ - pos_) bad(str("argument of ", k, " bytes runs past the end of the input (", n_ - pos_, " left)"));
    const uint8_t* p = d_ + pos_;
    pos_ += size_t(k);
    return p;
  }
  uint64_t le(int bytes) {
    const uint8_t* p = take(bytes);
    uint64_t v = 0;
    for (int k = bytes - 1; k >= 0; --k) v = v << 8 | p[k];
    return v;
  }
  std::string_view line() {
    size_t limit = std::min(n_ - pos_, kMaxLine);
    const void* nl = std::memchr(d_ + pos_, '\n', limit);
    if (!nl) bad(str("text argument without a newline within ", limit, " bytes"));
    size_t len = size_t(static_cast<const uint8_t*>(nl) - (d_ + pos_));
    std::string_view s(reinterpret_cast<const char*>(d_ + pos_), len);
    pos_ += len + 1;
    if (!s.empty() && s.back() == '\r') s.remove_suffix(1);
    return s;
  }
  int64_t text_int(std::string_view s) {
    if (!s.empty() && s.front() == '+') s.remove_prefix(1);
    int64_t v = 0;
    auto r = std::from_chars(s.data(), s.data() + s.size(), v);
    if (r.ec != std::errc() || r.ptr != s.data() + s.size())
      bad(str("text integer '", std::string(s.substr(0, 40)), "' is not an int64"));
    return v;
  }

  // ---- values and stack ----------------------------------------------------------------------
  uint32_t make(PickleValue v) {
    if (P_.values.size() >= lim_.max_values) bad(str("more than ", lim_.max_values, " values"));
    P_.values.push_back(std::move(v));
    return uint32_t(P_.values.size() - 1);
  }
  uint32_t make_kind(PickleKind k) {
    PickleValue v;
    v.kind = k;
    return make(std::move(v));
  }
  uint32_t make_text(PickleKind k, const uint8_t* p, size_t len) {
    PickleValue v;
    v.kind = k;
    v.text.assign(reinterpret_cast<const char*>(p), len);
    return make(std::move(v));
  }
  uint32_t make_int(int64_t i, PickleKind k = PickleKind::Int) {
    PickleValue v;
    v.kind = k;
    v.i = i;
    return make(std::move(v));
  }
  void adopt(uint32_t parent, uint32_t child) {
    uint32_t d = P_.values[child].depth + 1;
    if (d > lim_.max_depth) bad(str("values nest deeper than ", lim_.max_depth, " levels"));
    if (P_.values[parent].depth < d) P_.values[parent].depth = d;
  }
  size_t frame() const { return marks_.empty() ? 0 : marks_.back(); }
  void push(uint32_t id) {
    if (stack_.size() + marks_.size() >= lim_.max_stack) bad(str("stack deeper than ", lim_.max_stack, " entries"));
    stack_.push_back(id);
  }
  uint32_t pop(const char* op) {
    if (stack_.size() <= frame()) bad(str(op, " on an empty stack"));
    uint32_t v = stack_.back();
    stack_.pop_back();
    return v;
  }
  uint32_t top(const char* op) {
    if (stack_.size() <= frame()) bad(str(op, " on an empty stack"));
    return stack_.back();
  }
  std::vector<uint32_t> pop_mark(const char* op) {
    if (marks_.empty()) bad(str(op, " without a MARK"));
    size_t m = marks_.back();
    marks_.pop_back();
    std::vector<uint32_t> items(stack_.begin() + std::ptrdiff_t(m), stack_.end());
    stack_.resize(m);
    return items;
  }
  uint32_t container(PickleKind k, std::vector<uint32_t> items) {
    uint32_t id = make_kind(k);
    for (uint32_t c : items) adopt(id, c);
    P_.values[id].items = std::move(items);
    return id;
  }

  void memo_put(uint64_t key) {
    uint32_t v = top("PUT");
    auto it = memo_.find(key);
    if (it == memo_.end()) {
      if (memo_.size() >= lim_.max_memo) bad(str("memo larger than ", lim_.max_memo, " entries"));
      memo_.emplace(key, v);
    } else {
      it->second = v;
    }
  }
  void memo_get(uint64_t key) {
    auto it = memo_.find(key);
    if (it == memo_.end()) bad(str("memo key ", key, " used before it was defined"));
    push(it->second);
  }

  uint32_t make_global(std::string module, std::string name) {
    PickleValue v;
    v.kind = PickleKind::Global;
    for (const KnownName& k : kKnown)
      if (module == k.module && name == k.name) {
        v.known = k.known;
        v.storage = k.storage;
      }
    v.text = std::move(module);
    v.text2 = std::move(name);
    return make(std::move(v));
  }

  // Mutations an unpickler applies to the object on top of the stack.
  // Calls accept everything: an unknown object's __setitem__/append is recorded, not performed.
  void append_to(uint32_t target, const std::vector<uint32_t>& items, const char* op, PickleKind allowed) {
    PickleKind k = P_.values[target].kind;
    if (k != PickleKind::Call && k != allowed) bad(str(op, " on a ", kind_name(k)));
    for (uint32_t c : items) adopt(target, c);
    auto& dst = P_.values[target].items;
    dst.insert(dst.end(), items.begin(), items.end());
  }
  void set_items(uint32_t target, const std::vector<uint32_t>& kv, const char* op) {
    if (kv.size() % 2) bad(str(op, " with an odd number of items: ", kv.size()));
    append_to(target, kv, op, PickleKind::Dict);
  }

  uint32_t call(uint32_t fn, uint32_t args, uint32_t kwargs, bool newobj) {
    if (P_.values[args].kind != PickleKind::Tuple)
      bad(str("call arguments are a ", kind_name(P_.values[args].kind), ", expected a tuple"));
    PickleKind fkind = P_.values[fn].kind;
    KnownGlobal known = P_.values[fn].known;
    if (fkind == PickleKind::Global && kwargs == kNoValue) {
      std::vector<uint32_t> argv = P_.values[args].items;
      if (known == KnownGlobal::OrderedDict) {
        if (argv.empty()) return make_kind(PickleKind::Dict);
        // Python 2 spelled it OrderedDict([[key, value], ...]).
        if (argv.size() == 1 && !newobj && P_.values[argv[0]].kind == PickleKind::List) {
          std::vector<uint32_t> kv;
          bool pairs = true;
          for (uint32_t e : P_.values[argv[0]].items) {
            const PickleValue& pe = P_.values[e];
            pairs = pairs && (pe.kind == PickleKind::List || pe.kind == PickleKind::Tuple) && pe.items.size() == 2;
            if (!pairs) break;
            kv.push_back(pe.items[0]);
            kv.push_back(pe.items[1]);
          }
          if (pairs) return container(PickleKind::Dict, std::move(kv));
        }
      } else if (known == KnownGlobal::TorchSize && !newobj) {
        if (argv.size() == 1) {
          PickleKind ak = P_.values[argv[0]].kind;
          if (ak == PickleKind::Tuple || ak == PickleKind::List)
            return container(PickleKind::Tuple, P_.values[argv[0]].items);
        }
      } else if (known == KnownGlobal::CodecsEncode && !newobj && argv.size() == 2 &&
                 P_.values[argv[0]].kind == PickleKind::Str && P_.values[argv[1]].kind == PickleKind::Str) {
        const std::string& enc = P_.values[argv[1]].text;
        std::string bytes;
        if ((enc == "latin1" || enc == "latin-1") && utf8_to_latin1(P_.values[argv[0]].text, bytes)) {
          PickleValue v;
          v.kind = PickleKind::Bytes;
          v.text = std::move(bytes);
          return make(std::move(v));
        }
      }
    }
    uint32_t id = make_kind(PickleKind::Call);
    adopt(id, fn);
    adopt(id, args);
    if (kwargs != kNoValue) adopt(id, kwargs);
    PickleValue& v = P_.values[id];
    v.a = fn;
    v.b = args;
    v.c = kwargs;
    v.newobj = newobj;
    return id;
  }

  uint32_t persid(uint32_t pid) {
    uint32_t id = make_kind(PickleKind::PersId);
    adopt(id, pid);
    P_.values[id].a = pid;
    return id;
  }

  uint32_t long_from_bytes(const uint8_t* p, size_t k) {
    if (k <= 8) {
      uint64_t u = 0;
      for (size_t j = k; j-- > 0;) u = u << 8 | p[j];
      if (k > 0 && k < 8 && (p[k - 1] & 0x80)) u |= ~uint64_t(0) << (8 * k);  // sign-extend
      return make_int(int64_t(u));
    }
    return make_text(PickleKind::BigInt, p, k);
  }

  // ---- the opcodes -----------------------------------------------------------------------------
  void step(uint8_t op) {
    switch (op) {
      case 0x80: {  // PROTO
        uint64_t v = le(1);
        if (v > 5) bad(str("protocol ", v, " is newer than 5"));
        P_.protocol = int(v);
        break;
      }
      case 0x95: {  // FRAME: a length prefix only; the opcodes continue inline
        uint64_t k = le(8);
        if (k > n_ - pos_) bad(str("frame of ", k, " bytes runs past the end of the input"));
        break;
      }
      case '(':  // MARK
        if (stack_.size() + marks_.size() >= lim_.max_stack) bad(str("stack deeper than ", lim_.max_stack, " entries"));
        marks_.push_back(stack_.size());
        break;
      case '0':  // POP: an empty frame pops its mark, as CPython does
        if (stack_.size() > frame()) {
          stack_.pop_back();
        } else if (!marks_.empty()) {
          marks_.pop_back();
        } else {
          bad("POP on an empty stack");
        }
        break;
      case '1': pop_mark("POP_MARK"); break;
      case '2': push(top("DUP")); break;

      case 'N': push(make_kind(PickleKind::None)); break;
      case 0x88: push(make_int(1, PickleKind::Bool)); break;
      case 0x89: push(make_int(0, PickleKind::Bool)); break;
      case 'J': push(make_int(int32_t(uint32_t(le(4))))); break;
      case 'K': push(make_int(int64_t(le(1)))); break;
      case 'M': push(make_int(int64_t(le(2)))); break;
      case 0x8a: {  // LONG1
        size_t k = size_t(le(1));
        push(long_from_bytes(take(k), k));
        break;
      }
      case 0x8b: {  // LONG4
        int64_t k = int32_t(uint32_t(le(4)));
        if (k < 0) bad(str("negative LONG4 length ", k));
        push(long_from_bytes(take(uint64_t(k)), size_t(k)));
        break;
      }
      case 'I': {  // INT (text); protocol 0 spells booleans 00 and 01
        std::string_view s = line();
        if (s == "00" || s == "01") {
          push(make_int(s == "01", PickleKind::Bool));
        } else {
          push(make_int(text_int(s)));
        }
        break;
      }
      case 'L': {  // LONG (text)
        std::string_view s = line();
        if (!s.empty() && s.back() == 'L') s.remove_suffix(1);
        push(make_int(text_int(s)));
        break;
      }
      case 'F': {  // FLOAT (text)
        std::string s(line());
        char* endp = nullptr;
        double v = std::strtod(s.c_str(), &endp);
        if (s.empty() || endp != s.c_str() + s.size()) bad(str("text float '", s.substr(0, 40), "' is malformed"));
        PickleValue f;
        f.kind = PickleKind::Float;
        f.f = v;
        push(make(std::move(f)));
        break;
      }
      case 'G': {  // BINFLOAT, big-endian
        const uint8_t* p = take(8);
        uint64_t u = 0;
        for (int k = 0; k < 8; ++k) u = u << 8 | p[k];
        PickleValue f;
        f.kind = PickleKind::Float;
        std::memcpy(&f.f, &u, 8);
        push(make(std::move(f)));
        break;
      }

      case 'X': {  // BINUNICODE
        uint64_t k = le(4);
        push(make_text(PickleKind::Str, take(k), size_t(k)));
        break;
      }
      case 0x8d: {  // BINUNICODE8
        uint64_t k = le(8);
        push(make_text(PickleKind::Str, take(k), size_t(k)));
        break;
      }
      case 0x8c: {  // SHORT_BINUNICODE
        uint64_t k = le(1);
        push(make_text(PickleKind::Str, take(k), size_t(k)));
        break;
      }
      case 'T': {  // BINSTRING (Python 2 str)
        int64_t k = int32_t(uint32_t(le(4)));
        if (k < 0) bad(str("negative BINSTRING length ", k));
        push(make_text(PickleKind::Str, take(uint64_t(k)), size_t(k)));
        break;
      }
      case 'U': {  // SHORT_BINSTRING
        uint64_t k = le(1);
        push(make_text(PickleKind::Str, take(k), size_t(k)));
        break;
      }
      case 'B': {  // BINBYTES
        uint64_t k = le(4);
        push(make_text(PickleKind::Bytes, take(k), size_t(k)));
        break;
      }
      case 'C': {  // SHORT_BINBYTES
        uint64_t k = le(1);
        push(make_text(PickleKind::Bytes, take(k), size_t(k)));
        break;
      }
      case 0x8e:    // BINBYTES8
      case 0x96: {  // BYTEARRAY8
        uint64_t k = le(8);
        push(make_text(PickleKind::Bytes, take(k), size_t(k)));
        break;
      }

      case ']': push(make_kind(PickleKind::List)); break;
      case '}': push(make_kind(PickleKind::Dict)); break;
      case ')': push(make_kind(PickleKind::Tuple)); break;
      case 0x8f: push(make_kind(PickleKind::Set)); break;
      case 'l': push(container(PickleKind::List, pop_mark("LIST"))); break;
      case 't': push(container(PickleKind::Tuple, pop_mark("TUPLE"))); break;
      case 0x91: push(container(PickleKind::Set, pop_mark("FROZENSET"))); break;
      case 'd': {
        auto kv = pop_mark("DICT");
        if (kv.size() % 2) bad(str("DICT with an odd number of items: ", kv.size()));
        push(container(PickleKind::Dict, std::move(kv)));
        break;
      }
      case 0x85:
      case 0x86:
      case 0x87: {  // TUPLE1..3
        size_t k = size_t(op - 0x84);
        std::vector<uint32_t> items(k);
        for (size_t j = k; j-- > 0;) items[j] = pop("TUPLE1-3");
        push(container(PickleKind::Tuple, std::move(items)));
        break;
      }

      case 'a': {  // APPEND
        uint32_t v = pop("APPEND");
        append_to(top("APPEND"), {v}, "APPEND", PickleKind::List);
        break;
      }
      case 'e': {  // APPENDS
        auto items = pop_mark("APPENDS");
        append_to(top("APPENDS"), items, "APPENDS", PickleKind::List);
        break;
      }
      case 0x90: {  // ADDITEMS
        auto items = pop_mark("ADDITEMS");
        append_to(top("ADDITEMS"), items, "ADDITEMS", PickleKind::Set);
        break;
      }
      case 's': {  // SETITEM
        uint32_t v = pop("SETITEM");
        uint32_t k = pop("SETITEM");
        set_items(top("SETITEM"), {k, v}, "SETITEM");
        break;
      }
      case 'u': {  // SETITEMS
        auto kv = pop_mark("SETITEMS");
        set_items(top("SETITEMS"), kv, "SETITEMS");
        break;
      }

      case 'q': memo_put(le(1)); break;                 // BINPUT
      case 'r': memo_put(le(4)); break;                 // LONG_BINPUT
      case 0x94: memo_put(memo_.size()); break;         // MEMOIZE
      case 'p': memo_put(uint64_t(text_int(line()))); break;  // PUT
      case 'h': memo_get(le(1)); break;                 // BINGET
      case 'j': memo_get(le(4)); break;                 // LONG_BINGET
      case 'g': memo_get(uint64_t(text_int(line()))); break;  // GET

      case 'c': {  // GLOBAL
        std::string module(line());
        std::string name(line());
        push(make_global(std::move(module), std::move(name)));
        break;
      }
      case 0x93: {  // STACK_GLOBAL
        uint32_t name = pop("STACK_GLOBAL"), module = pop("STACK_GLOBAL");
        if (P_.values[name].kind != PickleKind::Str || P_.values[module].kind != PickleKind::Str)
          bad("STACK_GLOBAL needs two strings");
        push(make_global(P_.values[module].text, P_.values[name].text));
        break;
      }
      case 'R': {  // REDUCE
        uint32_t args = pop("REDUCE"), fn = pop("REDUCE");
        push(call(fn, args, kNoValue, false));
        break;
      }
      case 0x81: {  // NEWOBJ
        uint32_t args = pop("NEWOBJ"), cls = pop("NEWOBJ");
        push(call(cls, args, kNoValue, true));
        break;
      }
      case 0x92: {  // NEWOBJ_EX
        uint32_t kwargs = pop("NEWOBJ_EX"), args = pop("NEWOBJ_EX"), cls = pop("NEWOBJ_EX");
        if (P_.values[kwargs].kind != PickleKind::Dict) bad("NEWOBJ_EX keyword arguments are not a dict");
        push(call(cls, args, kwargs, true));
        break;
      }
      case 'i': {  // INST
        std::string module(line());
        std::string name(line());
        auto items = pop_mark("INST");
        uint32_t cls = make_global(std::move(module), std::move(name));
        push(call(cls, container(PickleKind::Tuple, std::move(items)), kNoValue, false));
        break;
      }
      case 'o': {  // OBJ
        auto items = pop_mark("OBJ");
        if (items.empty()) bad("OBJ without a class");
        uint32_t cls = items.front();
        items.erase(items.begin());
        push(call(cls, container(PickleKind::Tuple, std::move(items)), kNoValue, false));
        break;
      }
      case 'b': {  // BUILD
        uint32_t st = pop("BUILD");
        uint32_t obj = top("BUILD");
        PickleKind k = P_.values[obj].kind;
        if (k != PickleKind::Call && k != PickleKind::Dict && k != PickleKind::List && k != PickleKind::Set)
          bad(str("BUILD on a ", kind_name(k)));
        adopt(obj, st);
        P_.values[obj].state = st;
        break;
      }
      case 'Q': push(persid(pop("BINPERSID"))); break;
      case 'P': {  // PERSID (text)
        std::string_view s = line();
        push(persid(make_text(PickleKind::Str, reinterpret_cast<const uint8_t*>(s.data()), s.size())));
        break;
      }

      case 0x82:
      case 0x83:
      case 0x84: bad("extension-registry opcodes (EXT1/2/4) are not supported");
      case 0x97:
      case 0x98: bad("out-of-band buffers (protocol 5 NEXT_BUFFER/READONLY_BUFFER) are not supported");
      case 'S': bad("text STRING opcode (protocol 0) is not supported");
      case 'V': bad("text UNICODE opcode (protocol 0) is not supported");
      default: {
        std::string shown = (op >= 0x20 && op < 0x7f) ? str(" ('", char(op), "')") : std::string();
        bad(str("unknown opcode 0x", "0123456789abcdef"[op >> 4], "0123456789abcdef"[op & 15], shown));
      }
    }
  }

  const uint8_t* d_;
  size_t n_, pos_ = 0, op_pos_ = 0;
  const std::string& L_;
  PickleLimits lim_;
  Pickle P_;
  std::vector<uint32_t> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, uint32_t> memo_;
};

void describe_into(const Pickle& p, uint32_t id, int depth, size_t max_items, std::string& out) {
  if (id >= p.values.size()) {
    out += "<?>";
    return;
  }
  const PickleValue& v = p.values[id];
  auto quoted = [&](const std::string& s) {
    out += '\'';
    out += s.size() > 60 ? s.substr(0, 60) + "..." : s;
    out += '\'';
  };
  auto seq = [&](const std::vector<uint32_t>& items, const char* open, const char* close, size_t step) {
    out += open;
    if (depth <= 0 && !items.empty()) {
      out += "...";
    } else {
      for (size_t k = 0; k < items.size(); k += step) {
        if (k) out += ", ";
        if (k / step >= max_items) {
          out += str("... (", items.size() / step, " in all)");
          break;
        }
        describe_into(p, items[k], depth - 1, max_items, out);
        if (step == 2 && k + 1 < items.size()) {
          out += ": ";
          describe_into(p, items[k + 1], depth - 1, max_items, out);
        }
      }
    }
    out += close;
  };
  switch (v.kind) {
    case PickleKind::None: out += "None"; break;
    case PickleKind::Bool: out += v.i ? "True" : "False"; break;
    case PickleKind::Int: out += std::to_string(v.i); break;
    case PickleKind::BigInt: out += str("<", v.text.size(), "-byte int>"); break;
    case PickleKind::Float: out += str(v.f); break;
    case PickleKind::Str: quoted(v.text); break;
    case PickleKind::Bytes: out += str("b<", v.text.size(), " bytes>"); break;
    case PickleKind::List: seq(v.items, "[", "]", 1); break;
    case PickleKind::Tuple: seq(v.items, "(", ")", 1); break;
    case PickleKind::Set: seq(v.items, "{", "}", 1); break;
    case PickleKind::Dict: seq(v.items, "{", "}", 2); break;
    case PickleKind::Global: out += v.text + "." + v.text2; break;
    case PickleKind::Call:
      if (depth <= 0) {
        out += "call(...)";
        break;
      }
      describe_into(p, v.a, 0, max_items, out);
      if (v.b < p.values.size()) seq(p.values[v.b].items, "(", ")", 1);
      break;
    case PickleKind::PersId:
      out += "persistent_id(";
      if (depth > 0) describe_into(p, v.a, depth - 1, max_items, out);
      out += ")";
      break;
  }
}

}  // namespace

std::string Pickle::describe(uint32_t id, int max_depth, size_t max_items) const {
  std::string out;
  describe_into(*this, id, max_depth, max_items, out);
  return out;
}

uint32_t Pickle::dict_get(uint32_t dict, const std::string& key) const {
  const PickleValue& d = values.at(dict);
  uint32_t found = kNoValue;
  for (size_t k = 0; k + 1 < d.items.size(); k += 2) {
    const PickleValue& kv = values[d.items[k]];
    if (kv.kind == PickleKind::Str && kv.text == key) found = d.items[k + 1];
  }
  return found;
}

std::string Pickle::global_name(uint32_t id) const {
  const PickleValue& v = values.at(id);
  return v.kind == PickleKind::Global ? v.text + "." + v.text2 : std::string();
}

Pickle load_pickle(const uint8_t* data, size_t size, const std::string& label, const PickleLimits& limits) {
  return Vm(data, size, label, limits).run();
}

}  // namespace pup::io
