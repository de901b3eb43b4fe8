// stb's implementations are compiled here with static linkage: libtinygltf exports its own copy of
// stb_image, and static symbols keep the two from colliding.
#define STB_IMAGE_IMPLEMENTATION
#define STB_IMAGE_STATIC
#define STBI_NO_HDR
#define STBI_NO_LINEAR
#define STB_IMAGE_WRITE_IMPLEMENTATION
#define STB_IMAGE_WRITE_STATIC
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmissing-field-initializers"
#pragma GCC diagnostic ignored "-Wsign-compare"
#pragma GCC diagnostic ignored "-Wunused-function"
#include <stb_image.h>
#include <stb_image_write.h>
#pragma GCC diagnostic pop

#include "io/image.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "io/atomic_file.h"
#include "io/file_bytes.h"

namespace pup::io {

Image make_image(int width, int height, int channels, uint8_t fill) {
  PUP_CHECK(width > 0 && height > 0, "io.image", "size must be positive: got ", width, "x", height);
  PUP_CHECK(channels >= 1 && channels <= 4, "io.image", "channels: got ", channels, ", expected 1..4");
  Image img;
  img.width = width;
  img.height = height;
  img.channels = channels;
  img.pixels.assign(size_t(width) * size_t(height) * size_t(channels), fill);
  return img;
}

Image decode_image(const uint8_t* data, size_t size, const std::string& where, int64_t max_pixels) {
  PUP_CHECK(size > 0 && size < size_t(INT32_MAX), "io.image", where, ": size ", size, " bytes is not a readable image");
  int w = 0, h = 0, c = 0;
  PUP_CHECK(stbi_info_from_memory(data, int(size), &w, &h, &c), "io.image", where,
            ": not a PNG/JPEG/BMP/TGA image (", stbi_failure_reason(), ")");
  PUP_CHECK(w > 0 && h > 0 && int64_t(w) * int64_t(h) <= max_pixels, "io.image", where, ": image of ", w, "x", h,
            " pixels: got ", int64_t(w) * int64_t(h), " pixels, expected at most ", max_pixels);
  uint8_t* px = stbi_load_from_memory(data, int(size), &w, &h, &c, 0);
  PUP_CHECK(px != nullptr, "io.image", where, ": cannot decode (", stbi_failure_reason(), ")");
  Image img;
  img.width = w;
  img.height = h;
  img.channels = c;
  img.pixels.assign(px, px + size_t(w) * size_t(h) * size_t(c));
  stbi_image_free(px);
  return img;
}

Image read_image(const std::string& path, int64_t max_pixels) {
  std::vector<uint8_t> bytes = read_file_bytes(path, "io.image");
  return decode_image(bytes.data(), bytes.size(), "'" + path + "'", max_pixels);
}

std::vector<uint8_t> encode_png(const Image& img) {
  PUP_CHECK(!img.empty() && img.pixels.size() == size_t(img.width) * size_t(img.height) * size_t(img.channels),
            "io.image", "encode_png: pixel buffer of ", img.pixels.size(), " bytes does not match ", img.width, "x",
            img.height, "x", img.channels);
  std::vector<uint8_t> out;
  auto sink = [](void* ctx, void* data, int n) {
    auto* v = static_cast<std::vector<uint8_t>*>(ctx);
    v->insert(v->end(), static_cast<uint8_t*>(data), static_cast<uint8_t*>(data) + n);
  };
  int ok = stbi_write_png_to_func(sink, &out, img.width, img.height, img.channels, img.pixels.data(),
                                  img.width * img.channels);
  PUP_CHECK(ok, "io.image", "PNG encoding of a ", img.width, "x", img.height, " image failed");
  return out;
}

void write_png(const std::string& path, const Image& img, const std::vector<std::string>& inputs) {
  std::vector<uint8_t> bytes = encode_png(img);
  AtomicWriteOptions opts;
  opts.inputs = inputs;
  write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()), opts);
}

Image convert_channels(const Image& img, int channels) {
  Image out = make_image(img.width, img.height, channels);
  const bool in_alpha = img.channels == 2 || img.channels == 4, out_alpha = channels == 2 || channels == 4;
  const int in_color = in_alpha ? img.channels - 1 : img.channels, out_color = out_alpha ? channels - 1 : channels;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      uint8_t rgb[3];
      if (in_color == 1) {
        rgb[0] = rgb[1] = rgb[2] = img.at(y, x, 0);
      } else {
        for (int c = 0; c < 3; ++c) rgb[c] = img.at(y, x, c);
      }
      if (out_color == 1) {
        out.at(y, x, 0) = uint8_t(std::lround(0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]));
      } else {
        for (int c = 0; c < 3; ++c) out.at(y, x, c) = rgb[c];
      }
      if (out_alpha) out.at(y, x, channels - 1) = in_alpha ? img.at(y, x, img.channels - 1) : 255;
    }
  return out;
}

namespace {

// Exact area coverage of source pixels by one destination pixel along one axis.
struct Span {
  int first = 0;
  std::vector<double> weights;
};

std::vector<Span> area_spans(int src, int dst) {
  std::vector<Span> spans(static_cast<size_t>(dst));
  const double scale = double(src) / double(dst);
  for (int i = 0; i < dst; ++i) {
    const double a = i * scale, b = (i + 1) * scale;
    Span& s = spans[size_t(i)];
    s.first = int(std::floor(a));
    for (int k = s.first; k < src && k < b; ++k) s.weights.push_back((std::min(b, k + 1.0) - std::max(a, double(k))) / scale);
  }
  return spans;
}

std::vector<Span> bilinear_spans(int src, int dst) {
  std::vector<Span> spans(static_cast<size_t>(dst));
  const double scale = double(src) / double(dst);
  for (int i = 0; i < dst; ++i) {
    const double c = std::clamp((i + 0.5) * scale - 0.5, 0.0, double(src - 1));
    const int k = std::min(int(std::floor(c)), src - 1);
    const double f = c - k;
    Span& s = spans[size_t(i)];
    s.first = k;
    s.weights = {1 - f};
    if (k + 1 < src) s.weights.push_back(f);
  }
  return spans;
}

}  // namespace

Image resize_image(const Image& img, int width, int height) {
  PUP_CHECK(!img.empty(), "io.image", "resize_image of an empty image");
  Image out = make_image(width, height, img.channels);
  if (width == img.width && height == img.height) return img;
  // Separable: each axis shrinks by area or grows bilinearly on its own.
  const std::vector<Span> sx = width < img.width ? area_spans(img.width, width) : bilinear_spans(img.width, width);
  const std::vector<Span> sy = height < img.height ? area_spans(img.height, height) : bilinear_spans(img.height, height);
  const int C = img.channels;
  std::vector<double> rows(size_t(img.height) * size_t(width) * size_t(C), 0.0);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < width; ++x)
      for (size_t k = 0; k < sx[size_t(x)].weights.size(); ++k)
        for (int c = 0; c < C; ++c)
          rows[(size_t(y) * size_t(width) + size_t(x)) * size_t(C) + size_t(c)] +=
              sx[size_t(x)].weights[k] * img.at(y, sx[size_t(x)].first + int(k), c);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x)
      for (int c = 0; c < C; ++c) {
        double v = 0;
        for (size_t k = 0; k < sy[size_t(y)].weights.size(); ++k)
          v += sy[size_t(y)].weights[k] * rows[((size_t(sy[size_t(y)].first) + k) * size_t(width) + size_t(x)) * size_t(C) + size_t(c)];
        out.at(y, x, c) = uint8_t(std::clamp(std::lround(v), 0L, 255L));
      }
  return out;
}

}  // namespace pup::io
