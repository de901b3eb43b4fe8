#include "io/safetensors.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <limits>
#include <set>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "io/atomic_file.h"

namespace pup::io {

static_assert(std::endian::native == std::endian::little,
              "safetensors data is little-endian; a big-endian host would need byte swapping");

namespace {

using ojson = nlohmann::ordered_json;

constexpr const char* kRead = "read_safetensors";
constexpr const char* kWrite = "write_safetensors";
// The reference implementation's own limit; a larger value means a corrupt length field, and
// refusing early avoids trying to parse gigabytes of tensor data as JSON.
constexpr uint64_t kMaxHeader = uint64_t(100) << 20;

struct DtypeName {
  const char* name;
  DType dtype;
};
constexpr DtypeName kDtypes[] = {{"F32", DType::F32}, {"F64", DType::F64}, {"F16", DType::F16},
                                 {"BF16", DType::BF16}, {"I64", DType::I64}, {"I32", DType::I32},
                                 {"U8", DType::U8},     {"BOOL", DType::Bool}};
// Valid safetensors dtypes this engine has no element type for: named as unsupported rather
// than unknown, so the message tells the user the file is fine but needs converting.
constexpr const char* kUnsupported[] = {"I8", "I16", "U16", "U32", "U64", "F8_E4M3", "F8_E5M2",
                                        "F8_E8M0", "F4", "F6_E2M3", "F6_E3M2", "C64"};

struct Entry {
  std::string name;
  DType dtype;
  Shape shape;
  uint64_t begin, end;
};

// Throws "[read_safetensors] 'file': <parts>".
template <class... A>
[[noreturn]] void bad(const std::string& file, const A&... parts) {
  fail(kRead, str("'", file, "': ", parts...));
}

uint64_t as_u64(const ojson& v, const std::string& file, const std::string& what) {
  if (v.is_number_unsigned()) return v.get<uint64_t>();
  if (v.is_number_integer()) {
    int64_t i = v.get<int64_t>();
    if (i < 0) bad(file, what, ": got ", i, ", expected a non-negative integer");
    return uint64_t(i);
  }
  bad(file, what, ": got ", v.dump(), ", expected a non-negative integer");
}

Entry parse_entry(const std::string& name, const ojson& v, const std::string& file) {
  const std::string t = "tensor '" + name + "'";
  if (!v.is_object()) bad(file, t, ": header entry is ", v.type_name(), ", expected an object");
  for (const char* k : {"dtype", "shape", "data_offsets"})
    if (!v.contains(k)) bad(file, t, ": header entry has no '", k, "'");
  const ojson& dt = v["dtype"];
  if (!dt.is_string()) bad(file, t, ": dtype is ", dt.dump(), ", expected a string");
  std::string ds = dt.get<std::string>();
  Entry e{name, DType::F32, {}, 0, 0};
  bool found = false;
  for (const auto& d : kDtypes)
    if (ds == d.name) e.dtype = d.dtype, found = true;
  if (!found) {
    for (const char* u : kUnsupported)
      if (ds == u)
        bad(file, t, ": dtype ", ds, " is not supported, expected one of F32 F64 F16 BF16 I64 I32 U8 BOOL");
    bad(file, t, ": unknown dtype '", ds, "', expected one of F32 F64 F16 BF16 I64 I32 U8 BOOL");
  }

  const ojson& sh = v["shape"];
  if (!sh.is_array()) bad(file, t, ": shape is ", sh.dump(), ", expected an array");
  const uint64_t elem = dtype_size(e.dtype);
  const uint64_t max_numel = uint64_t(std::numeric_limits<int64_t>::max()) / elem;
  // The product of the non-zero sizes is bounded too: strides are computed from it even when
  // another axis makes the tensor empty.
  uint64_t numel = 1, span = 1;
  for (const auto& d : sh) {
    uint64_t n = as_u64(d, file, t + " shape entry");
    uint64_t m = std::max<uint64_t>(n, 1);
    if (m > max_numel / span) bad(file, t, ": element count of shape ", sh.dump(), " overflows");
    span *= m;
    numel *= n;
    e.shape.push_back(int64_t(n));
  }

  const ojson& off = v["data_offsets"];
  if (!off.is_array() || off.size() != 2)
    bad(file, t, ": data_offsets is ", off.dump(), ", expected [begin, end]");
  e.begin = as_u64(off[0], file, t + " data_offsets begin");
  e.end = as_u64(off[1], file, t + " data_offsets end");
  if (e.end < e.begin) bad(file, t, ": data_offsets inverted: got [", e.begin, ", ", e.end, "]");
  if (e.end - e.begin != numel * elem)
    bad(file, t, ": byte count: got ", e.end - e.begin, ", expected ", numel * elem, " for ", ds,
        shape_str(e.shape));
  return e;
}

// A bool byte other than 0/1 would be undefined behaviour wherever it is read as C++ bool.
void check_bool_bytes(const uint8_t* p, uint64_t n, const std::string& file, const std::string& name) {
  for (uint64_t i = 0; i < n; ++i)
    if (p[i] > 1) bad(file, "tensor '", name, "': BOOL element ", i, " has byte value ", int(p[i]), ", expected 0 or 1");
}

}  // namespace

const char* safetensors_dtype_name(DType t) {
  for (const auto& d : kDtypes)
    if (d.dtype == t) return d.name;
  fail(kWrite, str("dtype ", dtype_name(t), " has no safetensors name"));
}

SafetensorsFile parse_safetensors(const void* data, size_t size, std::shared_ptr<void> owner,
                                  const std::string& file) {
  const uint8_t* bytes = static_cast<const uint8_t*>(data);
  if (size < 8) bad(file, "file is ", size, " bytes long, expected at least 8 (header length)");
  uint64_t n = 0;
  std::memcpy(&n, bytes, 8);
  if (n > kMaxHeader) bad(file, "header length ", n, " is absurd (limit ", kMaxHeader, ")");
  if (n > size - 8) bad(file, "header length ", n, " runs past the end of the file (", size, " bytes)");
  const char* hb = reinterpret_cast<const char*>(bytes + 8);

  // ordered_json keeps header order; the callback catches duplicate names, which a JSON object
  // would otherwise silently collapse.
  std::set<std::string> seen;
  std::string dup;
  auto cb = [&](int depth, ojson::parse_event_t ev, ojson& parsed) {
    if (depth == 1 && ev == ojson::parse_event_t::key) {
      const std::string& k = parsed.get_ref<const std::string&>();
      if (!seen.insert(k).second && dup.empty()) dup = k;
    }
    return true;
  };
  ojson header;
  try {
    header = ojson::parse(hb, hb + n, cb);
  } catch (const ojson::exception& e) {
    bad(file, "header is not valid JSON: ", e.what());
  }
  if (!header.is_object()) bad(file, "header is a JSON ", header.type_name(), ", expected an object");
  if (!dup.empty()) bad(file, "tensor name '", dup, "' appears twice in the header");

  SafetensorsFile out;
  std::vector<Entry> entries;
  for (auto it = header.begin(); it != header.end(); ++it) {
    if (it.key() == "__metadata__") {
      if (!it.value().is_object()) bad(file, "__metadata__ is ", it.value().dump(), ", expected an object");
      for (auto m = it.value().begin(); m != it.value().end(); ++m) {
        if (!m.value().is_string())
          bad(file, "__metadata__ '", m.key(), "' is ", m.value().dump(), ", expected a string");
        out.metadata[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    entries.push_back(parse_entry(it.key(), it.value(), file));
  }

  const uint64_t data_size = size - 8 - n;
  for (const auto& e : entries)
    if (e.end > data_size)
      bad(file, "tensor '", e.name, "': data_offsets [", e.begin, ", ", e.end,
          "] run past the data section (", data_size, " bytes)");
  std::vector<const Entry*> by_begin;
  for (const auto& e : entries)
    if (e.end > e.begin) by_begin.push_back(&e);  // empty tensors occupy no bytes
  std::sort(by_begin.begin(), by_begin.end(),
            [](const Entry* a, const Entry* b) { return a->begin < b->begin; });
  for (size_t i = 1; i < by_begin.size(); ++i)
    if (by_begin[i]->begin < by_begin[i - 1]->end)
      bad(file, "tensors '", by_begin[i - 1]->name, "' [", by_begin[i - 1]->begin, ", ",
          by_begin[i - 1]->end, ") and '", by_begin[i]->name, "' [", by_begin[i]->begin, ", ",
          by_begin[i]->end, ") overlap");

  const uint8_t* base = bytes + 8 + n;
  for (const auto& e : entries) {
    const uint8_t* p = base + e.begin;
    const uint64_t nb = e.end - e.begin;
    if (e.dtype == DType::Bool) check_bool_bytes(p, nb, file, e.name);
    Tensor t;
    if (nb == 0) {
      t = empty(e.shape, e.dtype);
    } else if (reinterpret_cast<uintptr_t>(p) % dtype_size(e.dtype) == 0) {
      t = from_blob(const_cast<uint8_t*>(p), e.shape, e.dtype, owner);
    } else {
      // Misaligned (a header length that is not a multiple of 8): typed access would be UB.
      t = empty(e.shape, e.dtype);
      std::memcpy(t.raw_data(), p, nb);
    }
    out.order.push_back(e.name);
    out.tensors.emplace(e.name, std::move(t));
  }
  return out;
}

SafetensorsFile read_safetensors(const std::string& path, bool use_mmap) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) bad(path, "cannot open: ", std::strerror(errno));
  struct stat st;
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    bad(path, "not a regular file");
  }
  const size_t size = size_t(st.st_size);
  if (size < 8) {
    ::close(fd);
    uint8_t dummy[8] = {};
    return parse_safetensors(dummy, size, nullptr, path);  // reports the short file
  }
  if (use_mmap) {
    // Private and writable: the file is never modified, but a caller updating a loaded tensor in
    // place (fine-tuning from a checkpoint) gets copy-on-write pages instead of a SIGSEGV.
    void* m = ::mmap(nullptr, size, PROT_READ | PROT_WRITE, MAP_PRIVATE, fd, 0);
    int err = errno;
    ::close(fd);
    if (m == MAP_FAILED) bad(path, "mmap failed: ", std::strerror(err));
    std::shared_ptr<void> owner(m, [size](void* q) { ::munmap(q, size); });
    return parse_safetensors(m, size, owner, path);
  }
  auto storage = Storage::allocate(size);
  char* p = static_cast<char*>(storage->data);
  size_t done = 0;
  while (done < size) {
    ssize_t r = ::read(fd, p + done, size - done);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) {
      int err = errno;
      ::close(fd);
      bad(path, "read failed after ", done, " of ", size, " bytes: ", r == 0 ? "unexpected end of file" : std::strerror(err));
    }
    done += size_t(r);
  }
  ::close(fd);
  return parse_safetensors(p, size, storage->owner, path);
}

void write_safetensors(const std::string& path, const std::vector<std::pair<std::string, Tensor>>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  // The header is assembled by hand (nlohmann only escapes the strings): an ordered_json object
  // would look every key up linearly, quadratic in the tensor count.
  auto quote = [&path](const std::string& x) {
    try {
      return ojson(x).dump();
    } catch (const ojson::exception&) {
      fail(kWrite, str("'", path, "': name or metadata '", x, "' is not valid UTF-8"));
    }
  };
  std::string h = "{";
  if (!metadata.empty()) {
    h += "\"__metadata__\":{";
    bool first = true;
    for (const auto& [k, v] : metadata) {
      // Appended piecewise: GCC 12 warns falsely (-Wrestrict) on "literal" + std::string.
      if (!first) h += ',';
      h += quote(k);
      h += ':';
      h += quote(v);
      first = false;
    }
    h += "}";
  }
  std::vector<Tensor> data;
  std::set<std::string> names;
  uint64_t offset = 0;
  for (const auto& [name, t] : tensors) {
    PUP_CHECK(!name.empty() && name != "__metadata__", kWrite, "'", path, "': invalid tensor name '", name, "'");
    PUP_CHECK(names.insert(name).second, kWrite, "'", path, "': tensor name '", name, "' given twice");
    PUP_CHECK(t.defined(), kWrite, "'", path, "': tensor '", name, "' is undefined");
    Tensor c = t.contiguous();
    uint64_t nb = uint64_t(c.numel()) * dtype_size(c.dtype());
    if (h.size() > 1) h += ",";
    h += quote(name);
    h += ":{\"dtype\":\"";
    h += safetensors_dtype_name(c.dtype());
    h += "\",\"shape\":[";
    for (size_t i = 0; i < c.shape().size(); ++i) {
      if (i) h += ',';
      h += std::to_string(c.shape()[i]);
    }
    h += "],\"data_offsets\":[";
    h += std::to_string(offset);
    h += ',';
    h += std::to_string(offset + nb);
    h += "]}";
    offset += nb;
    data.push_back(c);
  }
  h += "}";
  h.append((8 - h.size() % 8) % 8, ' ');
  write_file_atomic(path, [&](ByteSink& s) {
    uint64_t n = h.size();
    s.write(&n, 8);
    s.write(h);
    for (const Tensor& c : data)
      if (c.numel() > 0) s.write(c.raw_data(), size_t(c.numel()) * dtype_size(c.dtype()));
  });
}

}  // namespace pup::io
