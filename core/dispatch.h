#pragma once
// Run a generic lambda with a value of the C++ type behind a runtime dtype. The lambda receives a
// default-constructed value of that type; use `using T = decltype(tag);`.
#include <cstdint>

#include "core/dtype.h"
#include "core/error.h"

namespace pup {

template <class F>
decltype(auto) dispatch_float(DType t, const char* where, F&& f) {
  switch (t) {
    case DType::F32: return f(float{});
    case DType::F64: return f(double{});
    default: break;
  }
  fail(where, str("dtype: got ", dtype_name(t), ", expected f32 or f64"));
}

// Arithmetic types: floats and the integer types we compute on.
template <class F>
decltype(auto) dispatch_arith(DType t, const char* where, F&& f) {
  switch (t) {
    case DType::F32: return f(float{});
    case DType::F64: return f(double{});
    case DType::I32: return f(int32_t{});
    case DType::I64: return f(int64_t{});
    case DType::U8: return f(uint8_t{});
    default: break;
  }
  fail(where, str("dtype: got ", dtype_name(t), ", expected f32, f64, i32, i64 or u8"));
}

// Every dtype, for ops that only move elements (bf16/f16 travel as uint16_t, bool as uint8_t).
template <class F>
decltype(auto) dispatch_bytes(DType t, F&& f) {
  switch (dtype_size(t)) {
    case 1: return f(uint8_t{});
    case 2: return f(uint16_t{});
    case 4: return f(uint32_t{});
    default: return f(uint64_t{});
  }
}

}  // namespace pup
