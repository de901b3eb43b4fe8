#include "core/kv_cache.h"

#include <algorithm>

#include "core/dispatch.h"
#include "core/ops/attention.h"
#include "core/ops/view.h"

namespace pup {

namespace {

// dst[b,h,t,:] = src[b,h,t,:] for a [B,H,T,W] source of any strides into contiguous-row storage.
template <class T>
void copy_rows(const Tensor& dst, const Tensor& src) {
  T* d = static_cast<T*>(dst.raw_data());
  const T* s = static_cast<const T*>(src.raw_data());
  const Shape& sh = src.shape();
  const Shape& ss = src.strides();
  const Shape& ds = dst.strides();
  for (int64_t b = 0; b < sh[0]; ++b)
    for (int64_t h = 0; h < sh[1]; ++h)
      for (int64_t t = 0; t < sh[2]; ++t) {
        T* dr = d + b * ds[0] + h * ds[1] + t * ds[2];
        const T* sr = s + b * ss[0] + h * ss[1] + t * ss[2];
        for (int64_t i = 0; i < sh[3]; ++i) dr[i] = sr[i * ss[3]];
      }
}

}  // namespace

KVCache::KVCache(int64_t layers, int64_t batch, int64_t heads, int64_t max_len, int64_t head_dim,
                 DType dtype, int64_t value_dim)
    : B_(batch), H_(heads), max_len_(max_len), D_(head_dim), Dv_(value_dim < 0 ? head_dim : value_dim),
      dtype_(dtype), len_(size_t(std::max<int64_t>(layers, 0)), 0) {
  PUP_CHECK(layers > 0 && batch > 0 && heads > 0 && max_len > 0 && head_dim > 0, "KVCache",
            "sizes: got layers ", layers, ", batch ", batch, ", heads ", heads, ", max_len ", max_len,
            ", head_dim ", head_dim, ", expected all > 0");
  PUP_CHECK(is_compute_float(dtype), "KVCache", "dtype: got ", dtype_name(dtype), ", expected f32 or f64");
  k_ = zeros({layers, B_, H_, max_len_, D_}, dtype_);
  v_ = zeros({layers, B_, H_, max_len_, Dv_}, dtype_);
}

int64_t KVCache::check_layer(int64_t layer, const char* where) const {
  PUP_CHECK(layer >= 0 && layer < layers(), where, "layer: got ", layer, ", expected in [0, ", layers(), ")");
  return layer;
}

void KVCache::append(int64_t layer, const Tensor& k_new, const Tensor& v_new) {
  const char* where = "KVCache::append";
  check_layer(layer, where);
  PUP_CHECK(k_new.defined() && v_new.defined(), where, "undefined keys or values");
  PUP_CHECK(k_new.dtype() == dtype_ && v_new.dtype() == dtype_, where, "dtype: got ",
            dtype_name(k_new.dtype()), " and ", dtype_name(v_new.dtype()), ", expected ", dtype_name(dtype_));
  PUP_CHECK(k_new.dim() == 4 && k_new.size(0) == B_ && k_new.size(1) == H_ && k_new.size(3) == D_, where,
            "keys shape: got ", shape_str(k_new.shape()), ", expected [", B_, ", ", H_, ", T, ", D_, "]");
  int64_t T = k_new.size(2);
  PUP_CHECK(v_new.dim() == 4 && v_new.size(0) == B_ && v_new.size(1) == H_ && v_new.size(2) == T &&
                v_new.size(3) == Dv_,
            where, "values shape: got ", shape_str(v_new.shape()), ", expected [", B_, ", ", H_, ", ", T,
            ", ", Dv_, "]");
  int64_t len = len_[size_t(layer)];
  PUP_CHECK(len + T <= max_len_, where, "overflow: got ", len, " cached + ", T, " new positions, expected <= max_len ",
            max_len_);
  dispatch_bytes(dtype_, [&](auto tag) {
    using E = decltype(tag);
    copy_rows<E>(narrow(select(k_, 0, layer), 2, len, T), k_new);
    copy_rows<E>(narrow(select(v_, 0, layer), 2, len, T), v_new);
    return 0;
  });
  len_[size_t(layer)] = len + T;
}

Tensor KVCache::keys(int64_t layer) const {
  check_layer(layer, "KVCache::keys");
  return narrow(select(k_, 0, layer), 2, 0, len_[size_t(layer)]);
}

Tensor KVCache::values(int64_t layer) const {
  check_layer(layer, "KVCache::values");
  return narrow(select(v_, 0, layer), 2, 0, len_[size_t(layer)]);
}

Tensor KVCache::attend(int64_t layer, const Tensor& q_new, const Tensor& key_mask, const Tensor& bias) const {
  const char* where = "KVCache::attend";
  check_layer(layer, where);
  int64_t len = len_[size_t(layer)];
  PUP_CHECK(q_new.defined() && q_new.dim() == 4 && q_new.size(2) <= len, where, "queries: got ",
            q_new.defined() ? shape_str(q_new.shape()) : std::string("undefined"), " with ", len,
            " cached positions, expected [B,H,T,D] with T <= the cached length");
  Tensor km = key_mask;
  if (km.defined() && km.dim() == 2 && km.size(1) == max_len_ && len != max_len_) km = narrow(km, 1, 0, len);
  return attention(q_new, keys(layer), values(layer), bias, km, Tensor(), true);
}

void KVCache::reset() { std::fill(len_.begin(), len_.end(), 0); }

int64_t KVCache::length() const { return *std::min_element(len_.begin(), len_.end()); }

int64_t KVCache::length(int64_t layer) const {
  check_layer(layer, "KVCache::length");
  return len_[size_t(layer)];
}

}  // namespace pup
