#pragma once
// Neural-network ops with PyTorch semantics (torch.nn.functional of the same name). Each is one
// fused node: the forward runs over contiguous rows and the backward is closed-form, so a
// transformer layer costs a handful of nodes, not dozens. f32 and f64; statistics and sums are
// accumulated in double whatever the element type.
#include "core/tensor.h"

namespace pup {

enum class Reduction { None, Mean, Sum };

// Numerically stable (the row maximum is subtracted). A row of only -inf gives NaN, as in PyTorch.
Tensor softmax(const Tensor& x, int64_t dim);
Tensor log_softmax(const Tensor& x, int64_t dim);

// Normalises over the last normalized_shape.size() axes, which must equal normalized_shape; the
// variance is the biased one (divide by the count). weight/bias, if given, have normalized_shape.
Tensor layer_norm(const Tensor& x, const Shape& normalized_shape, const Tensor& weight = Tensor(),
                  const Tensor& bias = Tensor(), double eps = 1e-5);

// x is [N, C, *] with any number of spatial axes (none included for group_norm). Statistics per
// sample over C/groups channels and all spatial positions; weight/bias are per channel [C].
Tensor group_norm(const Tensor& x, int64_t groups, const Tensor& weight = Tensor(),
                  const Tensor& bias = Tensor(), double eps = 1e-5);
// group_norm with one group per channel: F.instance_norm without running statistics.
Tensor instance_norm(const Tensor& x, const Tensor& weight = Tensor(),
                     const Tensor& bias = Tensor(), double eps = 1e-5);

// Rows of weight [V, D] picked by integer indices (i64 or i32, any shape) -> [indices..., D].
// The gradient is scattered (summed on repeats) into the picked rows of weight.
Tensor embedding(const Tensor& weight, const Tensor& indices);

// logits [C], [N, C] or [N, C, d...] with the classes on axis 1 (axis 0 for 1-D logits). target:
// (a) i64 class indices shaped like logits without the class axis; samples whose target equals
//     ignore_index add nothing, and Mean divides by the number of the others (NaN if none);
// (b) probabilities of the logits' shape and dtype (soft targets, differentiable too); Mean
//     divides by the number of samples (numel / C). ignore_index does not apply.
// label_smoothing e mixes the target with the uniform distribution: (1 - e) target + e / C.
// Reduction::None returns one loss per sample, shaped like logits without the class axis.
Tensor cross_entropy(const Tensor& logits, const Tensor& target,
                     Reduction reduction = Reduction::Mean, int64_t ignore_index = -100,
                     double label_smoothing = 0.0);

// -(t log p + (1 - t) log(1 - p)) with each log clamped to >= -100, so p = 0 or 1 stays finite.
// p must lie in [0, 1] (an error otherwise) and target has p's shape. The gradient is PyTorch's
// (p - t) / max(p (1 - p), 1e-12), not the derivative of the clamped form.
Tensor binary_cross_entropy(const Tensor& p, const Tensor& target,
                            Reduction reduction = Reduction::Mean);

// Charbonnier penalty in the squared form: sqrt(x^2 + eps) element-wise, so eps = 1e-6 means a
// floor of 1e-3 at x = 0 (each masked-out pixel of the flow loss adds exactly that).
Tensor charbonnier(const Tensor& x, double eps = 1e-6);
// The vector form the animation flow loss uses: sqrt(|x|^2 + eps) with |x| the 2-norm along
// `dim`. Unlike charbonnier(norm(x)) its gradient x / y stays finite at x = 0.
Tensor charbonnier_norm(const Tensor& x, int64_t dim, double eps = 1e-6, bool keepdim = false);

}  // namespace pup
