#pragma once
// The one loop every element-moving op shares: walk an output shape while N operands advance by
// their own strides. Dimensions that can be merged are merged, so a contiguous operand runs as one
// long row with stride 1 and the compiler vectorises the row body.
#include <algorithm>
#include <array>
#include <cstdint>
#include <vector>

#include "core/tensor.h"

namespace pup {

// Strides of `x` read as if broadcast to `out` (0 on broadcast axes). Shapes must be compatible.
Shape broadcast_strides(const Tensor& x, const Shape& out);

template <size_t N>
struct StridedRows {
  Shape shape;                        // coalesced; last axis is the row
  std::array<Shape, N> strides;       // per operand, coalesced
  int64_t rows = 1, row_len = 1;

  StridedRows(const Shape& s, const std::array<Shape, N>& st) {
    // Drop size-1 axes, then merge neighbours whose strides chain for every operand.
    for (size_t d = 0; d < s.size(); ++d) {
      if (s[d] == 1) continue;
      bool merge = !shape.empty();
      for (size_t k = 0; k < N && merge; ++k)
        merge = strides[k].back() == st[k][d] * s[d];
      if (merge) {
        shape.back() *= s[d];
        for (size_t k = 0; k < N; ++k) strides[k].back() = st[k][d];
      } else {
        shape.push_back(s[d]);
        for (size_t k = 0; k < N; ++k) strides[k].push_back(st[k][d]);
      }
    }
    if (shape.empty()) {
      shape.push_back(1);
      for (size_t k = 0; k < N; ++k) strides[k].push_back(0);
    }
    row_len = shape.back();
    for (size_t d = 0; d + 1 < shape.size(); ++d) rows *= shape[d];
  }

  // Element offsets of the first element of row r, per operand.
  std::array<int64_t, N> row_offsets(int64_t r) const {
    std::array<int64_t, N> off{};
    for (int64_t d = int64_t(shape.size()) - 2; d >= 0; --d) {
      int64_t i = r % shape[d];
      r /= shape[d];
      for (size_t k = 0; k < N; ++k) off[k] += i * strides[k][d];
    }
    return off;
  }
  std::array<int64_t, N> inner() const {
    std::array<int64_t, N> in{};
    for (size_t k = 0; k < N; ++k) in[k] = strides[k].back();
    return in;
  }
};

// Calls row(len, offsets, inner_strides) for every row; parallel over rows when the work is large.
// Rows write disjoint outputs, so the result does not depend on the thread count.
template <size_t N, class Row>
void for_each_row(const Shape& shape, const std::array<Shape, N>& strides, Row&& row) {
  StridedRows<N> p(shape, strides);
  auto in = p.inner();
  int64_t total = p.rows * p.row_len;
  constexpr int64_t kPar = 1 << 15;
  if (total >= kPar && p.rows > 1) {
#pragma omp parallel for schedule(static)
    for (int64_t r = 0; r < p.rows; ++r) row(p.row_len, p.row_offsets(r), in);
  } else if (total >= kPar) {  // one long row: split it into chunks
    const int64_t chunk = 1 << 14, n = (p.row_len + chunk - 1) / chunk;
#pragma omp parallel for schedule(static)
    for (int64_t c = 0; c < n; ++c) {
      std::array<int64_t, N> off{};
      for (size_t k = 0; k < N; ++k) off[k] = c * chunk * in[k];
      row(std::min(chunk, p.row_len - c * chunk), off, in);
    }
  } else {
    for (int64_t r = 0; r < p.rows; ++r) row(p.row_len, p.row_offsets(r), in);
  }
}

}  // namespace pup
