#pragma once
// Indexing and shape-combining ops with PyTorch semantics. Ops that only move elements accept
// every dtype; arithmetic ones (scatter_add, index_add, cumsum, scatter_mean) need numeric
// dtypes. All of them are differentiable for f32/f64 inputs. Index tensors are i64 (index_select
// also takes i32), never negative, and an index outside its axis throws naming the op, the index
// and the axis size, before anything is written.
#include <utility>
#include <vector>

#include "core/tensor.h"

namespace pup {

// torch.cat: equal dtypes and equal shapes except along `dim`; 1-D empty tensors ([0]) are
// skipped as PyTorch does for legacy reasons.
Tensor concat(const std::vector<Tensor>& xs, int64_t dim = 0);
// torch.stack: equal shapes, a new axis at `dim` (in [-(ndim+1), ndim]).
Tensor stack(const std::vector<Tensor>& xs, int64_t dim = 0);

// Views of consecutive pieces along `dim`. torch.split with an int: pieces of `split_size`, the
// last one shorter. Beware that split(x, {n}) picks this overload (a braced single int).
std::vector<Tensor> split(const Tensor& x, int64_t split_size, int64_t dim = 0);
// torch.split with a list: the sizes must add up to the axis length.
std::vector<Tensor> split(const Tensor& x, const std::vector<int64_t>& sizes, int64_t dim = 0);
// torch.chunk: pieces of ceil(size / chunks), so fewer than `chunks` pieces may come back.
std::vector<Tensor> chunk(const Tensor& x, int64_t chunks, int64_t dim = 0);
// torch.unbind: the slices along `dim`, each without that axis.
std::vector<Tensor> unbind(const Tensor& x, int64_t dim = 0);

// torch.nn.functional.pad. `pads` holds (before, after) pairs starting from the last axis;
// negative amounts crop. Reflect needs each pad < size, circular needs pad <= size, replicate a
// non-empty axis. Non-constant modes work on any axes, not only PyTorch's trailing 1-3.
enum class PadMode { Constant, Reflect, Replicate, Circular };
Tensor pad(const Tensor& x, const std::vector<int64_t>& pads, PadMode mode = PadMode::Constant,
           double value = 0);
Tensor pad(const Tensor& x, const std::vector<int64_t>& pads, double value);

// torch.gather: out[i][j][k] = x[i][index[i][j][k]][k] for dim 1. index has x's rank and is no
// larger than x on the other axes; the result has index's shape.
Tensor gather(const Tensor& x, int64_t dim, const Tensor& index);
// torch.index_select with a 1-D index.
Tensor index_select(const Tensor& x, int64_t dim, const Tensor& index);
// Out-of-place torch.scatter_add: base with src[i][j][k] added at [i][index[i][j][k]][k] for
// dim 1. index has src's rank and is no larger than src (and than base off `dim`).
Tensor scatter_add(const Tensor& base, int64_t dim, const Tensor& index, const Tensor& src);
// Out-of-place torch.index_add: base with src's slice k added at base's slice index[k].
Tensor index_add(const Tensor& base, int64_t dim, const Tensor& index, const Tensor& src);
// torch_scatter.scatter_mean along axis 0: src [N, C...], index [N] -> [dim_size, C...], the mean
// of the rows sent to each slot, 0 for slots nobody hits. dim_size < 0 means max(index) + 1.
// f32/f64 only.
Tensor scatter_mean(const Tensor& src, const Tensor& index, int64_t dim_size = -1);

// torch.sort(stable=True): ties keep their input order in both directions; NaN sorts above
// every number. Returns (values, i64 indices); values are differentiable.
std::pair<Tensor, Tensor> sort(const Tensor& x, int64_t dim = -1, bool descending = false);
Tensor argsort(const Tensor& x, int64_t dim = -1, bool descending = false);
// torch.topk with k in [0, size]. Ties go to the lower index. With sorted = false the k picks
// come back in index order (PyTorch leaves that order unspecified).
std::pair<Tensor, Tensor> topk(const Tensor& x, int64_t k, int64_t dim = -1, bool largest = true,
                               bool sorted = true);

// torch.Tensor.repeat: reps.size() >= x.dim(), extra reps add leading axes.
Tensor repeat(const Tensor& x, const std::vector<int64_t>& reps);
// torch.tile: like repeat, but a short reps is padded with leading 1s.
Tensor tile(const Tensor& x, const std::vector<int64_t>& reps);
// torch.flip: a reversed copy along each axis of `dims`.
Tensor flip(const Tensor& x, const std::vector<int64_t>& dims);
// torch.cumsum: floats keep their dtype (accumulated in double, as PyTorch's CPU kernel does),
// integer and bool inputs give i64.
Tensor cumsum(const Tensor& x, int64_t dim);

}  // namespace pup
