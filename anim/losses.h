#pragma once
// The data terms of the animation optimiser (spec 5.4), each one fused node over whole videos
// (T x S x S images are far too large for chains of small ops). Reductions run over fixed chunks
// summed in order, so values do not depend on the thread count. All are differentiable in their
// first (rendered / predicted) inputs; targets, masks and visibilities are constants.
#include <cstdint>

#include "anim/camera.h"
#include "core/tensor.h"

namespace pup::anim {

// mean(BCE(alpha, target)) as torch.nn.functional.binary_cross_entropy: each log clamped at
// >= -100. The backward is torch's (alpha - target) / max((1 - alpha) alpha, 1e-12), except where
// alpha is exactly 0 or 1: there torch's sigmoid backward upstream is exactly 0, while our
// renderer recomputes the sigmoid derivative in double, so we return 0 to keep the chain's value.
Tensor mask_bce(const Tensor& alpha, const Tensor& target);

// sum_{t,p,c} (M (rgb - target))^2 / (3 sum M) for rgb, target [T, H, W, 3], mask [T, H, W]
// (0 when the mask is empty).
Tensor masked_rgb_loss(const Tensor& rgb, const Tensor& target, const Tensor& mask);

// torch.quantile's linear interpolation over the valid (finite, > 1e-8, != -1) values of d;
// {0, 0} when none are valid.
struct DepthRange {
  double lo = 0, hi = 0;
};
DepthRange depth_range(const Tensor& d, double q_lo = 0.01, double q_hi = 0.99);

// Rendered zbuf and mono depth [T, H, W], normalised with their frame-0 ranges (x - lo) / (hi - lo),
// the mono one inverted (1 - .) because mono nets give inverse-depth-like values; pixels kept when
// mask > 0.5, both raw values are valid and both normalised values lie in [0, 1]. Sum of squared
// differences / count (0 when nothing is kept).
Tensor depth_loss(const Tensor& zbuf, const Tensor& mono, const Tensor& mask, const DepthRange& zr,
                  const DepthRange& mr);

// Flow of the rendered mesh against flow_gt [T-1, H, W, 2] (pixels, frame t -> t+1): at each
// pixel of frame t the barycentric mix, over the face visible there (pix_to_face [T, H, W], bary
// [T, H, W, 3]), of the vertex motion screen[t+1] - screen[t] (screen [T, V, 2] pixels; 0 on the
// background). Charbonnier sqrt(|(pred - gt) M_{t+1}|^2 + 1e-6) summed over every pixel of frames
// 0..T-2, divided by sum(M_1..M_{T-1}). Differentiable in screen and bary.
Tensor flow_loss(const Tensor& screen, const Tensor& faces, const Tensor& pix_to_face, const Tensor& bary,
                 const Tensor& flow_gt, const Tensor& mask);

// Reprojection of predicted points [T, N, 2] against tracks [T, N, 2] (pixels): per frame
// sum_n w ||d||^2 / sum_n w, mean over frames; w [N] (visibility) or [T, N] (visibility x track
// confidence). A frame with no weight contributes 0. Composed of core ops.
Tensor reprojection_loss(const Tensor& pred, const Tensor& tracks, const Tensor& weight);

// Not in the reference: how far the points [T, N, 3] (world) drift along the camera's view axis,
// relative to frame 0. With z_t the mean camera-space Z of frame t's points, the mean over frames
// 1..T-1 of (z_t / z_0 - 1)^2. A silhouette barely changes when the whole body slides along the
// view ray (only its scale does, by z_0 / z_t), so masks and 2D tracks leave that direction
// almost free; the ratio is what the image scale sees, so the term is independent of the camera
// distance. Composed of core ops; 0 for T = 1.
Tensor view_depth_drift(const Camera& cam, const Tensor& points);

}  // namespace pup::anim
