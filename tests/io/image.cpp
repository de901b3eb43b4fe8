#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "io/image.h"

using namespace pup::io;

TEST_CASE("io.image: PNG round trip keeps every pixel and channel count") {
  for (int ch = 1; ch <= 4; ++ch) {
    Image img = make_image(7, 5, ch);
    for (size_t i = 0; i < img.pixels.size(); ++i) img.pixels[i] = uint8_t((i * 37 + ch) % 256);
    std::vector<uint8_t> png = encode_png(img);
    REQUIRE(png == encode_png(img));  // deterministic bytes
    Image back = decode_image(png.data(), png.size(), "roundtrip");
    REQUIRE(back.width == 7);
    REQUIRE(back.height == 5);
    REQUIRE(back.channels == ch);
    REQUIRE(back.pixels == img.pixels);
  }
}

TEST_CASE("io.image: write_png is atomic and refuses to replace an input") {
  namespace fs = std::filesystem;
  fs::path dir = fs::temp_directory_path() / "pup_io_image_test";
  fs::create_directories(dir);
  Image img = make_image(4, 4, 3, 200);
  std::string out = (dir / "a.png").string();
  write_png(out, img);
  Image back = read_image(out);
  REQUIRE(back.pixels == img.pixels);
  REQUIRE_THROWS_AS(write_png(out, make_image(2, 2, 3), {out}), pup::Error);
  REQUIRE(read_image(out).width == 4);
  fs::remove_all(dir);
}

TEST_CASE("io.image: garbage and missing files are refused naming the file") {
  const uint8_t junk[] = {1, 2, 3, 4, 5, 6, 7, 8};
  try {
    decode_image(junk, sizeof junk, "'junk.png'");
    FAIL("accepted garbage");
  } catch (const pup::Error& e) {
    REQUIRE(std::string(e.what()).find("junk.png") != std::string::npos);
  }
  REQUIRE_THROWS_AS(read_image("/nonexistent/pup.png"), pup::Error);
  Image big = make_image(64, 64, 1);
  std::vector<uint8_t> png = encode_png(big);
  REQUIRE_THROWS_AS(decode_image(png.data(), png.size(), "big", 100), pup::Error);
}

TEST_CASE("io.image: area shrink averages exactly, enlarging interpolates, channels convert") {
  Image img = make_image(4, 2, 1);
  const uint8_t v[] = {0, 100, 200, 40, 10, 20, 30, 50};
  std::copy(v, v + 8, img.pixels.begin());
  Image half = resize_image(img, 2, 1);
  REQUIRE(int(half.at(0, 0, 0)) == 33);  // (0 + 100 + 10 + 20) / 4 = 32.5 -> 33 (round half away)
  REQUIRE(int(half.at(0, 1, 0)) == 80);  // (200 + 40 + 30 + 50) / 4
  Image third = resize_image(make_image(3, 3, 1, 90), 2, 2);
  for (uint8_t p : third.pixels) REQUIRE(int(p) == 90);  // fractional coverage keeps a constant constant
  Image two = make_image(2, 1, 1);
  two.pixels = {0, 200};
  Image four = resize_image(two, 4, 1);
  REQUIRE(int(four.at(0, 0, 0)) == 0);
  REQUIRE(int(four.at(0, 1, 0)) == 50);
  REQUIRE(int(four.at(0, 2, 0)) == 150);
  REQUIRE(int(four.at(0, 3, 0)) == 200);
  Image rgba = convert_channels(two, 4);
  REQUIRE(int(rgba.at(0, 1, 0)) == 200);
  REQUIRE(int(rgba.at(0, 1, 3)) == 255);
  Image gray = convert_channels(convert_channels(two, 3), 1);
  REQUIRE(gray.pixels == two.pixels);
}
