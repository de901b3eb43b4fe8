#pragma once
// The video input of the animation stage: a folder of frames (PNG/JPEG, sorted by name), turned
// into the working-size square images the optimiser renders at, with the foreground mask, plus the
// side inputs the reference reads: CoTracker-style .npy tracks and Middlebury .flo flow.
#include <cstdint>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "io/image.h"

namespace pup::io {

struct FrameOptions {
  int size = 0;                 // working size S; 0: the frames' own (after squaring)
  std::string masks_dir;        // optional folder of masks (same count, sorted by name)
  double white_threshold = 0.95;  // reference keying: background where every RGB channel > this
  int64_t max_frames = 2000;
};

struct VideoFrames {
  Tensor rgb;   // [T, S, S, 3] f32 in [0, 1], composited over white
  Tensor mask;  // [T, S, S] f32 in {0, 1}
  std::vector<std::string> files;
  std::string mask_source;      // "masks", "alpha" or "white"
  // RGBA frames are composited over white, except frames whose fully transparent pixels are all
  // white: their RGB is already over white (renders like the reference clips) and is used as is,
  // so antialiased edges are not lightened twice. True when any frame was taken that way.
  bool already_over_white = false;
  int source_width = 0, source_height = 0;
  // Frames that are not square are padded (white, centred) to a square before resizing; the
  // offset and scale map working pixels back to source pixels: src = work * scale - pad.
  double scale = 1, pad_x = 0, pad_y = 0;
};

// Throws pup::Error naming the folder or the file: no images, frames that change size, a mask
// count that does not match, an unreadable file.
VideoFrames read_frames(const std::string& dir, const FrameOptions& opts = {});

// In-memory frames (any channel count, all one size) and optional masks (one per frame, same size)
// turned into working-size tensors exactly as read_frames does with files; `names` (optional, one
// per frame) go into errors and VideoFrames::files.
VideoFrames frames_from_images(const std::vector<Image>& frames, const std::vector<Image>& masks,
                               const FrameOptions& opts, const std::vector<std::string>& names = {});

// NumPy .npy (format 1.0/2.0/3.0, little-endian f4/f8/i4/i8/u1/b1, C order) into a tensor of the
// matching dtype (f4 -> F32, f8 -> F64, i4/i8 -> I64, u1/b1 -> U8 or the closest dtype we have).
// As built: b1 -> Bool, i1/i2 -> I64, f2 -> F16; '>' (big-endian) multi-byte dtypes are refused.
// write_npy writes each dtype as itself (I32 as <i4, Bool as |b1), BF16 widened to <f4 (NumPy has
// no bfloat16), format 1.0 (2.0 only for headers over 64 KiB).
Tensor read_npy(const std::string& path);
void write_npy(const std::string& path, const Tensor& t, const std::vector<std::string>& inputs = {});

// Middlebury .flo: [H, W, 2] f32 (u, v) pixels.
Tensor read_flo(const std::string& path);
void write_flo(const std::string& path, const Tensor& flow, const std::vector<std::string>& inputs = {});

}  // namespace pup::io
