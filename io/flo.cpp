// Middlebury .flo optical flow: "PIEH" (the float 202021.25), int32 width and height, then
// height x width (u, v) float32 pairs, row-major. The reference writes one per frame pair.
#include <bit>
#include <cstring>

#include "core/error.h"
#include "io/atomic_file.h"
#include "io/file_bytes.h"
#include "io/frames.h"

namespace pup::io {

static_assert(std::endian::native == std::endian::little, ".flo is little-endian");

namespace {
constexpr float kMagic = 202021.25f;
// Larger than any video frame; a bigger side means a corrupt header.
constexpr int32_t kMaxSide = 1 << 15;
}  // namespace

Tensor read_flo(const std::string& path) {
  std::vector<uint8_t> b = read_file_bytes(path, "read_flo");
  PUP_CHECK(b.size() >= 12, "read_flo", "'", path, "': got ", b.size(), " bytes, expected a 12-byte header at least");
  float magic;
  int32_t w, h;
  std::memcpy(&magic, &b[0], 4);
  std::memcpy(&w, &b[4], 4);
  std::memcpy(&h, &b[8], 4);
  PUP_CHECK(magic == kMagic, "read_flo", "'", path, "': magic ", magic, " is not 202021.25 (not a .flo file)");
  PUP_CHECK(w > 0 && h > 0 && w <= kMaxSide && h <= kMaxSide, "read_flo", "'", path, "': size ", w, "x", h,
            " is absurd, expected 1..", kMaxSide, " per side");
  const size_t need = size_t(w) * size_t(h) * 8;
  PUP_CHECK(b.size() - 12 == need, "read_flo", "'", path, "': got ", b.size() - 12, " data bytes, expected ", need,
            " for ", w, "x", h);
  Tensor t = empty({h, w, 2}, DType::F32);
  std::memcpy(t.raw_data(), &b[12], need);
  return t;
}

void write_flo(const std::string& path, const Tensor& flow, const std::vector<std::string>& inputs) {
  PUP_CHECK(flow.defined() && flow.dim() == 3 && flow.size(2) == 2, "write_flo", "'", path, "': flow shape ",
            flow.defined() ? shape_str(flow.shape()) : "undefined", ", expected [H, W, 2]");
  PUP_CHECK(is_floating(flow.dtype()), "write_flo", "'", path, "': dtype ", dtype_name(flow.dtype()), ", expected a float");
  const int64_t h = flow.size(0), w = flow.size(1);
  PUP_CHECK(w > 0 && h > 0 && w <= kMaxSide && h <= kMaxSide, "write_flo", "'", path, "': size ", w, "x", h,
            ", expected 1..", kMaxSide, " per side");
  Tensor c = flow.detach().to(DType::F32).contiguous();
  std::string out(12, '\0');
  int32_t wi = int32_t(w), hi = int32_t(h);
  std::memcpy(&out[0], &kMagic, 4);
  std::memcpy(&out[4], &wi, 4);
  std::memcpy(&out[8], &hi, 4);
  out.append(static_cast<const char*>(c.raw_data()), size_t(w * h * 8));
  write_file_atomic(path, out, AtomicWriteOptions{inputs});
}

}  // namespace pup::io
