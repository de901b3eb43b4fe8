#include "nn/layers.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "core/autograd.h"
#include "core/kernels/gemm.h"
#include "core/ops/linalg.h"
#include "core/ops/nn.h"
#include "core/ops/view.h"

namespace pup::nn {

namespace {

uintptr_t page_size() {
  static const uintptr_t p = uintptr_t(::sysconf(_SC_PAGESIZE));
  return p;
}

// Whether MADV_DONTNEED on the pages [b, e) keeps what they read: every resident page must be a
// file page (a private copy made by a write would revert to the file, an anonymous heap page to
// zeros) and none swapped out. Pages never touched read the same before and after. False when
// /proc/self/pagemap cannot tell.
bool pages_droppable(uintptr_t b, uintptr_t e) {
  int fd = ::open("/proc/self/pagemap", O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  const uintptr_t ps = page_size();
  std::vector<uint64_t> buf(4096);
  bool ok = true;
  for (uintptr_t pg = b / ps, end = e / ps; ok && pg < end;) {
    size_t k = size_t(std::min<uintptr_t>(end - pg, buf.size()));
    ssize_t got = ::pread(fd, buf.data(), k * 8, off_t(pg * 8));
    if (got != ssize_t(k * 8)) {
      ok = false;
      break;
    }
    for (size_t i = 0; i < k && ok; ++i) {
      const uint64_t v = buf[i];
      const bool present = v >> 63 & 1, swapped = v >> 62 & 1, file = v >> 61 & 1;
      ok = !swapped && (!present || file);
    }
    pg += k;
  }
  ::close(fd);
  return ok;
}

// The f32 rows copied to an unlinked file and mapped back privately: the values stay readable
// while the process holds none of their pages (they sit in the page cache, reclaimable). Null
// when no spill file can be made; the caller then keeps the weight in memory.
std::shared_ptr<Storage> spill_to_file(const void* src, size_t nbytes) {
  const char* dir = std::getenv("PUP_SPILL_DIR");
  if (!dir || !*dir) dir = std::getenv("TMPDIR");
  if (!dir || !*dir) dir = "/tmp";
  std::string path = std::string(dir) + "/pup-weight-XXXXXX";
  int fd = ::mkstemp(path.data());
  if (fd < 0) return nullptr;
  ::unlink(path.c_str());
  const auto* p = static_cast<const uint8_t*>(src);
  for (size_t done = 0; done < nbytes;) {
    ssize_t w = ::write(fd, p + done, nbytes - done);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) {
      ::close(fd);
      return nullptr;
    }
    done += size_t(w);
  }
  void* m = ::mmap(nullptr, nbytes, PROT_READ | PROT_WRITE, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (m == MAP_FAILED) return nullptr;
  auto st = std::make_shared<Storage>();
  st->data = m;
  st->nbytes = nbytes;
  st->owner = std::shared_ptr<void>(m, [nbytes](void* q) { ::munmap(q, nbytes); });
  return st;
}

}  // namespace

void Linear::declare(const ParamScope& s, int64_t in_features, int64_t out_features, bool with_bias) {
  in = in_features;
  out = out_features;
  s.param("weight", &weight, {out, in});
  if (with_bias) s.param("bias", &bias, {out});
  // Declared layers never move (module.h), so the hook may keep `this`.
  s.precision_hook([this](Precision p, const PrecisionOptions& opts) {
    const auto& st = weight.strides();
    // Shape-only placeholders (stride 0) and re-typed (f64) weights stay as they are.
    if (!weight.defined() || weight.dtype() != DType::F32 || weight.dim() != 2 ||
        std::find(st.begin(), st.end(), 0) != st.end())
      return false;
    set_precision(p, opts);
    return true;
  });
}

const kernels::LowpWeight* Linear::packed() const {
  if (!packed_ || !weight.defined() || weight.raw_data() != packed_src_) return nullptr;
  return packed_.get();
}

Precision Linear::precision() const { return packed() ? prec_ : Precision::F32; }

void Linear::set_precision(Precision p) { set_precision(p, PrecisionOptions{}); }

void Linear::set_precision(Precision p, const PrecisionOptions& opts) {
  packed_.reset();
  packed_src_ = nullptr;
  prec_ = Precision::F32;
  released_ = false;
  if (p == Precision::F32) return;
  PUP_CHECK(weight.defined() && weight.dim() == 2 && weight.dtype() == DType::F32, "Linear::set_precision",
            "weight: got ", weight.defined() ? weight.str() : std::string("undefined"), ", expected f32 [out, in]");
  Tensor w = weight.contiguous();
  const kernels::WeightFormat f = p == Precision::BF16 ? kernels::WeightFormat::BF16 : kernels::WeightFormat::INT8;
  packed_ = std::make_shared<const kernels::LowpWeight>(f, w.data<float>(), w.size(0), w.size(1), w.size(1));
  packed_src_ = weight.raw_data();
  prec_ = p;
  if (!opts.release_f32 || weight.requires_grad() || weight.numel() == 0) return;

  // Interior pages only: the first and last may hold a neighbouring tensor's bytes.
  const uintptr_t ps = page_size();
  auto drop = [ps](const void* data, size_t n) {
    const uintptr_t a = reinterpret_cast<uintptr_t>(data);
    const uintptr_t b = (a + ps - 1) / ps * ps, e = (a + n) / ps * ps;
    if (e <= b) return true;
    if (!pages_droppable(b, e)) return false;
    return ::madvise(reinterpret_cast<void*>(b), e - b, MADV_DONTNEED) == 0;
  };
  const size_t nbytes = size_t(weight.numel()) * sizeof(float);
  if (weight.is_contiguous() && drop(weight.raw_data(), nbytes)) {
    released_ = true;
    return;
  }
  std::shared_ptr<Storage> st = spill_to_file(w.data<float>(), nbytes);
  if (!st) return;  // no spill file: the weight stays resident, still correct
  auto impl = std::make_shared<TensorImpl>();
  impl->storage = std::move(st);
  impl->dtype = DType::F32;
  impl->shape = weight.shape();
  impl->strides = contiguous_strides(impl->shape);
  weight = Tensor(impl);
  packed_src_ = weight.raw_data();
  released_ = true;
}

void Linear::apply(const float* x, int64_t m, float* y) const {
  const int64_t o = weight.size(0), i = weight.size(1);
  float beta = 0.f;
  if (bias.defined()) {
    Tensor b = bias.contiguous();
    for (int64_t r = 0; r < m; ++r) std::memcpy(y + r * o, b.data<float>(), size_t(o) * sizeof(float));
    beta = 1.f;
  }
  if (const kernels::LowpWeight* pw = packed()) return kernels::gemm_lowp(m, x, i, *pw, beta, y, o);
  Tensor w = weight.contiguous();
  kernels::gemm(false, true, m, o, i, 1.f, x, i, w.data<float>(), i, beta, y, o);
}

Tensor Linear::operator()(const Tensor& x) const {
  if (!packed() || !x.defined() || x.dtype() != DType::F32) return linear(x, weight, bias);
  if (needs_grad({x, weight}) || (bias.defined() && needs_grad({bias}))) return linear(x, weight, bias);
  PUP_CHECK(x.dim() >= 1 && x.shape().back() == weight.size(1), "linear", "input features: got ",
            shape_str(x.shape()), ", expected last axis ", weight.size(1));
  Shape os = x.shape();
  os.back() = weight.size(0);
  Tensor x2 = reshape(x, {-1, weight.size(1)}).contiguous();
  Tensor y = empty({x2.size(0), weight.size(0)}, DType::F32);
  apply(x2.data<float>(), x2.size(0), y.data<float>());
  return reshape(y, os);
}

int64_t set_precision(const ParamRegistry& reg, Precision p) { return set_precision(reg, p, PrecisionOptions{}); }

int64_t set_precision(const ParamRegistry& reg, Precision p, const PrecisionOptions& opts) {
  int64_t n = 0;
  for (const auto& hook : reg.precision_hooks()) n += hook(p) ? 1 : 0;
  for (const auto& hook : reg.precision_option_hooks()) n += hook(p, opts) ? 1 : 0;
  return n;
}

void LayerNorm::declare(const ParamScope& s, int64_t features, double epsilon, bool affine) {
  dim = features;
  eps = epsilon;
  if (affine) {
    s.param("weight", &weight, {dim});
    s.param("bias", &bias, {dim});
    weight = ones({dim});
  }
}

Tensor LayerNorm::operator()(const Tensor& x) const { return layer_norm(x, {dim}, weight, bias, eps); }

void Embedding::declare(const ParamScope& s, int64_t rows, int64_t dim) {
  s.param("weight", &weight, {rows, dim});
}

Tensor Embedding::operator()(const Tensor& ids) const { return embedding(weight, ids); }

}  // namespace pup::nn
