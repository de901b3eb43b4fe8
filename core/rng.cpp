#include "core/rng.h"

#include <cmath>
#include <numeric>

#include "core/dispatch.h"

namespace pup {

namespace {
uint64_t splitmix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}
}  // namespace

uint64_t Generator::bits(uint64_t i) const { return splitmix64(splitmix64(seed_) ^ splitmix64(i + 0x632be59bd9b4e019ull)); }

double Generator::uniform01(uint64_t i) const { return double(bits(i) >> 11) * 0x1.0p-53; }

Tensor uniform(const Shape& shape, double lo, double hi, Generator& gen, DType t) {
  Tensor r = empty(shape, t);
  int64_t n = r.numel();
  uint64_t base = gen.advance(uint64_t(n));
  dispatch_float(t, "uniform", [&](auto tag) {
    using T = decltype(tag);
    T* p = r.data<T>();
#pragma omp parallel for schedule(static) if (n > (1 << 16))
    for (int64_t i = 0; i < n; ++i) p[i] = T(lo + (hi - lo) * gen.uniform01(base + uint64_t(i)));
    return 0;
  });
  return r;
}

Tensor normal(const Shape& shape, double mean, double stddev, Generator& gen, DType t) {
  Tensor r = empty(shape, t);
  int64_t n = r.numel();
  uint64_t base = gen.advance(2 * uint64_t(n));
  dispatch_float(t, "normal", [&](auto tag) {
    using T = decltype(tag);
    T* p = r.data<T>();
#pragma omp parallel for schedule(static) if (n > (1 << 16))
    for (int64_t i = 0; i < n; ++i) {
      // Box-Muller on two stream positions per element; 1 - u keeps the log finite.
      double u1 = 1.0 - gen.uniform01(base + 2 * uint64_t(i));
      double u2 = gen.uniform01(base + 2 * uint64_t(i) + 1);
      p[i] = T(mean + stddev * std::sqrt(-2.0 * std::log(u1)) * std::cos(2 * M_PI * u2));
    }
    return 0;
  });
  return r;
}

Tensor randperm(int64_t n, Generator& gen) {
  PUP_CHECK(n >= 0, "randperm", "size: got ", n, ", expected >= 0");
  Tensor r = empty({n}, DType::I64);
  int64_t* p = r.data<int64_t>();
  std::iota(p, p + n, int64_t(0));
  uint64_t base = gen.advance(uint64_t(n));
  for (int64_t i = n - 1; i > 0; --i) {  // Fisher-Yates
    int64_t j = int64_t(gen.bits(base + uint64_t(i)) % uint64_t(i + 1));
    std::swap(p[i], p[j]);
  }
  return r;
}

}  // namespace pup
