#pragma once
// Element types. f32 is the compute type, f64 exists for gradient checks, bf16/f16 are storage
// types converted on use. Mixing dtypes in an op is an error, never a silent promotion.
#include <cstdint>
#include <cstring>
#include <string>

namespace pup {

enum class DType : uint8_t { F32, F64, BF16, F16, I32, I64, U8, Bool };

size_t dtype_size(DType t);
const char* dtype_name(DType t);  // "f32", "i64", ...
bool is_floating(DType t);        // f32/f64/bf16/f16
bool is_compute_float(DType t);   // f32/f64: the types arithmetic runs in

template <class T> struct dtype_of;
template <> struct dtype_of<float> { static constexpr DType value = DType::F32; };
template <> struct dtype_of<double> { static constexpr DType value = DType::F64; };
template <> struct dtype_of<int32_t> { static constexpr DType value = DType::I32; };
template <> struct dtype_of<int64_t> { static constexpr DType value = DType::I64; };
template <> struct dtype_of<uint8_t> { static constexpr DType value = DType::U8; };
template <> struct dtype_of<bool> { static constexpr DType value = DType::Bool; };

// bf16: the top 16 bits of an IEEE f32; rounding to nearest even, NaN kept quiet.
inline float bf16_to_f32(uint16_t h) {
  uint32_t u = uint32_t(h) << 16;
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}
inline uint16_t f32_to_bf16(float f) {
  uint32_t u;
  std::memcpy(&u, &f, 4);
  if ((u & 0x7fffffffu) > 0x7f800000u) return uint16_t((u >> 16) | 0x40);
  u += 0x7fffu + ((u >> 16) & 1u);
  return uint16_t(u >> 16);
}
float f16_to_f32(uint16_t h);
uint16_t f32_to_f16(float f);  // round to nearest even, overflow to inf (as torch .half())

}  // namespace pup
