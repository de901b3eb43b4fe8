// Accessor decoding for the glTF reader: bounds first, then bytes.
#include <cstring>

#include "io/gltf_internal.h"

namespace pup::io::gltf {

void Access::check_view(int view, const std::string& what) const {
  if (view < 0 || size_t(view) >= g_.bufferViews.size())
    bad(what, ": bufferView index: got ", view, ", expected < ", g_.bufferViews.size());
  const tinygltf::BufferView& bv = g_.bufferViews[size_t(view)];
  if (bv.buffer < 0 || size_t(bv.buffer) >= g_.buffers.size())
    bad(what, ": bufferView ", view, " buffer index: got ", bv.buffer, ", expected < ", g_.buffers.size());
  uint64_t size = g_.buffers[size_t(bv.buffer)].data.size();
  if (uint64_t(bv.byteOffset) > size || uint64_t(bv.byteLength) > size - uint64_t(bv.byteOffset))
    bad(what, ": bufferView ", view, " range [", bv.byteOffset, ", ", uint64_t(bv.byteOffset) + bv.byteLength,
        ") lies past the end of buffer ", bv.buffer, " (", size, " bytes)");
}

Accessor Access::accessor(int index, const std::string& what, std::initializer_list<int> types) const {
  if (index < 0 || size_t(index) >= g_.accessors.size())
    bad(what, ": accessor index: got ", index, ", expected < ", g_.accessors.size());
  const tinygltf::Accessor& a = g_.accessors[size_t(index)];
  std::string w = str(what, " (accessor ", index, ")");
  auto type_name = [](int t) -> std::string {
    switch (t) {
      case TINYGLTF_TYPE_SCALAR: return "SCALAR";
      case TINYGLTF_TYPE_VEC2: return "VEC2";
      case TINYGLTF_TYPE_VEC3: return "VEC3";
      case TINYGLTF_TYPE_VEC4: return "VEC4";
      case TINYGLTF_TYPE_MAT2: return "MAT2";
      case TINYGLTF_TYPE_MAT3: return "MAT3";
      case TINYGLTF_TYPE_MAT4: return "MAT4";
    }
    return std::to_string(t);
  };
  bool type_ok = false;
  std::string allowed;
  for (int t : types) {
    type_ok |= a.type == t;
    allowed += (allowed.empty() ? "" : " or ") + type_name(t);
  }
  if (!type_ok) bad(w, ": type: got ", type_name(a.type), ", expected ", allowed);
  int ncomp = tinygltf::GetNumComponentsInType(uint32_t(a.type));
  int csize = tinygltf::GetComponentSizeInBytes(uint32_t(a.componentType));
  if (ncomp <= 0 || csize <= 0 || a.componentType == TINYGLTF_COMPONENT_TYPE_DOUBLE)
    bad(w, ": componentType: got ", a.componentType, ", expected a glTF component type");
  uint64_t elem = uint64_t(ncomp) * uint64_t(csize);
  Accessor out;
  out.count = int64_t(a.count);
  out.ncomp = ncomp;
  auto decode = [&](const uint8_t* p, int ctype, bool norm, double* dst, int n) {
    for (int c = 0; c < n; ++c) {
      double v = 0;
      switch (ctype) {
        case TINYGLTF_COMPONENT_TYPE_BYTE: { int8_t x; std::memcpy(&x, p + c, 1); v = norm ? std::max(x / 127.0, -1.0) : x; break; }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: { uint8_t x = p[c]; v = norm ? x / 255.0 : x; break; }
        case TINYGLTF_COMPONENT_TYPE_SHORT: { int16_t x; std::memcpy(&x, p + 2 * c, 2); v = norm ? std::max(x / 32767.0, -1.0) : x; break; }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: { uint16_t x; std::memcpy(&x, p + 2 * c, 2); v = norm ? x / 65535.0 : x; break; }
        case TINYGLTF_COMPONENT_TYPE_INT: { int32_t x; std::memcpy(&x, p + 4 * c, 4); v = x; break; }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: { uint32_t x; std::memcpy(&x, p + 4 * c, 4); v = x; break; }
        case TINYGLTF_COMPONENT_TYPE_FLOAT: { float x; std::memcpy(&x, p + 4 * c, 4); v = x; break; }
        default: break;
      }
      dst[c] = v;
    }
  };
  if (a.bufferView >= 0) {
    check_view(a.bufferView, w);
    const tinygltf::BufferView& bv = g_.bufferViews[size_t(a.bufferView)];
    uint64_t stride = bv.byteStride ? uint64_t(bv.byteStride) : elem;
    if (stride < elem) bad(w, ": bufferView ", a.bufferView, " byteStride: got ", stride, ", expected >= ", elem);
    uint64_t need = a.count == 0 ? 0 : uint64_t(a.byteOffset) + (uint64_t(a.count) - 1) * stride + elem;
    if (a.count > (uint64_t(1) << 40) || need > bv.byteLength)
      bad(w, ": ", a.count, " elements of ", elem, " bytes (stride ", stride, ", offset ", a.byteOffset,
          ") need ", need, " bytes, past the end of bufferView ", a.bufferView, " (", bv.byteLength, " bytes)");
    const uint8_t* base = g_.buffers[size_t(bv.buffer)].data.data() + bv.byteOffset + a.byteOffset;
    out.v.resize(size_t(a.count) * size_t(ncomp));
    for (uint64_t i = 0; i < a.count; ++i)
      decode(base + i * stride, a.componentType, a.normalized, &out.v[size_t(i) * size_t(ncomp)], ncomp);
  } else {
    // No data: zeros (sparse values may follow). The count still has to be plausible.
    if (uint64_t(a.count) * elem > uint64_t(16) * file_size_ + (uint64_t(1) << 20))
      bad(w, ": count ", a.count, " without a bufferView is implausible for a ", file_size_, "-byte file");
    out.v.assign(size_t(a.count) * size_t(ncomp), 0.0);
  }
  if (a.sparse.isSparse) {
    int n = a.sparse.count;
    if (n < 0 || uint64_t(n) > a.count) bad(w, ": sparse count: got ", n, ", expected <= ", a.count);
    int isize = tinygltf::GetComponentSizeInBytes(uint32_t(a.sparse.indices.componentType));
    if (isize <= 0 || a.sparse.indices.componentType == TINYGLTF_COMPONENT_TYPE_FLOAT)
      bad(w, ": sparse indices componentType: got ", a.sparse.indices.componentType);
    check_view(a.sparse.indices.bufferView, w + " sparse indices");
    check_view(a.sparse.values.bufferView, w + " sparse values");
    const auto& iv = g_.bufferViews[size_t(a.sparse.indices.bufferView)];
    const auto& vv = g_.bufferViews[size_t(a.sparse.values.bufferView)];
    if (a.sparse.indices.byteOffset < 0 || a.sparse.values.byteOffset < 0 ||
        uint64_t(a.sparse.indices.byteOffset) + uint64_t(n) * uint64_t(isize) > iv.byteLength ||
        uint64_t(a.sparse.values.byteOffset) + uint64_t(n) * elem > vv.byteLength)
      bad(w, ": sparse data lies past the end of its bufferViews");
    const uint8_t* ip = g_.buffers[size_t(iv.buffer)].data.data() + iv.byteOffset + a.sparse.indices.byteOffset;
    const uint8_t* vp = g_.buffers[size_t(vv.buffer)].data.data() + vv.byteOffset + a.sparse.values.byteOffset;
    for (int k = 0; k < n; ++k) {
      double idx;
      decode(ip + size_t(k) * size_t(isize), a.sparse.indices.componentType, false, &idx, 1);
      if (idx < 0 || idx >= double(a.count)) bad(w, ": sparse index ", k, ": got ", idx, ", expected < ", a.count);
      decode(vp + size_t(k) * elem, a.componentType, a.normalized, &out.v[size_t(idx) * size_t(ncomp)], ncomp);
    }
  }
  return out;
}

}  // namespace pup::io::gltf
