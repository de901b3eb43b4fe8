#pragma once
// Seeded random numbers that are the same on every run and for every thread count: element i of a
// draw is a pure function of (seed, stream position + i), a counter-based scheme, so a fill can be
// split across threads without changing a bit.
#include <cstdint>

#include "core/tensor.h"

namespace pup {

class Generator {
 public:
  explicit Generator(uint64_t seed = 0) : seed_(seed) {}
  uint64_t seed() const { return seed_; }
  // Reserves `n` positions of the stream and returns the first.
  uint64_t advance(uint64_t n) {
    uint64_t p = pos_;
    pos_ += n;
    return p;
  }
  // 64 random bits for stream position `i`.
  uint64_t bits(uint64_t i) const;
  double uniform01(uint64_t i) const;  // in [0, 1)
  uint64_t next_u64() { return bits(advance(1)); }

 private:
  uint64_t seed_;
  uint64_t pos_ = 0;
};

Tensor uniform(const Shape& shape, double lo, double hi, Generator& gen, DType t = DType::F32);
Tensor normal(const Shape& shape, double mean, double stddev, Generator& gen, DType t = DType::F32);
Tensor randperm(int64_t n, Generator& gen);  // i64

}  // namespace pup
