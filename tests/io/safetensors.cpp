#include <catch2/catch.hpp>

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>

#include "core/pup.h"
#include "fixtures.h"
#include "io/safetensors.h"

using namespace pup;
using pup::io::parse_safetensors;
using pup::io::read_safetensors;
using pup::io::write_safetensors;
namespace fs = std::filesystem;

namespace {

// A fresh directory per test case, removed afterwards.
struct TempDir {
  fs::path p;
  TempDir() {
    static int k = 0;
    p = fs::temp_directory_path() / ("pup_st_" + std::to_string(::getpid()) + "_" + std::to_string(k++));
    fs::remove_all(p);
    fs::create_directories(p);
  }
  ~TempDir() { fs::remove_all(p); }
  std::string file(const std::string& n) const { return (p / n).string(); }
};

std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

// A safetensors image from a header string, with the u64 length prefix and `data` appended.
std::string image(const std::string& header, const std::string& data = "") {
  std::string r(8, '\0');
  uint64_t n = header.size();
  std::memcpy(r.data(), &n, 8);
  return r + header + data;
}

std::string parse_error(const std::string& img) {
  // Copied into 8-byte aligned memory so alignment never depends on std::string's buffer.
  std::vector<uint64_t> buf((img.size() + 7) / 8 + 1);
  std::memcpy(buf.data(), img.data(), img.size());
  try {
    parse_safetensors(buf.data(), img.size(), nullptr, "bad.safetensors");
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

std::string f32_bytes(std::vector<float> v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * 4);
}

}  // namespace

TEST_CASE("io.safetensors: round trip of every dtype, 0-d, empty and strided tensors, metadata") {
  TempDir dir;
  std::string path = dir.file("all.safetensors");
  Tensor f32 = from_vector<float>({1.5f, -2.25f, 3e-8f, INFINITY, 999.f, 0.f}, {2, 3});
  Tensor f64 = from_vector<double>({M_PI, -1e300}, {2}, DType::F64);
  Tensor bf16 = from_vector<float>({1.0f, -3.5f, 0.1f}, {3}, DType::BF16);
  Tensor f16 = from_vector<float>({65504.f, -0.5f, 1e-3f, 2.f}, {2, 2}, DType::F16);
  Tensor i32 = from_vector<int32_t>({-7, 2147483647}, {2}, DType::I32);
  Tensor i64 = from_vector<int64_t>({int64_t(1) << 62, -1, 0}, {3}, DType::I64);
  Tensor u8 = from_vector<uint8_t>({0, 255, 17}, {3}, DType::U8);
  Tensor b = from_vector<int64_t>({1, 0, 1, 1}, {4}, DType::Bool);
  Tensor s0 = scalar(42.0, DType::F64);
  Tensor e0 = zeros({0, 3});
  Tensor strided = t(from_vector<float>({1, 2, 3, 4, 5, 6}, {2, 3}));  // [3, 2] transposed view
  // Names out of alphabetical order: header order must survive.
  std::vector<std::pair<std::string, Tensor>> in = {
      {"z.f32", f32}, {"a.f64", f64}, {"m.bf16", bf16}, {"f16", f16}, {"i32", i32}, {"i64", i64},
      {"u8", u8},     {"bool", b},    {"scalar", s0},   {"empty", e0}, {"strided", strided}};
  std::map<std::string, std::string> meta = {{"format", "pt"}, {"note", "quote \" and \xc3\xa9"}};
  write_safetensors(path, in, meta);

  std::string bytes = slurp(path);
  uint64_t n;
  std::memcpy(&n, bytes.data(), 8);
  CHECK(n % 8 == 0);
  CHECK(bytes[8 + n - 1] != '\0');

  for (bool use_mmap : {true, false}) {
    auto f = read_safetensors(path, use_mmap);
    REQUIRE(f.order.size() == in.size());
    CHECK(f.metadata == meta);
    for (size_t i = 0; i < in.size(); ++i) {
      INFO(in[i].first << " mmap " << use_mmap);
      CHECK(f.order[i] == in[i].first);
      const Tensor& got = f.tensors.at(in[i].first);
      CHECK(got.dtype() == in[i].second.dtype());
      CHECK(got.shape() == in[i].second.shape());
      Tensor want = in[i].second.contiguous();
      size_t nb = size_t(want.numel()) * dtype_size(want.dtype());
      CHECK(std::memcmp(got.raw_data(), want.raw_data(), nb) == 0);
    }
    CHECK(f.tensors.at("strided").to_vector<float>() == std::vector<float>{1, 4, 2, 5, 3, 6});
    CHECK(f.tensors.at("scalar").dim() == 0);
    CHECK(f.tensors.at("scalar").item() == 42.0);
    CHECK(f.tensors.at("m.bf16").to(DType::F32).to_vector<float>()[1] == -3.5f);
    CHECK(f.tensors.at("f16").to(DType::F32).to_vector<float>()[0] == 65504.f);
    CHECK(f.tensors.at("i64").to_vector<int64_t>()[0] == int64_t(1) << 62);
    // Zero-copy: every non-empty tensor shares the one mapping/buffer.
    CHECK(f.tensors.at("z.f32").storage()->owner.get() == f.tensors.at("a.f64").storage()->owner.get());
    CHECK(f.tensors.at("z.f32").storage()->owner != nullptr);
  }
}

TEST_CASE("io.safetensors: the writer's exact byte layout") {
  TempDir dir;
  std::string path = dir.file("x.safetensors");
  write_safetensors(path, {{"b", from_vector<float>({1, 2}, {2})}, {"a", scalar(7, DType::I64)}});
  std::string h = R"({"b":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                  R"("a":{"dtype":"I64","shape":[],"data_offsets":[8,16]}})";
  h.append((8 - h.size() % 8) % 8, ' ');
  int64_t seven = 7;
  std::string want = image(h, f32_bytes({1, 2}) + std::string(reinterpret_cast<char*>(&seven), 8));
  CHECK(slurp(path) == want);
}

TEST_CASE("io.safetensors: mapped tensors are copy-on-write and outlive the file object") {
  TempDir dir;
  std::string path = dir.file("w.safetensors");
  write_safetensors(path, {{"w", from_vector<float>({1, 2, 3}, {3})}});
  Tensor w;
  {
    auto f = read_safetensors(path);
    w = f.tensors.at("w");
  }
  w.data<float>()[0] = 10;  // must neither crash nor reach the file
  CHECK(w.to_vector<float>() == std::vector<float>{10, 2, 3});
  CHECK(read_safetensors(path).tensors.at("w").to_vector<float>() == std::vector<float>{1, 2, 3});
}

TEST_CASE("io.safetensors: misaligned data is copied, values intact") {
  // Header of 9 bytes puts the data section at offset 17: f32 cannot be read in place.
  std::string h = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})";
  while (h.size() % 8 != 1) h += ' ';
  REQUIRE(h.size() % 8 == 1);
  std::string img = image(h, f32_bytes({0.5f, -4.f}));
  std::vector<uint64_t> buf(img.size() / 8 + 1);
  std::memcpy(buf.data(), img.data(), img.size());
  auto f = parse_safetensors(buf.data(), img.size(), nullptr, "odd");
  Tensor a = f.tensors.at("a");
  CHECK(a.to_vector<float>() == std::vector<float>{0.5f, -4.f});
  CHECK(reinterpret_cast<uintptr_t>(a.raw_data()) % 4 == 0);
}

TEST_CASE("io.safetensors: malformed headers give clear errors") {
  auto one = [](const std::string& entry, const std::string& data = std::string(8, '\0')) {
    return parse_error(image("{\"t\":" + entry + "}", data));
  };
  auto has = [](const std::string& msg, const std::string& part) {
    INFO(msg);
    CHECK(msg.find("[read_safetensors] 'bad.safetensors': ") == 0);
    CHECK(msg.find(part) != std::string::npos);
  };
  has(parse_error(""), "0 bytes long, expected at least 8");
  has(parse_error("abc"), "3 bytes long");
  has(parse_error(image("{}").substr(0, 8) + "{"), "runs past the end of the file");
  {
    std::string img(16, ' ');
    uint64_t huge = uint64_t(1) << 60;
    std::memcpy(img.data(), &huge, 8);
    has(parse_error(img), "is absurd");
  }
  has(parse_error(image("{\"t\": {")), "not valid JSON");
  has(parse_error(image("")), "not valid JSON");
  has(parse_error(image("[1, 2]")), "expected an object");
  has(parse_error(image(R"({"t":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"t":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})",
                        std::string(8, '\0'))),
      "'t' appears twice");
  has(one(R"({"dtype":"Q32","shape":[2],"data_offsets":[0,8]})"), "unknown dtype 'Q32'");
  has(one(R"({"dtype":"I16","shape":[4],"data_offsets":[0,8]})"), "dtype I16 is not supported");
  has(one(R"({"dtype":"I8","shape":[8],"data_offsets":[0,8]})"), "dtype I8 is not supported");
  has(one(R"({"dtype":3,"shape":[2],"data_offsets":[0,8]})"), "expected a string");
  has(one(R"({"shape":[2],"data_offsets":[0,8]})"), "has no 'dtype'");
  has(one(R"([1])"), "expected an object");
  has(one(R"({"dtype":"F32","shape":[-2],"data_offsets":[0,8]})"), "shape entry: got -2");
  has(one(R"({"dtype":"F32","shape":[2.5],"data_offsets":[0,8]})"), "expected a non-negative integer");
  has(one(R"({"dtype":"F32","shape":"2","data_offsets":[0,8]})"), "expected an array");
  has(one(R"({"dtype":"F32","shape":[4294967296,4294967296],"data_offsets":[0,8]})"), "overflows");
  has(one(R"({"dtype":"F32","shape":[0,4611686018427387904,4611686018427387904],"data_offsets":[0,0]})"),
      "overflows");  // empty, but its strides would overflow
  has(one(R"({"dtype":"F32","shape":[1000000,1000000],"data_offsets":[0,8]})"),
      "byte count: got 8, expected 4000000000000");
  has(one(R"({"dtype":"F32","shape":[1000000,1000000],"data_offsets":[0,4000000000000]})"),
      "run past the data section (8 bytes)");
  has(one(R"({"dtype":"F32","shape":[2],"data_offsets":[8,0]})"), "data_offsets inverted");
  has(one(R"({"dtype":"F32","shape":[2],"data_offsets":[0]})"), "expected [begin, end]");
  has(one(R"({"dtype":"F32","shape":[2],"data_offsets":[-8,0]})"), "data_offsets begin: got -8");
  has(one(R"({"dtype":"F32","shape":[3],"data_offsets":[0,12]})"), "run past the data section");
  has(one(R"({"dtype":"F32","shape":[3],"data_offsets":[0,8]})"), "byte count: got 8, expected 12");
  has(one(R"({"dtype":"BOOL","shape":[2],"data_offsets":[0,2]})", std::string("\x01\x02", 2)),
      "has byte value 2");
  has(parse_error(image(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                        R"("b":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})",
                        std::string(8, '\0'))),
      "overlap");
  has(parse_error(image(R"({"__metadata__":{"k":1}})")), "__metadata__ 'k'");
  has(parse_error(image(R"({"__metadata__":[]})")), "__metadata__ is []");
}

TEST_CASE("io.safetensors: every truncation of a valid file fails cleanly") {
  TempDir dir;
  std::string path = dir.file("t.safetensors");
  write_safetensors(path, {{"a", from_vector<float>({1, 2, 3}, {3})}, {"b", arange(4)}});
  std::string img = slurp(path);
  for (size_t len = 0; len < img.size(); ++len) {
    INFO("length " << len);
    CHECK(parse_error(img.substr(0, len)) != "no error");
  }
  // The same through the file reader, on disk.
  std::string cut = dir.file("cut.safetensors");
  std::ofstream(cut, std::ios::binary) << img.substr(0, img.size() - 3);
  CHECK_THROWS_WITH(read_safetensors(cut), Catch::Contains("cut.safetensors") && Catch::Contains("run past"));
  CHECK_THROWS_WITH(read_safetensors(dir.file("missing.safetensors")),
                    Catch::Contains("missing.safetensors': cannot open"));
  CHECK_THROWS_WITH(read_safetensors(dir.p.string()), Catch::Contains("not a regular file"));
}

TEST_CASE("io.safetensors: random byte corruption parses or throws, never crashes") {
  TempDir dir;
  std::string path = dir.file("f.safetensors");
  write_safetensors(path, {{"a", from_vector<float>({1, 2, 3}, {3})}, {"b", arange(4)}, {"c", ones({2, 2}, DType::Bool)}},
                    {{"k", "v"}});
  const std::string img = slurp(path);
  uint64_t state = 12345;  // fixed LCG: the same corruptions every run
  auto next = [&] { return (state = state * 6364136223846793005ull + 1442695040888963407ull) >> 33; };
  int errors = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    std::string bad = img;
    for (int k = 0, n = 1 + int(next() % 3); k < n; ++k) bad[next() % bad.size()] = char(next() & 0xff);
    if (parse_error(bad) != "no error") ++errors;
  }
  CHECK(errors > 100);  // most corruptions hit the header or the length and must be reported
}

TEST_CASE("io.safetensors: writer rejects bad input") {
  TempDir dir;
  std::string path = dir.file("w.safetensors");
  CHECK_THROWS_WITH(write_safetensors(path, {{"a", ones({1})}, {"a", ones({2})}}),
                    Catch::Contains("'a' given twice"));
  CHECK_THROWS_WITH(write_safetensors(path, {{"__metadata__", ones({1})}}), Catch::Contains("invalid tensor name"));
  CHECK_THROWS_WITH(write_safetensors(path, {{"u", Tensor()}}), Catch::Contains("'u' is undefined"));
  CHECK_THROWS_WITH(write_safetensors(path, {{"bad\xff", ones({1})}}), Catch::Contains("is not valid UTF-8"));
  CHECK_FALSE(fs::exists(path));
}

TEST_CASE("io.safetensors: every shared fixture file reads, with known values") {
  REQUIRE_SHARED_OR_SKIP("fixtures");
  fs::path root = fs::path(pup::test::shared_dir()) / "fixtures";
  int files = 0;
  for (const auto& d : fs::directory_iterator(root)) {
    for (const char* name : {"weights.safetensors", "inputs.safetensors", "expected.safetensors"}) {
      fs::path p = d.path() / name;
      if (!fs::exists(p)) continue;
      INFO(p.string());
      auto f = read_safetensors(p.string());
      auto g = read_safetensors(p.string(), false);
      CHECK(f.order.size() == f.tensors.size());
      CHECK(!f.order.empty());
      CHECK(f.order == g.order);
      for (const auto& n : f.order) {
        const Tensor& a = f.tensors.at(n);
        CHECK((a.dtype() == DType::F32 || a.dtype() == DType::I64));
        CHECK(std::memcmp(a.raw_data(), g.tensors.at(n).raw_data(), size_t(a.numel()) * dtype_size(a.dtype())) == 0);
      }
      ++files;
    }
  }
  CHECK(files >= 17);

  auto anim = read_safetensors((root / "animation_small/inputs.safetensors").string());
  CHECK(anim.tensors.at("parents").to_vector<int64_t>() == std::vector<int64_t>{2, 0, -1, 2, 3, 3});
  CHECK(anim.tensors.at("root_index").dim() == 0);
  CHECK(anim.tensors.at("root_index").item() == 2);
  CHECK(anim.tensors.at("quats_param").shape() == Shape{4, 6, 4});
  auto anim_e = read_safetensors((root / "animation_small/expected.safetensors").string());
  Tensor lr = anim_e.tensors.at("lr_schedule");
  CHECK(lr.shape() == Shape{201});
  CHECK(lr.at({0}) == Approx(1e-5).epsilon(1e-6));  // warm_lr
  CHECK(lr.at({1}) == Approx(1.095e-4).epsilon(1e-6));

  auto skel = read_safetensors((root / "skeleton_tiny/weights.safetensors").string());
  Tensor head = skel.tensors.at("transformer.lm_head.weight");
  Tensor emb = skel.tensors.at("transformer.model.decoder.embed_tokens.weight");
  CHECK(head.shape() == Shape{131, 64});
  CHECK(head.at({0, 0}) == Approx(-0.31160518527030945));
  CHECK(head.to_vector<float>() == emb.to_vector<float>());  // tied
  CHECK(sum(abs(select(emb, 0, 2))).item() == 0);             // padding row zeroed
  CHECK(skel.metadata.at("format") == "pt");
  CHECK(skel.order.size() == 130);

  auto mich = read_safetensors((root / "michelangelo_tiny/weights.safetensors").string());
  Tensor q = mich.tensors.at("point_encoder.model.shape_model.encoder.query");
  CHECK(q.shape() == Shape{17, 64});
  CHECK(q.at({0, 1}) == Approx(-1.1890735626220703));
  CHECK(mich.order[0] == "point_encoder.model.shape_projection");

  auto skin = read_safetensors((root / "skinning_tiny/inputs.safetensors").string());
  Tensor mask = skin.tensors.at("valid_joints_mask");
  CHECK(mask.dtype() == DType::I64);
  CHECK(sum(mask).item() == 9);
  auto gd = skin.tensors.at("graph_dist").to_vector<float>();
  CHECK(std::count(gd.begin(), gd.end(), INFINITY) > 0);
  CHECK(std::count(gd.begin(), gd.end(), 999.f) > 0);

  auto met = read_safetensors((root / "metrics/inputs.safetensors").string());
  CHECK(met.tensors.at("pair0_pred_bones").shape() == Shape{7, 2});
  CHECK(met.tensors.at("pair0_pred_bones").to_vector<int64_t>()[1] == 1);
}
