// The inert pickle VM: Python-made pickles decode to the right tree, torch's globals are
// recognised, unknown ones stay placeholders, and hostile streams fail with bounded work.
#include <catch2/catch.hpp>

#include <cstring>
#include <random>
#include <string>

#include "core/error.h"
#include "io/pickle.h"
#include "pickle_build.h"
#include "zip_build.h"

using namespace pup;
using namespace pup::io;
using pup::test::from_hex;
using pup::test::PickleBuilder;
using namespace std::string_literals;

namespace {

Pickle load(const std::string& s, const PickleLimits& lim = {}) {
  return load_pickle(reinterpret_cast<const uint8_t*>(s.data()), s.size(), "t.pkl", lim);
}

// pickle.dumps(obj, protocol=p) of
//   obj = {'ints': [0, 255, 65535, -1, 2**31-1, -2**31, 2**40, -2**63, 2**64], 'f': 1.5, 's': 'héllo',
//          'b': b'\x00\xffz', 'none': None, 't': True, 'tup': (1, 2, 3),
//          'od': OrderedDict([('x', 1), ('y', [])]), 'empty': ()}
//   shared = [7]; obj['sh1'] = shared; obj['sh2'] = shared
const char* kProto2 =
    "80027d7100285804000000696e747371015d7102284b004bff4dffff4affffffff4affffff7f4a000000808a060000000000"
    "018a0800000000000000808a09000000000000000001655801000000667103473ff800000000000058010000007371045806"
    "00000068c3a96c6c6f71055801000000627106635f636f646563730a656e636f64650a7107580400000000c3bf7a71085806"
    "0000006c6174696e31710986710a52710b58040000006e6f6e65710c4e580100000074710d885803000000747570710e4b01"
    "4b024b0387710f58020000006f64711063636f6c6c656374696f6e730a4f726465726564446963740a711129527112285801"
    "0000007871134b0158010000007971145d7115755805000000656d707479711629580300000073683171175d71184b076158"
    "0300000073683271196818752e";
const char* kProto4 =
    "800495d2000000000000007d94288c04696e7473945d94284b004bff4dffff4affffffff4affffff7f4a000000808a060000"
    "000000018a0800000000000000808a09000000000000000001658c016694473ff80000000000008c0173948c0668c3a96c6c"
    "6f948c016294430300ff7a948c046e6f6e65944e8c017494888c03747570944b014b024b0387948c026f64948c0b636f6c6c"
    "656374696f6e73948c0b4f72646572656444696374949394295294288c0178944b018c0179945d94758c05656d7074799429"
    "8c03736831945d944b07618c03736832946816752e";

void check_python_object(const Pickle& p) {
  REQUIRE(p[p.root].kind == PickleKind::Dict);
  uint32_t ints = p.dict_get(p.root, "ints");
  REQUIRE(ints != kNoValue);
  const auto& iv = p[ints].items;
  REQUIRE(iv.size() == 9);
  const int64_t expect[8] = {0, 255, 65535, -1, 2147483647, -2147483648LL, int64_t(1) << 40, INT64_MIN};
  for (int k = 0; k < 8; ++k) {
    CHECK(p[iv[k]].kind == PickleKind::Int);
    CHECK(p[iv[k]].i == expect[k]);
  }
  CHECK(p[iv[8]].kind == PickleKind::BigInt);  // 2**64 needs 9 bytes
  CHECK(p[iv[8]].text == std::string("\0\0\0\0\0\0\0\0\x01", 9));
  CHECK(p[p.dict_get(p.root, "f")].f == 1.5);
  CHECK(p[p.dict_get(p.root, "s")].text == "h\xc3\xa9llo");
  const PickleValue& b = p[p.dict_get(p.root, "b")];
  CHECK(b.kind == PickleKind::Bytes);  // protocol 2 spells it _codecs.encode('\x00\xffz', 'latin1')
  CHECK(b.text == std::string("\x00\xffz", 3));
  CHECK(p[p.dict_get(p.root, "none")].kind == PickleKind::None);
  CHECK(p[p.dict_get(p.root, "t")].kind == PickleKind::Bool);
  CHECK(p[p.dict_get(p.root, "t")].i == 1);
  CHECK(p.describe(p.dict_get(p.root, "tup")) == "(1, 2, 3)");
  uint32_t od = p.dict_get(p.root, "od");
  REQUIRE(p[od].kind == PickleKind::Dict);  // OrderedDict() folded into a dict, then SETITEMS
  CHECK(p.describe(od) == "{'x': 1, 'y': []}");
  CHECK(p[p.dict_get(p.root, "empty")].kind == PickleKind::Tuple);
  CHECK(p[p.dict_get(p.root, "empty")].items.empty());
  CHECK(p.dict_get(p.root, "sh1") == p.dict_get(p.root, "sh2"));  // the memo keeps sharing
  CHECK(p.dict_get(p.root, "missing") == kNoValue);
}

}  // namespace

TEST_CASE("io.pickle: Python protocol 2, 4 and 5 pickles decode to the same tree") {
  Pickle p2 = load(from_hex(kProto2));
  CHECK(p2.protocol == 2);
  CHECK(p2.end == from_hex(kProto2).size());
  check_python_object(p2);
  Pickle p4 = load(from_hex(kProto4));  // FRAME, MEMOIZE, SHORT_BINUNICODE, STACK_GLOBAL, SHORT_BINBYTES
  CHECK(p4.protocol == 4);
  check_python_object(p4);
  std::string five = from_hex(kProto4);
  five[1] = 5;  // Python's protocol 5 output for this object differs only in the PROTO byte
  check_python_object(load(five));
}

TEST_CASE("io.pickle: end offset lets pickles be chained") {
  PickleBuilder a;
  a.proto(2).integer(1001).stop();
  std::string two = a.b + PickleBuilder().proto(2).str("next").stop().b + "trailing";
  Pickle p = load(two);
  CHECK(p[p.root].i == 1001);
  Pickle q = load(two.substr(p.end));
  CHECK(q[q.root].text == "next");
}

TEST_CASE("io.pickle: torch globals are recognised, others stay inert placeholders") {
  PickleBuilder b;
  b.proto(2).mark();
  b.global("torch", "HalfStorage").global("torch", "BFloat16Storage").global("torch._utils", "_rebuild_tensor_v2");
  b.global("torch", "Size").mark().integer(2).integer(3).op('t').op('\x85').op('R');  // torch.Size((2, 3))
  b.global("os", "system").str("echo pwned").op('\x85').op('R');
  b.global("builtins", "eval").op(')').byte(0x81);  // NEWOBJ of an unknown class
  b.op('t').stop();
  Pickle p = load(b.b);
  const auto& it = p[p.root].items;
  REQUIRE(it.size() == 6);
  CHECK(p[it[0]].known == KnownGlobal::Storage);
  CHECK(p[it[0]].storage == TorchStorageType::Half);
  CHECK(p[it[1]].storage == TorchStorageType::BFloat16);
  CHECK(p[it[2]].known == KnownGlobal::RebuildTensorV2);
  CHECK(p.describe(it[3]) == "(2, 3)");
  const PickleValue& sys = p[it[4]];
  CHECK(sys.kind == PickleKind::Call);
  CHECK(p.global_name(sys.a) == "os.system");
  CHECK(p[sys.a].known == KnownGlobal::Unknown);
  CHECK(p.describe(it[4]) == "os.system('echo pwned')");
  CHECK(p[it[5]].kind == PickleKind::Call);
  CHECK(p[it[5]].newobj);
  // State and items given to a placeholder are recorded, never applied.
  PickleBuilder c;
  c.proto(2).global("evil", "Obj").op(')').op('R').mark().str("k").integer(1).op('u').op('}').op('b').stop();
  Pickle q = load(c.b);
  CHECK(q[q.root].kind == PickleKind::Call);
  CHECK(q[q.root].items.size() == 2);
  CHECK(q[q[q.root].state].kind == PickleKind::Dict);
}

TEST_CASE("io.pickle: text opcodes of protocol 0 and 1") {
  Pickle p = load("((lp0\nI3\naNtp1\n0g1\n.");
  CHECK(p.describe(p.root, 3) == "([3], None)");
  Pickle q = load("(I42\nI00\nI01\nL-7L\nF0.25\nt.");
  CHECK(q.describe(q.root, 2, 10) == "(42, False, True, -7, 0.25)");
}

TEST_CASE("io.pickle: malformed streams give errors naming the problem and the byte") {
  auto err = [](const std::string& s) {
    try {
      load(s);
    } catch (const pup::Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK_THAT(err(""), Catch::Contains("[t.pkl] pickle: input ended at byte 0 before the STOP opcode"));
  CHECK_THAT(err("\x80\x02K\x01"), Catch::Contains("before the STOP"));
  CHECK_THAT(err("\x80\x06."), Catch::Contains("protocol 6 is newer than 5"));
  CHECK_THAT(err("."), Catch::Contains("STOP on an empty stack"));
  CHECK_THAT(err("\x80\x02\xff."), Catch::Contains("unknown opcode 0xff (opcode at byte 2)"));
  CHECK_THAT(err("X\xf0\xff\xff\xff" "abc."), Catch::Contains("argument of 4294967280 bytes runs past the end"));
  CHECK_THAT(err(std::string("\x8d\xff\xff\xff\xff\xff\xff\xff\x7f", 9)), Catch::Contains("runs past the end"));
  CHECK_THAT(err("h\x05."), Catch::Contains("memo key 5 used before it was defined"));
  CHECK_THAT(err("K\x01K\x02" "a."), Catch::Contains("APPEND on a int"));
  CHECK_THAT(err(")K\x01" "a."), Catch::Contains("APPEND on a tuple"));
  CHECK_THAT(err("}(K\x01u."), Catch::Contains("odd number of items"));
  CHECK_THAT(err("K\x01u."), Catch::Contains("SETITEMS without a MARK"));
  CHECK_THAT(err("cos\nsystem\nK\x01R."), Catch::Contains("call arguments are a int, expected a tuple"));
  CHECK_THAT(err("K\x01K\x02\x93."), Catch::Contains("STACK_GLOBAL needs two strings"));
  CHECK_THAT(err("cos"), Catch::Contains("without a newline"));
  CHECK_THAT(err("\x82\x01."), Catch::Contains("extension-registry"));
  CHECK_THAT(err("\x97."), Catch::Contains("out-of-band buffers"));
  CHECK_THAT(err("K\x01K\x02" "b."), Catch::Contains("BUILD on a int"));
  CHECK_THAT(err("Ixyz\n."), Catch::Contains("text integer 'xyz' is not an int64"));
  CHECK_THAT(err("\x95\xff\x00\x00\x00\x00\x00\x00\x00N."s), Catch::Contains("frame of 255 bytes"));
}

TEST_CASE("io.pickle: a million levels of nesting is refused without recursion") {
  // Stack style: a million open lists (or marks) waiting to be appended into one another.
  std::string lists(1000000, ']');
  lists += std::string(999999, 'a') + ".";
  CHECK_THROWS_WITH(load(lists), Catch::Contains("stack deeper than 100000 entries"));
  CHECK_THROWS_WITH(load(std::string(1000000, '(') + "."), Catch::Contains("stack deeper than"));
  // Memo style: the stack stays two deep while each new list wraps the previous one.
  std::string memo = "]q\x00"s;
  for (int i = 0; i < 1000000; ++i) memo += "]h\x00" "aq\x00" "0"s;
  memo += "h\x00."s;
  CHECK_THROWS_WITH(load(memo), Catch::Contains("values nest deeper than 1000 levels"));
  // Within the limit the same construction loads, and the result is freed without recursion.
  std::string shallower = "]q\x00"s;
  for (int i = 0; i < 200000; ++i) shallower += "]h\x00" "aq\x00" "0"s;
  shallower += "h\x00."s;
  PickleLimits deep;
  deep.max_depth = 300000;
  Pickle p = load(shallower, deep);
  CHECK(p[p.root].depth == 200000);
}

TEST_CASE("io.pickle: memo, value and stack limits") {
  PickleLimits lim;
  lim.max_memo = 10;
  std::string s = "N";
  for (int i = 0; i < 11; ++i) s += "r" + std::string(1, char(i)) + std::string(3, '\0');
  CHECK_THROWS_WITH(load(s + ".", lim), Catch::Contains("memo larger than 10 entries"));
  load(s.substr(0, 1 + 5 * 10) + ".", lim);
  // A huge memo index costs one entry, not a table of that size.
  Pickle p = load("Nr\xff\xff\xff\xffj\xff\xff\xff\xff.");
  CHECK(p[p.root].kind == PickleKind::None);
  lim = {};
  lim.max_values = 100;
  CHECK_THROWS_WITH(load(std::string(101, 'N') + ".", lim), Catch::Contains("more than 100 values"));
}

TEST_CASE("io.pickle: random opcode streams never crash") {
  // Streams drawn from the opcode alphabet with small arguments reach deep into the VM; every one
  // must end in a value or a pup::Error (run under ASan/UBSan this is the fuzz target's smoke test).
  const std::string alphabet = "()]}.0a12eKMJNXsuqhrjtRbQcl\x85\x86\x87\x88\x89\x8a\x8c\x93\x94\x95\x80";
  std::mt19937 rng(5);
  int ok = 0, errors = 0;
  for (int it = 0; it < 20000; ++it) {
    std::string s;
    int n = 1 + int(rng() % 60);
    for (int k = 0; k < n; ++k) {
      s.push_back(alphabet[rng() % alphabet.size()]);
      if (rng() % 3 == 0) s.push_back(char(rng() % 4));
    }
    try {
      load(s);
      ++ok;
    } catch (const pup::Error&) {
      ++errors;
    }
  }
  CHECK(ok > 0);
  CHECK(errors > 0);
}
