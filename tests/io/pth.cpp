// PyTorch checkpoints: the real torch.save fixtures (zip fp32/fp16, legacy) give exactly the
// tensors of the matching safetensors fixtures, synthetic archives cover every storage type, view
// and layout torch can write, and damaged or hostile files fail with errors naming the file.
#include <catch2/catch.hpp>

#include <cstring>
#include <filesystem>
#include <functional>
#include <fstream>
#include <random>
#include <set>
#include <string>

#include <unistd.h>

#include "core/pup.h"
#include "fixtures.h"
#include "io/pth.h"
#include "io/pth_convert.h"
#include "io/safetensors.h"
#include "pickle_build.h"
#include "zip_build.h"

using namespace pup;
using namespace pup::io;
using pup::test::PickleBuilder;
using pup::test::ZipItem;

namespace {

std::string pth_dir() { return pup::test::shared_dir() + "/fixtures/torch_pth/"; }

std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  REQUIRE(f.good());
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

PthCheckpoint parse(const std::string& img, const std::string& key = "model") {
  PthOptions o;
  o.key = key;
  return parse_pth(img.data(), img.size(), nullptr, "mem.pth", o);
}

std::string error_of(const std::string& img, const std::string& key = "model") {
  try {
    parse(img, key);
  } catch (const pup::Error& e) {
    return e.what();
  }
  return "no error";
}

template <class T>
std::string bytes_of(const std::vector<T>& v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}

// Raw element bits in row-major order, whatever the strides.
std::vector<uint16_t> halves(const Tensor& t) {
  REQUIRE((t.dtype() == DType::F16 || t.dtype() == DType::BF16));
  Tensor c = t.contiguous();
  const uint16_t* p = c.data<uint16_t>();
  return std::vector<uint16_t>(p, p + c.numel());
}

// A checkpoint {'epoch': 3, 'model': OrderedDict(<entries>)} as torch.save writes it.
std::string pickle_of(const std::function<void(PickleBuilder&)>& entries) {
  PickleBuilder b;
  b.proto(2).op('}').mark().str("epoch").integer(3).str("model").empty_ordered_dict().mark();
  entries(b);
  b.op('u').op('u').stop();
  return b.b;
}

std::string zip_pth(const std::string& pkl, std::vector<ZipItem> storages, const std::string& prefix = "archive/") {
  std::vector<ZipItem> items{{prefix + "data.pkl", pkl, false, false, 0}, {prefix + "byteorder", "little", false, false, 0}};
  for (ZipItem& s : storages) {
    s.name = prefix + "data/" + s.name;
    items.push_back(s);
  }
  items.push_back({prefix + "version", "3\n", false, false, 0});
  return pup::test::build_zip(items, true);
}

void check_equal_exact(const TensorMap& got, const TensorMap& want, bool fp16) {
  REQUIRE(got.size() == want.size());
  for (const auto& [name, w] : want) {
    INFO(name);
    auto it = got.find(name);
    REQUIRE(it != got.end());
    const Tensor& g = it->second;
    CHECK(g.shape() == w.shape());
    REQUIRE(w.dtype() == DType::F32);
    std::vector<float> wv = w.to_vector<float>();
    if (!fp16) {
      REQUIRE(g.dtype() == DType::F32);
      CHECK(bytes_of(g.to_vector<float>()) == bytes_of(wv));  // bit-identical
    } else {
      REQUIRE(g.dtype() == DType::F16);
      std::vector<uint16_t> rounded(wv.size());
      for (size_t k = 0; k < wv.size(); ++k) rounded[k] = f32_to_f16(wv[k]);
      CHECK(halves(g) == rounded);
    }
  }
}

}  // namespace

TEST_CASE("io.pth: every fixture loads with its format and tensor count") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  struct Case {
    const char* file;
    const char* format;
    size_t n;
  } cases[] = {{"skeleton_tiny_fp32.pth", "zip", 130},      {"skeleton_tiny_fp16.pth", "zip", 130},
               {"skeleton_tiny_fp32_legacy.pth", "legacy", 130}, {"skinning_tiny_fp32.pth", "zip", 372},
               {"skinning_tiny_fp16.pth", "zip", 372}};
  for (const Case& c : cases) {
    INFO(c.file);
    PthCheckpoint ck = load_pth(pth_dir() + c.file);
    CHECK(ck.format == c.format);
    CHECK(ck.tensors.size() == c.n);
    CHECK(ck.order.size() == c.n);
    // manifest.json: every tensor of these files has contiguous strides and storage offset 0.
    for (const auto& [n, t] : ck.tensors) {
      INFO(n);
      CHECK(t.strides() == contiguous_strides(t.shape()));
      CHECK(t.offset() == 0);
    }
  }
  // Values from manifest.json (torch's own view of the files).
  TensorMap h = read_pth(pth_dir() + "skeleton_tiny_fp16.pth");
  const Tensor& pe = h.at("target_aware_pos_embed");
  CHECK(pe.dtype() == DType::F16);
  CHECK(pe.shape() == Shape{1, 101, 64});
  CHECK(pe.strides() == Shape{6464, 64, 1});
  CHECK(pe.offset() == 0);
  CHECK(pe.at({0, 0, 0}) == -1.46484375);
  CHECK(pe.at({0, 0, 1}) == 0.1861572265625);
  CHECK(pe.at({0, 0, 2}) == 0.077880859375);
  CHECK(pe.at({0, 0, 3}) == 0.215087890625);
  TensorMap s = read_pth(pth_dir() + "skinning_tiny_fp32.pth");
  const Tensor& b = s.at("blocks.1.rel_pos_proj.bias");
  CHECK(b.shape() == Shape{2});
  CHECK(b.at({0}) == Approx(0.012151510454714298).epsilon(1e-7));
  CHECK(b.at({1}) == Approx(0.03964677080512047).epsilon(1e-7));
  CHECK(s.at("scale").dim() == 0);
}

TEST_CASE("io.pth: fixtures equal the safetensors weights exactly") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  REQUIRE_SHARED_OR_SKIP("fixtures/skeleton_tiny/weights.safetensors");
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny/weights.safetensors");
  std::string fx = pup::test::shared_dir() + "/fixtures/";
  TensorMap skel = read_safetensors(fx + "skeleton_tiny/weights.safetensors").tensors;
  TensorMap skin = read_safetensors(fx + "skinning_tiny/weights.safetensors").tensors;
  check_equal_exact(read_pth(pth_dir() + "skeleton_tiny_fp32.pth"), skel, false);
  check_equal_exact(read_pth(pth_dir() + "skeleton_tiny_fp32_legacy.pth"), skel, false);
  check_equal_exact(read_pth(pth_dir() + "skeleton_tiny_fp16.pth"), skel, true);
  check_equal_exact(read_pth(pth_dir() + "skinning_tiny_fp32.pth"), skin, false);
  check_equal_exact(read_pth(pth_dir() + "skinning_tiny_fp16.pth"), skin, true);
}

TEST_CASE("io.pth: tied weights keep sharing one storage") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  for (const char* f : {"skeleton_tiny_fp32.pth", "skeleton_tiny_fp16.pth", "skeleton_tiny_fp32_legacy.pth"}) {
    INFO(f);
    TensorMap m = read_pth(pth_dir() + f);
    const Tensor& a = m.at("transformer.model.decoder.embed_tokens.weight");
    const Tensor& b = m.at("transformer.lm_head.weight");
    CHECK(a.storage() == b.storage());
    CHECK(a.raw_data() == b.raw_data());
    std::set<const Storage*> distinct;
    for (const auto& [n, t] : m) distinct.insert(t.storage().get());
    CHECK(distinct.size() == m.size() - 1);  // the manifest lists exactly one shared group
  }
  TensorMap m = read_pth(pth_dir() + "skinning_tiny_fp32.pth");
  std::set<const Storage*> distinct;
  for (const auto& [n, t] : m) distinct.insert(t.storage().get());
  CHECK(distinct.size() == m.size());
}

TEST_CASE("io.pth: zero-copy from aligned memory, one copy per storage when misaligned") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  std::string file = slurp(pth_dir() + "skeleton_tiny_fp32.pth");
  auto buf = Storage::allocate(file.size() + 1);  // 64-byte aligned
  auto* base = static_cast<uint8_t*>(buf->data);
  std::memcpy(base, file.data(), file.size());
  PthCheckpoint a = parse_pth(base, file.size(), buf, "aligned.pth");
  for (const auto& [n, t] : a.tensors) {
    auto* p = static_cast<const uint8_t*>(t.raw_data());
    CHECK((p >= base && p < base + file.size()));
  }
  std::memmove(base + 1, base, file.size());  // every storage now starts at an odd address
  PthCheckpoint b = parse_pth(base + 1, file.size(), buf, "odd.pth");
  for (const auto& [n, t] : b.tensors) {
    INFO(n);
    auto* p = static_cast<const uint8_t*>(t.raw_data());
    CHECK(!(p >= base && p < base + file.size() + 1));
    CHECK(reinterpret_cast<uintptr_t>(p) % 4 == 0);
  }
  CHECK(b.tensors.at("transformer.lm_head.weight").storage() ==
        b.tensors.at("transformer.model.decoder.embed_tokens.weight").storage());
  TensorMap ref = read_pth(pth_dir() + "skeleton_tiny_fp32.pth");
  check_equal_exact(b.tensors, ref, false);
}

TEST_CASE("io.pth: synthetic archive with every storage type, strides, offsets and wrappers") {
  std::vector<float> f(12);
  for (int k = 0; k < 12; ++k) f[size_t(k)] = float(k);
  std::vector<uint16_t> h{f32_to_bf16(1.0f), f32_to_bf16(-2.0f), f32_to_bf16(0.5f)};
  std::vector<uint16_t> half{f32_to_f16(0.25f), f32_to_f16(-8.0f)};
  std::vector<int64_t> l{5, -6};
  std::vector<int16_t> sh{-300, 7};
  std::vector<double> d{0.125, 3.5};
  std::vector<int32_t> i32{-1, 1 << 30};
  std::string pkl = pickle_of([](PickleBuilder& b) {
    b.str("w").tensor("FloatStorage", "0", 12, 1, {2, 3}, {1, 2});  // transposed view at offset 1
    b.str("p").tensor("FloatStorage", "0", 12, 0, {4}, {3}, true);   // an nn.Parameter, same storage
    b.str("sc").tensor("FloatStorage", "0", 12, 11, {}, {});         // 0-d
    b.str("bf").tensor("BFloat16Storage", "1", 3, 0, {3}, {1});
    b.str("hf").tensor("HalfStorage", "2", 2, 0, {2}, {1});
    b.str("i64").tensor("LongStorage", "3", 2, 0, {2}, {1});
    b.str("bool").tensor("BoolStorage", "4", 3, 0, {3}, {1});
    b.str("i16").tensor("ShortStorage", "5", 2, 0, {2}, {1});
    b.str("i8").tensor("CharStorage", "6", 2, 0, {2, 1}, {1, 1});
    b.str("u8").tensor("ByteStorage", "10", 2, 1, {1}, {1});
    b.str("f64").tensor("DoubleStorage", "7", 2, 0, {2}, {1});
    b.str("i32").tensor("IntStorage", "8", 2, 0, {2}, {1});
    b.str("empty").tensor("FloatStorage", "9", 0, 0, {0, 4}, {4, 1});
    b.str("bcast").tensor("FloatStorage", "0", 12, 2, {3, 2}, {0, 1});  // stride 0 (expand)
  });
  std::string img = zip_pth(pkl, {{"0", bytes_of(f), false, false, 64},
                                  {"1", bytes_of(h), false, false, 0},
                                  {"2", bytes_of(half), false, false, 0},
                                  {"3", bytes_of(l), false, false, 0},
                                  {"4", std::string("\x01\x00\x01", 3), false, false, 0},
                                  {"5", bytes_of(sh), false, false, 0},
                                  {"6", std::string("\xfb\x64", 2), false, false, 0},
                                  {"7", bytes_of(d), true, false, 0},  // deflated
                                  {"8", bytes_of(i32), false, true, 0},
                                  {"9", "", false, false, 0},
                                  {"10", std::string("\xfb\x64", 2), false, false, 0}});
  PthCheckpoint ck = parse(img);
  const TensorMap& m = ck.tensors;
  CHECK(ck.order == std::vector<std::string>{"w", "p", "sc", "bf", "hf", "i64", "bool", "i16", "i8", "u8", "f64",
                                             "i32", "empty", "bcast"});
  const Tensor& w = m.at("w");
  CHECK(w.shape() == Shape{2, 3});
  CHECK(w.strides() == Shape{1, 2});
  CHECK(w.offset() == 1);
  CHECK(w.to_vector<float>() == std::vector<float>{1, 3, 5, 2, 4, 6});
  CHECK(m.at("p").to_vector<float>() == std::vector<float>{0, 3, 6, 9});
  CHECK(m.at("p").storage() == w.storage());
  CHECK(m.at("sc").dim() == 0);
  CHECK(m.at("sc").item() == 11);
  CHECK(m.at("bf").dtype() == DType::BF16);
  CHECK(m.at("bf").to_vector<float>() == std::vector<float>{1, -2, 0.5f});
  CHECK(m.at("hf").dtype() == DType::F16);
  CHECK(m.at("hf").to_vector<float>() == std::vector<float>{0.25f, -8});
  CHECK(m.at("i64").dtype() == DType::I64);
  CHECK(m.at("i64").to_vector<int64_t>() == l);
  CHECK(m.at("bool").dtype() == DType::Bool);
  CHECK(m.at("bool").to_vector<int64_t>() == std::vector<int64_t>{1, 0, 1});
  CHECK(m.at("i16").dtype() == DType::I32);  // widened: core has no int16
  CHECK(m.at("i16").to_vector<int64_t>() == std::vector<int64_t>{-300, 7});
  CHECK(m.at("i8").dtype() == DType::I32);
  CHECK(m.at("i8").shape() == Shape{2, 1});
  CHECK(m.at("i8").to_vector<int64_t>() == std::vector<int64_t>{-5, 100});
  CHECK(m.at("u8").dtype() == DType::U8);
  CHECK(m.at("u8").to_vector<int64_t>() == std::vector<int64_t>{100});
  CHECK(m.at("f64").dtype() == DType::F64);
  CHECK(m.at("f64").to_vector<double>() == d);
  CHECK(m.at("i32").to_vector<int64_t>() == std::vector<int64_t>{-1, 1 << 30});
  CHECK(m.at("empty").shape() == Shape{0, 4});
  CHECK(m.at("empty").numel() == 0);
  CHECK(m.at("bcast").to_vector<float>() == std::vector<float>{2, 3, 2, 3, 2, 3});

  // The same archive under the prefix torch uses for files saved from a path, and a bare state dict.
  std::string flat = PickleBuilder().proto(2).empty_ordered_dict().mark().str("only").tensor("FloatStorage", "0", 12, 0, {12}, {1}).op('u').stop().b;
  std::string img2 = zip_pth(flat, {{"0", bytes_of(f), false, false, 0}}, "my_model/");
  CHECK(parse(img2, "").tensors.at("only").to_vector<float>() == f);
  CHECK_THAT(error_of(img2), Catch::Contains("no key 'model' at the top level; its keys are: 'only'"));
}

TEST_CASE("io.pth: legacy format, including storage views") {
  auto pk = [](const std::function<void(PickleBuilder&)>& body) {
    PickleBuilder b;
    b.proto(2);
    body(b);
    return b.stop().b;
  };
  std::string magic = pk([](PickleBuilder& b) { b.byte(0x8a).byte(10).le(0xa86a20f9469cfc6cull, 8).le(0x1950, 2); });
  std::string proto = pk([](PickleBuilder& b) { b.integer(1001); });
  std::string sys = pk([](PickleBuilder& b) {
    b.op('}').mark().str("protocol_version").integer(1001).str("little_endian").byte(0x88).op('u');
  });
  std::string view = PickleBuilder().mark().str("v1").integer(4).integer(3).op('t').b;
  std::string data = pickle_of([&](PickleBuilder& b) {
    b.str("a").tensor("FloatStorage", "root", 10, 0, {2, 2}, {2, 1}, false, "N");
    b.str("v").tensor("FloatStorage", "root", 10, 1, {2}, {1}, true, view);  // root[5], root[6]
    b.str("l").tensor("LongStorage", "k2", 1, 0, {}, {}, false, "N");
  });
  std::string keys = pk([](PickleBuilder& b) { b.op(']').mark().str("root").str("k2").op('e'); });
  std::vector<float> root(10);
  for (int k = 0; k < 10; ++k) root[size_t(k)] = float(k) * 0.5f;
  std::string rec;
  pup::test::put64(rec, 10);
  rec += bytes_of(root);
  pup::test::put64(rec, 1);
  rec += bytes_of(std::vector<int64_t>{-42});
  std::string head = magic + proto + sys + data + keys;
  std::string img = head + rec;
  PthCheckpoint ck = parse(img);
  CHECK(ck.format == "legacy");
  CHECK(ck.tensors.at("a").to_vector<float>() == std::vector<float>{0, 0.5f, 1, 1.5f});
  const Tensor& v = ck.tensors.at("v");
  CHECK(v.to_vector<float>() == std::vector<float>{2.5f, 3});
  CHECK(v.storage() == ck.tensors.at("a").storage());
  CHECK(ck.tensors.at("l").item() == -42);

  // Damage in the record area: short data, wrong count, extra key, big-endian writer.
  CHECK_THAT(error_of(img.substr(0, img.size() - 3)), Catch::Contains("runs past the end of the file"));
  CHECK_THAT(error_of(head + rec.substr(0, 4)), Catch::Contains("ends before the size of storage 'root'"));
  std::string bad = img;
  bad[head.size()] = 11;
  CHECK_THAT(error_of(bad), Catch::Contains("[mem.pth] pth: storage 'root' size: got 11 elements, expected 10"));
  std::string keys3 = pk([](PickleBuilder& b) { b.op(']').mark().str("root").str("k2").str("ghost").op('e'); });
  CHECK_THAT(error_of(magic + proto + sys + data + keys3 + rec), Catch::Contains("'ghost' is listed but no tensor"));
  std::string be = pk([](PickleBuilder& b) { b.op('}').str("little_endian").byte(0x89).op('s'); });
  CHECK_THAT(error_of(magic + proto + be + data + keys + rec), Catch::Contains("big-endian"));
  CHECK_THAT(error_of(proto + proto + sys), Catch::Contains("legacy magic number: got 1001"));
  std::string bigview = PickleBuilder().mark().str("v1").integer(8).integer(3).op('t').b;
  std::string data2 = pickle_of([&](PickleBuilder& b) {
    b.str("v").tensor("FloatStorage", "root", 10, 0, {2}, {1}, false, bigview);
  });
  std::string keys1 = pk([](PickleBuilder& b) { b.op(']').mark().str("root").op('e'); });
  std::string rec1 = rec.substr(0, 8 + 40);
  CHECK_THAT(error_of(magic + proto + sys + data2 + keys1 + rec1), Catch::Contains("lies outside its 10 elements"));
}

TEST_CASE("io.pth: malformed and hostile checkpoints give clear errors") {
  std::vector<float> f(12, 1.0f);
  auto with_pickle = [&](const std::string& pkl) { return zip_pth(pkl, {{"0", bytes_of(f), false, false, 0}}); };
  auto one = [&](const std::function<void(PickleBuilder&)>& e) { return with_pickle(pickle_of(e)); };

  CHECK_THAT(error_of(""), Catch::Contains("[mem.pth] pth: file too small"));
  CHECK_THAT(error_of("hello world, not a checkpoint"), Catch::Contains("not a PyTorch checkpoint"));
  std::string tar(1024, '\0');
  std::memcpy(&tar[257], "ustar", 5);
  CHECK_THAT(error_of(tar), Catch::Contains("tar-based checkpoint"));
  std::string good = one([](PickleBuilder& b) { b.str("w").tensor("FloatStorage", "0", 12, 0, {12}, {1}); });
  parse(good);
  CHECK_THAT(error_of(good.substr(0, good.size() / 2)), Catch::Contains("zip: no end-of-central-directory"));
  CHECK_THAT(error_of(with_pickle("\x80\x02\xff.")), Catch::Contains("[mem.pth: archive/data.pkl] pickle: unknown opcode 0xff"));
  CHECK_THAT(error_of(with_pickle(std::string(1000000, '(') + ".")), Catch::Contains("stack deeper than"));
  std::string deep = std::string("]q\x00", 3);
  for (int i = 0; i < 1000000; ++i) deep += std::string("]h\x00" "aq\x00" "0", 7);
  CHECK_THAT(error_of(with_pickle(deep + std::string("h\x00.", 3))), Catch::Contains("nest deeper than 1000 levels"));

  // Code in the pickle is a placeholder whose name appears in the error, and never runs.
  PickleBuilder sys;
  sys.proto(2).op('}').str("model").global("os", "system").str("touch /tmp/pwned").op('\x85').op('R').op('s').stop();
  CHECK_THAT(error_of(with_pickle(sys.b)),
             Catch::Contains("state dict 'model' is os.system('touch /tmp/pwned') (a call, not executed)"));
  PickleBuilder top;
  top.proto(2).global("os", "system").str("rm -rf /").op('\x85').op('R').stop();
  CHECK_THAT(error_of(with_pickle(top.b)), Catch::Contains("top level is os.system('rm -rf /') (a call, not executed)"));
  std::string evil = one([](PickleBuilder& b) { b.str("w").global("subprocess", "call").str("ls").op('\x85').op('R'); });
  CHECK_THAT(error_of(evil), Catch::Contains("'w' is built by subprocess.call, which is not a known tensor constructor"));
  CHECK(!std::filesystem::exists("/tmp/pwned"));

  CHECK_THAT(error_of(good, "state_dict"), Catch::Contains("no key 'state_dict' at the top level; its keys are: 'epoch', 'model'"));
  CHECK_THAT(error_of(one([](PickleBuilder& b) { b.str("x").integer(5); })), Catch::Contains("'x' is 5, expected a tensor"));
  CHECK_THAT(error_of(one([](PickleBuilder& b) { b.str("w").tensor("FloatStorage", "0", 12, 0, {4}, {4}); })),
             Catch::Contains("'w': size [4] stride [4] offset 0 reaches past its storage of 12 elements"));
  CHECK_THAT(error_of(one([](PickleBuilder& b) { b.str("w").tensor("FloatStorage", "0", 12, 0, {3}, {1 << 30}); })),
             Catch::Contains("reaches past"));
  CHECK_THAT(error_of(one([](PickleBuilder& b) {
               b.str("w").tensor("FloatStorage", "0", 12, 0, {int64_t(1) << 31, int64_t(1) << 31, 4}, {0, 0, 0});
             })),
             Catch::Contains("too many elements"));
  CHECK_THAT(error_of(one([](PickleBuilder& b) { b.str("w").tensor("FloatStorage", "0", 12, 0, {2}, {1, 1}); })),
             Catch::Contains("differ in rank"));
  CHECK_THAT(error_of(one([](PickleBuilder& b) { b.str("w").tensor("FloatStorage", "5", 12, 0, {1}, {1}); })),
             Catch::Contains("storage '5' has no entry 'archive/data/5'"));
  CHECK_THAT(error_of(one([](PickleBuilder& b) { b.str("w").tensor("FloatStorage", "0", 13, 0, {1}, {1}); })),
             Catch::Contains("declares 13 elements, its data holds 12"));
  CHECK_THAT(error_of(one([](PickleBuilder& b) { b.str("w").tensor("ComplexFloatStorage", "0", 1, 0, {1}, {1}); })),
             Catch::Contains("storage type torch.ComplexFloatStorage is not supported"));
  CHECK_THAT(error_of(one([](PickleBuilder& b) {
               b.str("w").tensor("FloatStorage", "0", 3, 0, {1}, {1});
               b.str("v").tensor("HalfStorage", "0", 3, 0, {1}, {1});
             })),
             Catch::Contains("storage '0' used as both FloatStorage and HalfStorage"));
  std::string bo = pup::test::build_zip({{"a/data.pkl", pickle_of([](PickleBuilder&) {}), false, false, 0},
                                         {"a/byteorder", "big", false, false, 0}});
  CHECK_THAT(error_of(bo), Catch::Contains("byte order: got 'big', expected 'little'"));
  std::string nopkl = pup::test::build_zip({{"a/other.pkl", "x", false, false, 0}});
  CHECK_THAT(error_of(nopkl), Catch::Contains("no '<archive>/data.pkl' entry"));
  CHECK_THROWS_WITH(read_pth("/nonexistent/x.pth"), Catch::Contains("[/nonexistent/x.pth] pth: cannot open"));
}

TEST_CASE("io.pth: 500 random byte flips of real checkpoints load or throw, never crash") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  std::mt19937_64 rng(20250);
  int loaded = 0, rejected = 0;
  for (const char* name : {"skeleton_tiny_fp32.pth", "skeleton_tiny_fp32_legacy.pth"}) {
    std::string img = slurp(pth_dir() + name);
    size_t n = img.size();
    int rounds = std::string(name).find("legacy") == std::string::npos ? 500 : 200;
    for (int it = 0; it < rounds; ++it) {
      // Mostly aim at the parts that are parsed (pickles at the front, the zip directory at the
      // back); tensor bytes are only copied, so hits there just change values.
      std::vector<std::pair<size_t, char>> saved;
      int flips = 1 + int(rng() % 4);
      for (int k = 0; k < flips; ++k) {
        size_t region = rng() % 10, pos;
        if (region < 5) {
          pos = rng() % std::min<size_t>(n, 30000);
        } else if (region < 8) {
          pos = n - 1 - rng() % std::min<size_t>(n, 12000);
        } else {
          pos = rng() % n;
        }
        saved.emplace_back(pos, img[pos]);
        img[pos] = char(img[pos] ^ char(1 + rng() % 255));
      }
      try {
        PthCheckpoint ck = parse_pth(img.data(), img.size(), nullptr, "fuzz.pth");
        for (const auto& [k, t] : ck.tensors) (void)t.to(DType::F32).numel();  // touch every tensor
        ++loaded;
      } catch (const pup::Error&) {
        ++rejected;
      }
      for (auto it2 = saved.rbegin(); it2 != saved.rend(); ++it2) img[it2->first] = it2->second;
    }
  }
  CHECK(loaded > 0);
  CHECK(rejected > 0);
}

TEST_CASE("io.pth: convert writes safetensors with provenance metadata, never over its input") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  namespace fs = std::filesystem;
  fs::path dir = fs::temp_directory_path() / ("pup_pth_convert_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::string in = pth_dir() + "skeleton_tiny_fp16.pth";
  std::string out = (dir / "skel.safetensors").string();
  PthConvertResult r = convert_pth_to_safetensors(in, out);
  CHECK(r.tensors == 130);
  CHECK(r.source_format == "zip");
  CHECK(r.source_sha256 == "1cb35bd97b8e4f05fd70347e01bbe318a17d3e17c845eb36721841141216b2e7");  // manifest.json
  SafetensorsFile st = read_safetensors(out);
  CHECK(st.metadata.at("source_sha256") == r.source_sha256);
  CHECK(st.metadata.at("source_file") == "skeleton_tiny_fp16.pth");
  CHECK(st.metadata.at("dtype") == "f32");
  CHECK(st.metadata.at("source_key") == "model");
  TensorMap src = read_pth(in);
  REQUIRE(st.tensors.size() == src.size());
  for (const auto& [n, t] : src) {
    INFO(n);
    CHECK(st.tensors.at(n).dtype() == DType::F32);
    CHECK(bytes_of(st.tensors.at(n).to_vector<float>()) == bytes_of(t.to(DType::F32).to_vector<float>()));
  }
  CHECK(st.order == load_pth(in).order);

  PthConvertOptions bf;
  bf.float_dtype = DType::BF16;
  std::string out_bf = (dir / "skel_bf16.safetensors").string();
  convert_pth_to_safetensors(pth_dir() + "skeleton_tiny_fp32_legacy.pth", out_bf, bf);
  SafetensorsFile sb = read_safetensors(out_bf);
  CHECK(sb.metadata.at("dtype") == "bf16");
  CHECK(sb.metadata.at("source_format") == "legacy");
  TensorMap f32 = read_pth(pth_dir() + "skeleton_tiny_fp32.pth");
  for (const auto& [n, t] : f32) {
    INFO(n);
    std::vector<float> v = t.to_vector<float>();
    std::vector<uint16_t> want(v.size());
    for (size_t k = 0; k < v.size(); ++k) want[k] = f32_to_bf16(v[k]);
    CHECK(halves(sb.tensors.at(n)) == want);
  }

  // Writing onto the input is refused before anything happens, whatever the spelling.
  std::string copy = (dir / "copy.pth").string();
  fs::copy_file(in, copy, fs::copy_options::overwrite_existing);
  auto before = slurp(copy);
  CHECK_THROWS_WITH(convert_pth_to_safetensors(copy, copy), Catch::Contains("is the input file"));
  CHECK_THROWS_WITH(convert_pth_to_safetensors(copy, (dir / "." / "copy.pth").string()),
                    Catch::Contains("is the input file"));
  CHECK(slurp(copy) == before);
  // A failed read leaves no output behind.
  std::string broken = (dir / "broken.pth").string();
  std::ofstream(broken, std::ios::binary) << before.substr(0, 1000);
  CHECK_THROWS_AS(convert_pth_to_safetensors(broken, (dir / "never.safetensors").string()), pup::Error);
  CHECK(!fs::exists(dir / "never.safetensors"));
  fs::remove_all(dir);
}
