#pragma once
// 8-bit raster images in and out: PNG/JPEG/BMP/TGA read through stb_image, PNG written through
// stb_image_write (atomically, never over an input). Pixels are interleaved, row-major, row 0 at
// the top, so they map one to one onto the renderer's [H, W, C] tensors.
#include <cstdint>
#include <string>
#include <vector>

namespace pup::io {

struct Image {
  int width = 0, height = 0, channels = 0;  // channels 1 (gray), 2 (gray+alpha), 3 (RGB), 4 (RGBA)
  std::vector<uint8_t> pixels;              // [height][width][channels]

  uint8_t& at(int y, int x, int c) { return pixels[(size_t(y) * size_t(width) + size_t(x)) * size_t(channels) + size_t(c)]; }
  uint8_t at(int y, int x, int c) const { return pixels[(size_t(y) * size_t(width) + size_t(x)) * size_t(channels) + size_t(c)]; }
  bool empty() const { return pixels.empty(); }
};

Image make_image(int width, int height, int channels, uint8_t fill = 0);

// Reads a file in its stored channel count (a palette PNG comes back as RGB or RGBA). Refuses,
// naming the file, what is not an image, and images over `max_pixels` before decoding them.
Image read_image(const std::string& path, int64_t max_pixels = int64_t(1) << 28);
// Decodes bytes already in memory; `where` names them in errors.
Image decode_image(const uint8_t* data, size_t size, const std::string& where,
                   int64_t max_pixels = int64_t(1) << 28);

// PNG bytes of an image (deterministic: same pixels, same bytes).
std::vector<uint8_t> encode_png(const Image& img);
// Writes a PNG atomically; refuses to replace any of `inputs`.
void write_png(const std::string& path, const Image& img, const std::vector<std::string>& inputs = {});

// Another channel count: gray <-> RGB by replication / Rec. 601 luma; alpha added opaque or dropped.
Image convert_channels(const Image& img, int channels);
// Resampled to width x height: area average when shrinking (no aliasing of thin silhouettes),
// bilinear when enlarging. Equal size returns a copy.
Image resize_image(const Image& img, int width, int height);

}  // namespace pup::io
