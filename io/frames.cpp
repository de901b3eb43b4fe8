#include "io/frames.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <filesystem>

#include "core/error.h"
#include "io/file_bytes.h"
#include "io/image.h"

namespace pup::io {

namespace {

constexpr const char* kWhere = "read_frames";
// Beyond this a working size is a typo (or an attempt to allocate the machine away).
constexpr int kMaxSize = 8192;

bool is_frame_file(const std::filesystem::directory_entry& e) {
  if (!e.is_regular_file()) return false;
  std::string ext = lower_extension(e.path().string());
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg";
}

// Image files of a folder sorted by file name (frame_0002 before frame_0010 only when the
// numbers are zero-padded, as ffmpeg writes them; the reference sorts the same way).
std::vector<std::string> list_images(const std::string& dir, const char* what) {
  namespace fs = std::filesystem;
  std::error_code ec;
  PUP_CHECK(fs::is_directory(dir, ec), kWhere, what, " '", dir, "' is not a folder");
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (is_frame_file(e)) files.push_back(e.path().string());
  PUP_CHECK(!ec, kWhere, what, " '", dir, "': cannot list: ", ec.message());
  std::sort(files.begin(), files.end(), [](const std::string& a, const std::string& b) {
    return fs::path(a).filename().string() < fs::path(b).filename().string();
  });
  return files;
}

// The square canvas of side m with the image centred on it; uncovered pixels white, and
// transparent when the image has alpha (so padding never counts as foreground).
Image pad_square(const Image& img, int m, int pad_x, int pad_y) {
  if (img.width == m && img.height == m) return img;
  const int c = img.channels;
  Image out = make_image(m, m, c, 255);
  if (c == 4)
    for (size_t i = 3; i < out.pixels.size(); i += 4) out.pixels[i] = 0;
  for (int y = 0; y < img.height; ++y)
    std::copy_n(&img.pixels[size_t(y) * size_t(img.width) * size_t(c)], size_t(img.width) * size_t(c),
                &out.pixels[(size_t(y + pad_y) * size_t(m) + size_t(pad_x)) * size_t(c)]);
  return out;
}

// Working-size binary mask from a full-size 0/255 one: area-averaged then halved, so a working
// pixel is foreground when most of the source pixels under it are.
void store_mask(const Image& full, int s, float* dst) {
  Image small = resize_image(full, s, s);
  for (size_t i = 0; i < size_t(s) * size_t(s); ++i) dst[i] = small.pixels[i] >= 128 ? 1.f : 0.f;
}

void check_options(const FrameOptions& opts, const char* where) {
  PUP_CHECK(opts.size >= 0 && opts.size <= kMaxSize, where, "size: got ", opts.size, ", expected 0 (native) or 1..", kMaxSize);
  PUP_CHECK(opts.max_frames >= 1, where, "max_frames: got ", opts.max_frames, ", expected >= 1");
  PUP_CHECK(opts.white_threshold >= 0 && opts.white_threshold < 1, where, "white_threshold: got ",
            opts.white_threshold, ", expected in [0, 1)");
}

// Where the pixels come from is the only difference between files and memory: `frame(t)` gives
// frame t and `mask(t)` its mask (called only when `has_masks`), each named for errors by
// `v.files[t]` and `mask_name(t)`. One frame is held at a time.
template <class FrameFn, class MaskFn, class MaskNameFn>
VideoFrames build_frames(VideoFrames v, bool has_masks, FrameFn frame, MaskFn mask, MaskNameFn mask_name,
                         const FrameOptions& opts, const char* where) {
  const int64_t T = int64_t(v.files.size());
  Image first = frame(0);
  const int w = first.width, h = first.height;
  const int m = std::max(w, h);
  const int s = opts.size > 0 ? opts.size : m;
  PUP_CHECK(s <= kMaxSize, where, "'", v.files[0], "': working size ", s, " is over ", kMaxSize, "; pass a size");
  const int pad_x = (m - w) / 2, pad_y = (m - h) / 2;
  v.source_width = w;
  v.source_height = h;
  v.scale = double(m) / double(s);
  v.pad_x = pad_x;
  v.pad_y = pad_y;

  const size_t plane = size_t(s) * size_t(s);
  v.rgb = empty({T, s, s, 3}, DType::F32);
  v.mask = zeros({T, s, s}, DType::F32);
  // Both automatic masks are built as we go; which one is used is known only at the end
  // (alpha wins when any frame has a pixel that is not opaque).
  Tensor white_mask = has_masks ? Tensor() : zeros({T, s, s}, DType::F32);
  Tensor alpha_mask = has_masks ? Tensor() : zeros({T, s, s}, DType::F32);
  bool alpha_used = false;
  bool white[256];
  for (int i = 0; i < 256; ++i) white[i] = double(i) / 255.0 > opts.white_threshold;

  for (int64_t t = 0; t < T; ++t) {
    const std::string& file = v.files[size_t(t)];
    Image img = t == 0 ? std::move(first) : frame(t);
    PUP_CHECK(img.width == w && img.height == h, where, "'", file, "' is ", img.width, "x", img.height,
              ", expected ", w, "x", h, " like '", v.files[0], "' (every frame must have the same size)");
    const bool has_alpha = img.channels == 2 || img.channels == 4;
    img = convert_channels(img, has_alpha ? 4 : 3);
    if (has_alpha)
      for (size_t i = 3; i < img.pixels.size() && !alpha_used; i += 4) alpha_used = img.pixels[i] != 255;
    // A render already composited over white keeps its RGB under the alpha (every fully
    // transparent pixel is white): compositing its antialiased edges again would lighten them.
    bool over_white = false;
    if (has_alpha) {
      bool any_clear = false, clear_white = true;
      for (size_t i = 0; i < img.pixels.size() && clear_white; i += 4)
        if (img.pixels[i + 3] == 0) {
          any_clear = true;
          clear_white = img.pixels[i] == 255 && img.pixels[i + 1] == 255 && img.pixels[i + 2] == 255;
        }
      over_white = any_clear && clear_white;
      v.already_over_white = v.already_over_white || over_white;
    }
    Image sq = pad_square(img, m, pad_x, pad_y);
    const int c = sq.channels;

    // Composite over white at source resolution (non-premultiplied alpha), then resample.
    Image over = make_image(m, m, 3);
    Image wkey = make_image(m, m, 1), akey = make_image(m, m, 1);
    for (size_t p = 0; p < size_t(m) * size_t(m); ++p) {
      const uint8_t* src = &sq.pixels[p * size_t(c)];
      const int a = c == 4 ? src[3] : 255;
      const int ca = over_white ? 255 : a;
      bool bg = true;
      for (int k = 0; k < 3; ++k) {
        int o = (src[k] * ca + 255 * (255 - ca) + 127) / 255;
        over.pixels[p * 3 + size_t(k)] = uint8_t(o);
        bg = bg && white[o];
      }
      wkey.pixels[p] = bg ? 0 : 255;
      akey.pixels[p] = a >= 128 ? 255 : 0;
    }
    Image small = resize_image(over, s, s);
    float* rgb = v.rgb.data<float>() + size_t(t) * plane * 3;
    for (size_t i = 0; i < plane * 3; ++i) rgb[i] = float(small.pixels[i]) / 255.f;

    if (has_masks) {
      Image mk = mask(t);
      PUP_CHECK(mk.width == w && mk.height == h, where, "mask '", mask_name(t), "' is ", mk.width, "x", mk.height,
                ", expected ", w, "x", h, " like its frame '", file, "'");
      mk = convert_channels(mk, 1);
      for (auto& px : mk.pixels) px = px >= 128 ? 255 : 0;
      // Padding is background: the white fill of pad_square on a one-channel image would be 255.
      Image msq = make_image(m, m, 1, 0);
      for (int y = 0; y < h; ++y)
        std::copy_n(&mk.pixels[size_t(y) * size_t(w)], size_t(w), &msq.pixels[size_t(y + pad_y) * size_t(m) + size_t(pad_x)]);
      store_mask(msq, s, v.mask.data<float>() + size_t(t) * plane);
    } else {
      store_mask(wkey, s, white_mask.data<float>() + size_t(t) * plane);
      store_mask(akey, s, alpha_mask.data<float>() + size_t(t) * plane);
    }
  }
  if (has_masks) {
    v.mask_source = "masks";
  } else if (alpha_used) {
    v.mask = alpha_mask;
    v.mask_source = "alpha";
  } else {
    v.mask = white_mask;
    v.mask_source = "white";
  }
  return v;
}

void check_image(const Image& img, const std::string& name, const char* where) {
  PUP_CHECK(img.width > 0 && img.height > 0 && img.channels >= 1 && img.channels <= 4, where, "'", name,
            "': got a ", img.width, "x", img.height, "x", img.channels, " image, expected a non-empty image with 1-4 channels");
  PUP_CHECK(img.pixels.size() == size_t(img.width) * size_t(img.height) * size_t(img.channels), where, "'", name,
            "': pixels: got ", img.pixels.size(), " bytes, expected ", size_t(img.width) * size_t(img.height) * size_t(img.channels));
}

}  // namespace

VideoFrames read_frames(const std::string& dir, const FrameOptions& opts) {
  check_options(opts, kWhere);
  VideoFrames v;
  v.files = list_images(dir, "frames folder");
  const int64_t T = int64_t(v.files.size());
  PUP_CHECK(T > 0, kWhere, "frames folder '", dir, "' holds no PNG or JPEG images");
  PUP_CHECK(T <= opts.max_frames, kWhere, "frames folder '", dir, "': got ", T, " frames, expected at most ",
            opts.max_frames, " (raise max_frames or subsample the video)");
  std::vector<std::string> masks;
  if (!opts.masks_dir.empty()) {
    masks = list_images(opts.masks_dir, "masks folder");
    PUP_CHECK(int64_t(masks.size()) == T, kWhere, "masks folder '", opts.masks_dir, "': got ", masks.size(),
              " masks, expected one per frame (", T, ")");
  }
  std::vector<std::string> files = v.files;
  return build_frames(
      std::move(v), !masks.empty(), [&](int64_t t) { return read_image(files[size_t(t)]); },
      [&](int64_t t) { return read_image(masks[size_t(t)]); }, [&](int64_t t) { return masks[size_t(t)]; }, opts,
      kWhere);
}

VideoFrames frames_from_images(const std::vector<Image>& frames, const std::vector<Image>& masks,
                               const FrameOptions& opts, const std::vector<std::string>& names) {
  const char* where = "frames_from_images";
  check_options(opts, where);
  const int64_t T = int64_t(frames.size());
  PUP_CHECK(T > 0, where, "frames: got 0, expected at least 1");
  PUP_CHECK(T <= opts.max_frames, where, "frames: got ", T, ", expected at most ", opts.max_frames);
  PUP_CHECK(masks.empty() || int64_t(masks.size()) == T, where, "masks: got ", masks.size(),
            ", expected none or one per frame (", T, ")");
  PUP_CHECK(names.empty() || int64_t(names.size()) == T, where, "names: got ", names.size(), ", expected ", T);
  VideoFrames v;
  for (int64_t t = 0; t < T; ++t) v.files.push_back(names.empty() ? str("frame ", t) : names[size_t(t)]);
  std::vector<std::string> files = v.files;
  auto mask_name = [&](int64_t t) { return str("mask of ", files[size_t(t)]); };
  return build_frames(
      std::move(v), !masks.empty(),
      [&](int64_t t) {
        check_image(frames[size_t(t)], files[size_t(t)], where);
        return frames[size_t(t)];
      },
      [&](int64_t t) {
        check_image(masks[size_t(t)], mask_name(t), where);
        return masks[size_t(t)];
      },
      mask_name, opts, where);
}

}  // namespace pup::io
