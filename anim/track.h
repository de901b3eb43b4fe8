#pragma once
// Point tracking through a video when no external tracks (CoTracker .npy) are given: a pyramidal
// Lucas-Kanade tracker (Bouguet's formulation: iterative LK per level, coarse to fine, window
// gradients from Scharr derivatives), chained frame to frame, with a forward-backward check that
// marks points lost. The reference seeds CoTracker3 at the projected frame-0 joints and visible
// vertices; we seed this tracker the same way.
#include <cstdint>

#include "core/tensor.h"

namespace pup::anim {

struct TrackOptions {
  int levels = 4;                 // pyramid levels (each halves the size)
  int window = 21;                // odd window side in pixels at every level
  int max_iters = 30;
  double epsilon = 0.01;          // stop when the update is below this many pixels
  double min_eigen = 1e-4;        // smaller normalised eigenvalue: untrackable (flat) window
  double fb_threshold = 1.5;      // forward-backward error in pixels above which a point is lost
  double max_residual = 0.2;      // mean |I - J| (grey in [0, 1]) over the window above which lost
};

struct Tracks {
  Tensor points;  // [T, N, 2] f32 pixels (u right, v down); lost points keep their last position
  Tensor valid;   // [T, N] f32 1 while tracked, 0 from the frame it was lost
};

// [T, H, W] grey in [0, 1] from [T, H, W, 3] RGB (Rec. 601 luma).
Tensor to_gray(const Tensor& rgb);

// Tracks points0 [N, 2] (pixels in frame 0) through gray [T, H, W]. Deterministic for any
// thread count (points are independent).
Tracks track_points(const Tensor& gray, const Tensor& points0, const TrackOptions& opts = {});
// Same, with foreground masks [T, H, W] (values in [0, 1], e.g. VideoFrames::mask): each frame's
// mask weights its own template window, so background pixels next to a moving silhouette do not
// hold the point back. On the reference clips this makes the surviving tracks more accurate
// (Fox_Walk vertices 1.4 vs 1.8 px) but fewer of them survive (28% vs 39% of point-frames).
Tracks track_points(const Tensor& gray, const Tensor& points0, const TrackOptions& opts, const Tensor& masks);

}  // namespace pup::anim
