#pragma once
// Resampling with torch.nn.functional semantics: grid_sample (2-D and 3-D) and interpolate
// (nearest, nearest-exact, linear/bilinear/trilinear). Differentiable (first order) in f32/f64;
// grid_sample also with respect to the grid.
#include <vector>

#include "core/tensor.h"

namespace pup {

// Bilinear means trilinear on 5-D input, as in torch.
enum class GridSampleMode { Bilinear, Nearest };
enum class GridPadding { Zeros, Border, Reflection };

// input [N, C, H, W] with grid [N, Ho, Wo, 2], or input [N, C, D, H, W] with grid
// [N, Do, Ho, Wo, 3]. Grid coordinates are in [-1, 1] and ordered x, y(, z), reading W, H(, D).
// align_corners=true puts -1 and 1 on the centres of the corner pixels, false on their outer
// edges. Nearest rounds half to even (std::nearbyint) and has zero gradient w.r.t. the grid.
Tensor grid_sample(const Tensor& input, const Tensor& grid,
                   GridSampleMode mode = GridSampleMode::Bilinear,
                   GridPadding padding = GridPadding::Zeros, bool align_corners = false);

// Linear is linear / bilinear / trilinear for 3-D / 4-D / 5-D input ([N, C, spatial...]).
enum class InterpMode { Nearest, NearestExact, Linear };

// Resample to an explicit spatial `size` (one value per spatial axis, or one for all).
// align_corners is only valid with Linear (torch raises otherwise).
Tensor interpolate(const Tensor& x, const Shape& size, InterpMode mode = InterpMode::Nearest,
                   bool align_corners = false);
// Resample by `scale_factor` (per axis, or one for all): output size floor(in * scale), and the
// sampling ratio is 1/scale (not in/out), exactly as torch does without recompute_scale_factor.
Tensor interpolate_scale(const Tensor& x, const std::vector<double>& scale_factor,
                         InterpMode mode = InterpMode::Nearest, bool align_corners = false);
// Nearest upsampling by an integer factor on every spatial axis (nn.Upsample(scale_factor=f)).
Tensor upsample_nearest(const Tensor& x, int64_t factor);

}  // namespace pup
