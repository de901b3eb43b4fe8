#include <catch2/catch.hpp>

#include <cstring>
#include <string>
#include <vector>

#include "core/pup.h"
#include "io/frames.h"
#include "io_test_util.h"

using namespace pup;

namespace {

// A .npy file as NumPy writes it: magic, version, header length, the dict padded with spaces to
// a 64-byte boundary and closed by '\n', then the raw data.
std::string npy(const std::string& dict, const std::string& data, int major = 1) {
  const size_t prefix = major == 1 ? 10 : 12;
  std::string h = dict;
  size_t total = (prefix + h.size() + 1 + 63) / 64 * 64;
  h.append(total - prefix - h.size() - 1, ' ');
  h += '\n';
  std::string out = "\x93NUMPY";
  out += char(major);
  out += char(0);
  uint32_t n = uint32_t(h.size());
  if (major == 1) {
    out += char(n & 0xff);
    out += char(n >> 8);
  } else {
    out.append(reinterpret_cast<const char*>(&n), 4);
  }
  return out + h + data;
}

template <class T>
std::string raw(const std::vector<T>& v) {
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}

std::string npy_error(const std::string& bytes) {
  const std::string p = test::scratch_dir("npy_bad") + "/bad.npy";
  test::write_file(p, bytes);
  try {
    io::read_npy(p);
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

std::string flo_error(const std::string& bytes) {
  const std::string p = test::scratch_dir("flo_bad") + "/bad.flo";
  test::write_file(p, bytes);
  try {
    io::read_flo(p);
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

}  // namespace

TEST_CASE("io.npy: write_npy produces NumPy's exact bytes and every dtype round-trips") {
  const std::string dir = test::scratch_dir("npy_rt");
  Tensor a = from_vector(std::vector<float>{0, 1, 2, 3, 4, 5}, {2, 3});
  io::write_npy(dir + "/a.npy", a);
  // What np.save(np.arange(6, dtype='<f4').reshape(2, 3)) writes.
  CHECK(test::read_file(dir + "/a.npy") ==
        npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", raw(std::vector<float>{0, 1, 2, 3, 4, 5})));
  CHECK(test::read_file(dir + "/a.npy").size() == 128 + 24);

  struct Case {
    Tensor t;
    DType back;
  };
  std::vector<Case> cases = {
      {from_vector(std::vector<double>{1.5, -2.25, 1e300}, {3}), DType::F64},
      {from_vector(std::vector<int64_t>{-1, 1ll << 40, 7, 0}, {2, 2}), DType::I64},
      {from_vector(std::vector<int32_t>{-5, 6}, {2}), DType::I64},  // i4 widens to i64
      {from_vector(std::vector<uint8_t>{0, 200, 255}, {3, 1}), DType::U8},
      {from_vector(std::vector<uint8_t>{1, 0, 1}, {3}, DType::Bool), DType::Bool},
      {from_vector(std::vector<float>{0.5f, -2.f}, {2}).to(DType::F16), DType::F16},
      {from_vector(std::vector<float>{0.5f, -2.f}, {2}).to(DType::BF16), DType::F32},  // no bf16 in NumPy
      {scalar(3.25, DType::F64), DType::F64},
      {zeros({0, 3}), DType::F32},
      {zeros({2, 1, 3, 1}), DType::F32},
  };
  for (size_t k = 0; k < cases.size(); ++k) {
    const std::string p = dir + "/c" + std::to_string(k) + ".npy";
    io::write_npy(p, cases[k].t);
    Tensor r = io::read_npy(p);
    INFO("case " << k << " " << cases[k].t.str());
    CHECK(r.dtype() == cases[k].back);
    CHECK(r.shape() == cases[k].t.shape());
    CHECK(r.to_vector<double>() == cases[k].t.to_vector<double>());
  }
  CHECK(test::read_file(dir + "/c0.npy").find("'shape': (3,)") != std::string::npos);
  CHECK(test::read_file(dir + "/c7.npy").find("'shape': ()") != std::string::npos);
  // A non-contiguous view is written in logical (C) order.
  Tensor big = from_vector(std::vector<float>{1, 2, 3, 4, 5, 6}, {2, 3});
  Tensor tr = make_view(big, {3, 2}, {1, 3}, 0);
  io::write_npy(dir + "/t.npy", tr);
  CHECK(io::read_npy(dir + "/t.npy").to_vector<float>() == std::vector<float>{1, 4, 2, 5, 3, 6});
  // Writing over an input is refused (atomic writer), and the input is untouched.
  CHECK_THROWS(io::write_npy(dir + "/a.npy", zeros({1}), {dir + "/a.npy"}));
  CHECK(io::read_npy(dir + "/a.npy").shape() == Shape{2, 3});
}

TEST_CASE("io.npy: versions 2 and 3, Fortran order and old-style headers are read") {
  const std::string dir = test::scratch_dir("npy_versions");
  const std::string d6 = raw(std::vector<float>{1, 2, 3, 4, 5, 6});
  for (int major : {1, 2, 3}) {
    test::write_file(dir + "/v.npy", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (3, 2), }", d6, major));
    Tensor t = io::read_npy(dir + "/v.npy");
    CHECK(t.shape() == Shape{3, 2});
    CHECK(t.at({2, 1}) == 6.0);
  }
  // Column-major data of [[1, 2, 3], [4, 5, 6]] is 1 4 2 5 3 6.
  test::write_file(dir + "/f.npy", npy("{'descr': '<i8', 'fortran_order': True, 'shape': (2, 3), }",
                                       raw(std::vector<int64_t>{1, 4, 2, 5, 3, 6})));
  Tensor f = io::read_npy(dir + "/f.npy");
  CHECK(f.shape() == Shape{2, 3});
  CHECK(f.to_vector<int64_t>() == std::vector<int64_t>{1, 2, 3, 4, 5, 6});
  // Key order, double quotes, Python 2 longs, '|' byte order and single-byte '>' all occur.
  test::write_file(dir + "/o.npy", npy("{\"shape\": (2L,), \"fortran_order\": False, \"descr\": \"|u1\"}", "\x05\x07"));
  CHECK(io::read_npy(dir + "/o.npy").to_vector<int32_t>() == std::vector<int32_t>{5, 7});
  test::write_file(dir + "/b.npy", npy("{'descr': '>b1', 'fortran_order': False, 'shape': (3,), }", std::string("\x00\x02\x01", 3)));
  Tensor b = io::read_npy(dir + "/b.npy");
  CHECK(b.dtype() == DType::Bool);
  CHECK(b.to_vector<int32_t>() == std::vector<int32_t>{0, 1, 1});
  // Extra bytes after the data are ignored, as np.load does.
  test::write_file(dir + "/x.npy", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (1,), }", d6));
  CHECK(io::read_npy(dir + "/x.npy").to_vector<float>() == std::vector<float>{1});
}

TEST_CASE("io.npy: malformed files are refused with a message naming the problem") {
  const std::string ok = "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }";
  const std::string d2 = raw(std::vector<float>{1, 2});
  CHECK(npy_error(npy(ok, d2)) == "no error");
  CHECK_THAT(npy_error("PK\x03\x04 not numpy at all"), Catch::Contains("no \\x93NUMPY magic") && Catch::Contains("bad.npy"));
  CHECK_THAT(npy_error(npy(ok, d2, 4)), Catch::Contains("format version 4.0"));
  CHECK_THAT(npy_error(npy("{'descr': '>f4', 'fortran_order': False, 'shape': (2,), }", d2)), Catch::Contains("big-endian"));
  CHECK_THAT(npy_error(npy("{'descr': '<c8', 'fortran_order': False, 'shape': (2,), }", d2)), Catch::Contains("not supported"));
  CHECK_THAT(npy_error(npy("{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (2,), }", d2)),
             Catch::Contains("malformed header"));
  CHECK_THAT(npy_error(npy("{'descr': '<f4', 'shape': (2,), }", d2)), Catch::Contains("lacks"));
  CHECK_THAT(npy_error(npy("{'descr': '<f4', 'fortran_order': Maybe, 'shape': (2,), }", d2)),
             Catch::Contains("True or False"));
  CHECK_THAT(npy_error(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2,-1), }", d2)),
             Catch::Contains("malformed shape"));
  CHECK_THAT(npy_error(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'extra': 1}", d2)),
             Catch::Contains("unknown header key 'extra'"));
  CHECK_THAT(npy_error(npy(ok, d2.substr(0, 7))), Catch::Contains("truncated") && Catch::Contains("needs 8"));
  // Absurd shapes fail on the size check, before any allocation.
  CHECK_THAT(npy_error(npy("{'descr': '<f8', 'fortran_order': False, 'shape': (1099511627776, 1099511627776), }", d2)),
             Catch::Contains("absurd"));
  CHECK_THAT(npy_error(npy("{'descr': '<f8', 'fortran_order': False, 'shape': (100000000000,), }", d2)),
             Catch::Contains("truncated"));
  // A header length pointing past the end of the file.
  std::string cut = npy(ok, d2);
  cut[8] = char(0xff);
  cut[9] = char(0x7f);
  CHECK_THAT(npy_error(cut), Catch::Contains("truncated: header"));
  CHECK_THAT(npy_error(std::string("\x93NUMPY\x02\x00\xff\xff\xff\x7f", 12)), Catch::Contains("absurd"));
  CHECK_THROWS_WITH(io::read_npy("/nonexistent/x.npy"), Catch::Contains("/nonexistent/x.npy"));
}

TEST_CASE("io.flo: Middlebury flow round-trips and bad files are refused") {
  const std::string dir = test::scratch_dir("flo");
  std::vector<float> v(3 * 4 * 2);
  for (size_t i = 0; i < v.size(); ++i) v[i] = float(i) * 0.25f - 2.f;
  Tensor flow = from_vector(v, {3, 4, 2});
  io::write_flo(dir + "/a.flo", flow);
  const std::string bytes = test::read_file(dir + "/a.flo");
  REQUIRE(bytes.size() == 12 + v.size() * 4);
  CHECK(bytes.substr(0, 4) == "PIEH");  // 202021.25 as little-endian f32
  int32_t w, h;
  std::memcpy(&w, &bytes[4], 4);
  std::memcpy(&h, &bytes[8], 4);
  CHECK(w == 4);
  CHECK(h == 3);
  Tensor r = io::read_flo(dir + "/a.flo");
  CHECK(r.shape() == Shape{3, 4, 2});
  CHECK(r.to_vector<float>() == v);
  io::write_flo(dir + "/d.flo", flow.to(DType::F64));
  CHECK(test::read_file(dir + "/d.flo") == bytes);

  CHECK_THROWS_WITH(io::write_flo(dir + "/x.flo", zeros({3, 4, 3})), Catch::Contains("expected [H, W, 2]"));
  CHECK_THROWS_WITH(io::write_flo(dir + "/x.flo", zeros({3, 4, 2}, DType::I64)), Catch::Contains("expected a float"));
  CHECK_THROWS(io::write_flo(dir + "/a.flo", flow, {dir + "/a.flo"}));

  auto header = [](float magic, int32_t w, int32_t h) {
    std::string s(12, '\0');
    std::memcpy(&s[0], &magic, 4);
    std::memcpy(&s[4], &w, 4);
    std::memcpy(&s[8], &h, 4);
    return s;
  };
  CHECK(flo_error(header(202021.25f, 1, 1) + std::string(8, '\0')) == "no error");
  CHECK_THAT(flo_error("PIE"), Catch::Contains("12-byte header"));
  CHECK_THAT(flo_error(header(1.f, 1, 1) + std::string(8, '\0')), Catch::Contains("not a .flo"));
  CHECK_THAT(flo_error(header(202021.25f, 1 << 20, 1 << 20)), Catch::Contains("absurd"));
  CHECK_THAT(flo_error(header(202021.25f, -4, 2)), Catch::Contains("absurd"));
  CHECK_THAT(flo_error(header(202021.25f, 2, 2) + std::string(31, '\0')), Catch::Contains("got 31 data bytes, expected 32"));
}
