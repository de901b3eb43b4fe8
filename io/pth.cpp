#include "io/pth.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cstring>
#include <map>
#include <unordered_map>
#include <unordered_set>

#include "core/error.h"
#include "io/crc32.h"
#include "io/zip_reader.h"

namespace pup::io {

static_assert(std::endian::native == std::endian::little,
              "torch storages are little-endian and are used in place");

namespace {

// How a torch storage type is held here: core dtype, bytes per element in the file, and whether
// the elements must be widened (int16/int8 have no core dtype).
struct ElemType {
  DType dtype;
  size_t file_size;
  bool widen_signed;
  const char* torch_name;
};

ElemType elem_type(TorchStorageType t) {
  switch (t) {
    case TorchStorageType::Float: return {DType::F32, 4, false, "FloatStorage"};
    case TorchStorageType::Double: return {DType::F64, 8, false, "DoubleStorage"};
    case TorchStorageType::Half: return {DType::F16, 2, false, "HalfStorage"};
    case TorchStorageType::BFloat16: return {DType::BF16, 2, false, "BFloat16Storage"};
    case TorchStorageType::Long: return {DType::I64, 8, false, "LongStorage"};
    case TorchStorageType::Int: return {DType::I32, 4, false, "IntStorage"};
    case TorchStorageType::Short: return {DType::I32, 2, true, "ShortStorage"};
    case TorchStorageType::Char: return {DType::I32, 1, true, "CharStorage"};
    case TorchStorageType::Byte: return {DType::U8, 1, false, "ByteStorage"};
    case TorchStorageType::Bool: return {DType::Bool, 1, false, "BoolStorage"};
    case TorchStorageType::None: break;
  }
  return {DType::U8, 0, false, "?"};
}

// A torch storage as found in the file: raw bytes (in the mapping or copied) of one element type.
struct RawStorage {
  std::shared_ptr<Storage> storage;
  TorchStorageType type = TorchStorageType::None;
  uint64_t numel = 0;  // elements of `type`
};

// A storage reference from a persistent id, possibly a legacy view into a larger storage.
struct StorageRef {
  const RawStorage* raw = nullptr;
  uint64_t elem_offset = 0;
  uint64_t numel = 0;
};

struct PidInfo {
  std::string key;
  TorchStorageType type = TorchStorageType::None;
  uint64_t numel = 0;
  bool has_view = false;
  std::string view_key;
  uint64_t view_offset = 0, view_numel = 0;
};

// A value as shown in errors; calls are flagged so nobody wonders whether one ran.
std::string shown(const Pickle& pk, uint32_t id) {
  std::string s = pk.describe(id);
  if (pk[id].kind == PickleKind::Call) s += " (a call, not executed)";
  return s;
}

std::shared_ptr<Storage> storage_over(const uint8_t* p, size_t nbytes, std::shared_ptr<void> owner,
                                      size_t align) {
  if (align > 1 && reinterpret_cast<uintptr_t>(p) % align != 0) {
    // Kernels read elements through typed pointers, so a misaligned storage is copied once.
    auto st = Storage::allocate(nbytes);
    if (nbytes) std::memcpy(st->data, p, nbytes);
    return st;
  }
  auto st = std::make_shared<Storage>();
  st->data = const_cast<uint8_t*>(p);
  st->nbytes = nbytes;
  st->owner = std::move(owner);
  return st;
}

class Reader {
 public:
  Reader(const uint8_t* data, size_t size, std::shared_ptr<void> owner, const std::string& label,
         const PthOptions& opts)
      : d_(data), n_(size), owner_(std::move(owner)), L_(label), opts_(opts) {}

  // The open file behind the image: CRCs are then computed from read() calls instead of through
  // the mapping, so checking a storage warms the shared page cache without making its pages
  // resident in this process (a bf16/int8 model drops the f32 pages after packing; a pass through
  // the mapping would raise the peak to the whole file first).
  void set_crc_fd(int fd) { crc_fd_ = fd; }

  PthCheckpoint run() {
    PUP_CHECK(n_ >= 8, L_, "pth: file too small for a checkpoint: got ", n_, " bytes");
    PthCheckpoint out;
    if (std::memcmp(d_, "PK\x03\x04", 4) == 0 || std::memcmp(d_, "PK\x05\x06", 4) == 0) {
      out.format = "zip";
      read_zip(out);
    } else if (d_[0] == 0x80) {
      out.format = "legacy";
      read_legacy(out);
    } else if (n_ >= 262 && std::memcmp(d_ + 257, "ustar", 5) == 0) {
      fail(L_, "pth: tar-based checkpoint (torch < 0.4) is not supported; re-save it with a newer torch");
    } else {
      fail(L_, str("pth: not a PyTorch checkpoint: expected a zip archive or a pickle, first byte 0x",
                   "0123456789abcdef"[d_[0] >> 4], "0123456789abcdef"[d_[0] & 15]));
    }
    return out;
  }

 private:
  // ---- zip format ------------------------------------------------------------------------------
  void read_zip(PthCheckpoint& out) {
    ZipReader zip(d_, n_, L_);
    const ZipEntry* pkl = nullptr;
    for (const ZipEntry& e : zip.entries()) {
      const std::string& nm = e.name;
      bool match = nm == "data.pkl" ||
                   (nm.size() > 9 && nm.compare(nm.size() - 9, 9, "/data.pkl") == 0 &&
                    nm.find('/') == nm.size() - 9);
      if (!match) continue;
      PUP_CHECK(!pkl, L_, "pth: two data pickles in the archive: '", pkl ? pkl->name : "", "' and '", nm, "'");
      pkl = &e;
    }
    PUP_CHECK(pkl, L_, "pth: no '<archive>/data.pkl' entry in the zip (", zip.entries().size(),
              " entries): not a torch.save checkpoint");
    std::string prefix = pkl->name.substr(0, pkl->name.size() - 8);
    if (const ZipEntry* bo = zip.find(prefix + "byteorder")) {
      std::vector<uint8_t> b = zip.extract(*bo, opts_.verify_crc);
      std::string order(b.begin(), b.end());
      PUP_CHECK(order == "little", L_, "pth: byte order: got '", order.substr(0, 16), "', expected 'little'");
    }
    std::vector<uint8_t> bytes = zip.extract(*pkl, opts_.verify_crc);
    Pickle pk = load_pickle(bytes.data(), bytes.size(), L_ + ": " + pkl->name, opts_.pickle_limits);

    // Storages are resolved on first use: a checkpoint may hold entries no tensor of the state dict
    // refers to (optimizer state), which are never touched.
    auto resolve = [&](const PidInfo& pid) -> StorageRef {
      PUP_CHECK(!pid.has_view, L_, "pth: storage views appear only in legacy checkpoints, found one for '",
                pid.key, "'");
      auto it = storages_.find(pid.key);
      if (it == storages_.end()) {
        const ZipEntry* e = zip.find(prefix + "data/" + pid.key);
        PUP_CHECK(e, L_, "pth: storage '", pid.key, "' has no entry '", prefix, "data/", pid.key, "'");
        ElemType et = elem_type(pid.type);
        RawStorage rs;
        rs.type = pid.type;
        rs.numel = e->uncompressed_size / et.file_size;
        if (const uint8_t* p = zip.stored_data(*e)) {
          if (opts_.verify_crc) {
            if (crc_fd_ >= 0)
              verify_crc_by_read(*e);
            else
              zip.verify_stored_crc(*e);
          }
          rs.storage = storage_over(p, size_t(e->uncompressed_size), owner_, et.file_size);
        } else {
          std::vector<uint8_t> v = zip.extract(*e, opts_.verify_crc);
          rs.storage = Storage::allocate(v.size());
          if (!v.empty()) std::memcpy(rs.storage->data, v.data(), v.size());
        }
        it = storages_.emplace(pid.key, std::move(rs)).first;
      }
      return check_ref(it->second, pid);
    };
    walk(pk, out, resolve);
  }

  void verify_crc_by_read(const ZipEntry& e) const {
    std::vector<uint8_t> buf(size_t(1) << 20);
    uint32_t crc = 0;
    for (uint64_t done = 0; done < e.uncompressed_size;) {
      size_t want = size_t(std::min<uint64_t>(buf.size(), e.uncompressed_size - done));
      ssize_t got = ::pread(crc_fd_, buf.data(), want, off_t(e.data_offset + done));
      if (got < 0 && errno == EINTR) continue;
      PUP_CHECK(got > 0, L_, "pth: reading '", e.name, "' for its CRC at byte ", e.data_offset + done, ": ",
                got < 0 ? std::strerror(errno) : "the file is shorter than when it was opened");
      crc = crc32(buf.data(), size_t(got), crc);
      done += uint64_t(got);
    }
    PUP_CHECK(crc == e.crc32, L_, "zip: CRC mismatch in '", e.name, "': got ", crc, ", expected ", e.crc32);
  }

  // ---- legacy format ---------------------------------------------------------------------------
  void read_legacy(PthCheckpoint& out) {
    size_t pos = 0;
    auto next = [&](const char* what) {
      Pickle pk = load_pickle(d_ + pos, n_ - pos, L_ + ": " + what + " pickle", opts_.pickle_limits);
      pos += pk.end;
      return pk;
    };
    Pickle magic = next("magic number");
    static const uint8_t kMagic[10] = {0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19};
    const PickleValue& m = magic[magic.root];
    PUP_CHECK(m.kind == PickleKind::BigInt && m.text.size() == 10 && std::memcmp(m.text.data(), kMagic, 10) == 0,
              L_, "pth: legacy magic number: got ", magic.describe(magic.root),
              ", expected 119547037146038801333356 (a legacy torch.save file)");
    Pickle proto = next("protocol version");
    PUP_CHECK(proto[proto.root].kind == PickleKind::Int && proto[proto.root].i == 1001, L_,
              "pth: legacy protocol version: got ", proto.describe(proto.root), ", expected 1001");
    Pickle sys = next("sys_info");
    PUP_CHECK(sys[sys.root].kind == PickleKind::Dict, L_, "pth: legacy sys_info: got ", sys.describe(sys.root),
              ", expected a dict");
    uint32_t le = sys.dict_get(sys.root, "little_endian");
    PUP_CHECK(le == kNoValue || (sys[le].kind == PickleKind::Bool && sys[le].i == 1), L_,
              "pth: checkpoint was written on a big-endian machine, which is not supported");
    Pickle pk = next("data");
    Pickle keys = next("storage keys");
    const PickleValue& kl = keys[keys.root];
    PUP_CHECK(kl.kind == PickleKind::List, L_, "pth: legacy storage keys: got ", keys.describe(keys.root),
              ", expected a list of strings");

    // Record sizes depend on the element type, which only the persistent ids of the data pickle
    // declare; the arena lets us find every id without walking the (possibly hostile) tree.
    std::unordered_map<std::string, PidInfo> declared;
    for (uint32_t id = 0; id < pk.values.size(); ++id) {
      if (pk.values[id].kind != PickleKind::PersId) continue;
      PidInfo pi = parse_pid(pk, pk.values[id].a);
      auto [it, fresh] = declared.emplace(pi.key, pi);
      PUP_CHECK(fresh || it->second.type == pi.type, L_, "pth: storage '", pi.key, "' declared as both ",
                elem_type(it->second.type).torch_name, " and ", elem_type(pi.type).torch_name);
    }
    std::unordered_set<std::string> seen;
    for (uint32_t kid : kl.items) {
      PUP_CHECK(keys[kid].kind == PickleKind::Str, L_, "pth: legacy storage key: got ", keys.describe(kid),
                ", expected a string");
      const std::string& key = keys[kid].text;
      PUP_CHECK(seen.insert(key).second, L_, "pth: storage '", key, "' listed twice");
      auto it = declared.find(key);
      PUP_CHECK(it != declared.end(), L_, "pth: storage '", key, "' is listed but no tensor refers to it");
      ElemType et = elem_type(it->second.type);
      PUP_CHECK(n_ - pos >= 8, L_, "pth: file ends before the size of storage '", key, "' at byte ", pos);
      uint64_t count = 0;
      for (int k = 7; k >= 0; --k) count = count << 8 | d_[pos + size_t(k)];
      pos += 8;
      PUP_CHECK(count == it->second.numel, L_, "pth: storage '", key, "' size: got ", count,
                " elements, expected ", it->second.numel);
      PUP_CHECK(count <= (n_ - pos) / et.file_size, L_, "pth: storage '", key, "' of ", count, " elements (",
                et.torch_name, ") runs past the end of the file at byte ", n_);
      size_t nbytes = size_t(count * et.file_size);
      RawStorage rs;
      rs.type = it->second.type;
      rs.numel = count;
      rs.storage = storage_over(d_ + pos, nbytes, owner_, et.file_size);
      storages_.emplace(key, std::move(rs));
      pos += nbytes;
    }
    auto resolve = [&](const PidInfo& pid) -> StorageRef {
      auto it = storages_.find(pid.key);
      PUP_CHECK(it != storages_.end(), L_, "pth: storage '", pid.key, "' is used but its data is not in the file");
      return check_ref(it->second, pid);
    };
    walk(pk, out, resolve);
  }

  // ---- shared: persistent ids, tensors, the state dict -----------------------------------------
  StorageRef check_ref(const RawStorage& rs, const PidInfo& pid) const {
    PUP_CHECK(rs.type == pid.type, L_, "pth: storage '", pid.key, "' used as both ", elem_type(rs.type).torch_name,
              " and ", elem_type(pid.type).torch_name);
    PUP_CHECK(pid.numel <= rs.numel, L_, "pth: storage '", pid.key, "' declares ", pid.numel,
              " elements, its data holds ", rs.numel);
    StorageRef ref{&rs, 0, pid.numel};
    if (pid.has_view) {
      PUP_CHECK(pid.view_offset <= rs.numel && pid.view_numel <= rs.numel - pid.view_offset, L_,
                "pth: view '", pid.view_key, "' of storage '", pid.key, "' (offset ", pid.view_offset, ", ",
                pid.view_numel, " elements) lies outside its ", rs.numel, " elements");
      ref.elem_offset = pid.view_offset;
      ref.numel = pid.view_numel;
    }
    return ref;
  }

  PidInfo parse_pid(const Pickle& pk, uint32_t id) const {
    const PickleValue& t = pk[id];
    auto bad = [&](const std::string& why) {
      fail(L_, str("pth: persistent id ", pk.describe(id), ": ", why));
    };
    if (t.kind != PickleKind::Tuple || t.items.empty()) bad("expected a tuple ('storage', type, key, location, numel)");
    const PickleValue& tag = pk[t.items[0]];
    if ((tag.kind != PickleKind::Str && tag.kind != PickleKind::Bytes) || tag.text != "storage")
      bad("only 'storage' ids are supported");
    if (t.items.size() != 5 && t.items.size() != 6) bad("expected 5 or 6 fields");
    PidInfo pi;
    const PickleValue& ty = pk[t.items[1]];
    if (ty.kind != PickleKind::Global || ty.known != KnownGlobal::Storage)
      bad(str("storage type ", pk.describe(t.items[1]), " is not supported"));
    pi.type = ty.storage;
    const PickleValue& key = pk[t.items[2]];
    if (key.kind == PickleKind::Str || key.kind == PickleKind::Bytes) {
      pi.key = key.text;
    } else if (key.kind == PickleKind::Int) {
      pi.key = std::to_string(key.i);
    } else {
      bad("storage key is not a string");
    }
    const PickleValue& numel = pk[t.items[4]];
    if (numel.kind != PickleKind::Int || numel.i < 0) bad("element count is not a non-negative int");
    pi.numel = uint64_t(numel.i);
    if (t.items.size() == 6 && pk[t.items[5]].kind != PickleKind::None) {
      const PickleValue& vm = pk[t.items[5]];
      if (vm.kind != PickleKind::Tuple || vm.items.size() != 3) bad("view metadata is not (key, offset, size)");
      const PickleValue &vk = pk[vm.items[0]], &vo = pk[vm.items[1]], &vs = pk[vm.items[2]];
      if (vk.kind != PickleKind::Str || vo.kind != PickleKind::Int || vs.kind != PickleKind::Int || vo.i < 0 ||
          vs.i < 0)
        bad("view metadata is not (key, offset, size)");
      pi.has_view = true;
      pi.view_key = vk.text;
      pi.view_offset = uint64_t(vo.i);
      pi.view_numel = uint64_t(vs.i);
    }
    return pi;
  }

  std::vector<int64_t> int_tuple(const Pickle& pk, uint32_t id, const std::string& name, const char* what) const {
    const PickleValue& v = pk[id];
    PUP_CHECK(v.kind == PickleKind::Tuple || v.kind == PickleKind::List, L_, "pth: tensor '", name, "' ", what,
              ": got ", pk.describe(id), ", expected a tuple of ints");
    std::vector<int64_t> out;
    for (uint32_t e : v.items) {
      PUP_CHECK(pk[e].kind == PickleKind::Int && pk[e].i >= 0, L_, "pth: tensor '", name, "' ", what, ": got ",
                pk.describe(id), ", expected non-negative ints");
      out.push_back(pk[e].i);
    }
    return out;
  }

  template <class Resolve>
  Tensor build_tensor(const Pickle& pk, uint32_t id, const std::string& name, Resolve& resolve) {
    // Parameters wrap tensors; a few hops at most, never recursion.
    for (int hop = 0; hop < 4; ++hop) {
      const PickleValue& v = pk[id];
      PUP_CHECK(v.kind == PickleKind::Call && pk[v.a].kind == PickleKind::Global, L_, "pth: '", name,
                "' is ", shown(pk, id), ", expected a tensor");
      const PickleValue& fn = pk[v.a];
      const std::vector<uint32_t>& args = pk[v.b].items;
      switch (fn.known) {
        case KnownGlobal::RebuildParameter:
        case KnownGlobal::RebuildParameterState:
          PUP_CHECK(!args.empty(), L_, "pth: '", name, "': parameter without data");
          id = args[0];
          continue;
        case KnownGlobal::RebuildFromTypeV2: {
          // (func, new_type, args, state): the subclass is dropped, the tensor inside is kept.
          PUP_CHECK(args.size() >= 3 && pk[args[0]].kind == PickleKind::Global &&
                        pk[args[0]].known == KnownGlobal::RebuildTensorV2 && pk[args[2]].kind == PickleKind::Tuple,
                    L_, "pth: '", name, "': unsupported tensor subclass rebuild ", pk.describe(id));
          return make_tensor(pk, pk[args[2]].items, name, resolve);
        }
        case KnownGlobal::RebuildTensorV2:
        case KnownGlobal::RebuildTensor:
          return make_tensor(pk, args, name, resolve);
        default:
          fail(L_, str("pth: '", name, "' is built by ", fn.text, ".", fn.text2,
                       ", which is not a known tensor constructor (it was not executed)"));
      }
    }
    fail(L_, str("pth: '", name, "': parameters nested too deeply"));
  }

  template <class Resolve>
  Tensor make_tensor(const Pickle& pk, const std::vector<uint32_t>& args, const std::string& name,
                     Resolve& resolve) {
    PUP_CHECK(args.size() >= 4, L_, "pth: '", name, "': tensor rebuild with ", args.size(),
              " arguments, expected at least 4 (storage, offset, size, stride)");
    PUP_CHECK(pk[args[0]].kind == PickleKind::PersId, L_, "pth: '", name, "': storage is ", pk.describe(args[0]),
              ", expected a persistent storage id");
    PidInfo pid = parse_pid(pk, pk[args[0]].a);
    StorageRef ref = resolve(pid);
    const PickleValue& off = pk[args[1]];
    PUP_CHECK(off.kind == PickleKind::Int && off.i >= 0, L_, "pth: '", name, "': storage offset ",
              pk.describe(args[1]), ", expected a non-negative int");
    Shape shape = int_tuple(pk, args[2], name, "size");
    Shape strides = int_tuple(pk, args[3], name, "stride");
    PUP_CHECK(shape.size() == strides.size(), L_, "pth: '", name, "': size ", shape_str(shape), " and stride ",
              shape_str(strides), " differ in rank");
    // Every element the view can reach must lie in the storage; 128-bit sums cannot overflow here.
    unsigned __int128 numel = 1, last = uint64_t(off.i);
    for (size_t k = 0; k < shape.size(); ++k) {
      numel *= uint64_t(shape[k]);
      if (numel > (unsigned __int128)(uint64_t(1) << 62)) numel = (unsigned __int128)(uint64_t(1) << 62) + 1;
      if (shape[k] > 0) last += (unsigned __int128)uint64_t(shape[k] - 1) * uint64_t(strides[k]);
      // Saturate: any value past 2^64 is out of bounds anyway, and this keeps the sum from wrapping.
      if (last > ((unsigned __int128)1 << 64)) last = (unsigned __int128)1 << 64;
    }
    PUP_CHECK(numel <= (unsigned __int128)(uint64_t(1) << 62), L_, "pth: '", name, "': size ", shape_str(shape),
              " has too many elements");
    bool ok = numel == 0 ? uint64_t(off.i) <= ref.numel : last < ref.numel;
    PUP_CHECK(ok, L_, "pth: '", name, "': size ", shape_str(shape), " stride ", shape_str(strides), " offset ",
              off.i, " reaches past its storage of ", ref.numel, " elements");
    ElemType et = elem_type(ref.raw->type);
    int64_t offset = int64_t(ref.elem_offset) + off.i;
    auto impl = std::make_shared<TensorImpl>();
    impl->dtype = et.dtype;
    if (!et.widen_signed) {
      impl->storage = ref.raw->storage;
      impl->shape = std::move(shape);
      impl->strides = std::move(strides);
      impl->offset = offset;
      return Tensor(impl);
    }
    // int16/int8 become a contiguous int32 copy (no shared storage for these rare types).
    int64_t n = int64_t(numel);
    impl->storage = Storage::allocate(size_t(n) * 4);
    auto* dst = static_cast<int32_t*>(impl->storage->data);
    const auto* src = static_cast<const uint8_t*>(ref.raw->storage->data);
    std::vector<int64_t> idx(shape.size(), 0);
    for (int64_t e = 0; e < n; ++e) {
      int64_t at = offset;
      for (size_t k = 0; k < shape.size(); ++k) at += idx[k] * strides[k];
      if (et.file_size == 2) {
        int16_t s;
        std::memcpy(&s, src + size_t(at) * 2, 2);
        dst[e] = s;
      } else {
        dst[e] = int8_t(src[at]);
      }
      for (size_t k = shape.size(); k-- > 0;) {
        if (++idx[k] < shape[k]) break;
        idx[k] = 0;
      }
    }
    impl->strides = contiguous_strides(shape);
    impl->shape = std::move(shape);
    return Tensor(impl);
  }

  template <class Resolve>
  void walk(const Pickle& pk, PthCheckpoint& out, Resolve& resolve) {
    uint32_t sd = pk.root;
    if (!opts_.key.empty()) {
      PUP_CHECK(pk[sd].kind == PickleKind::Dict, L_, "pth: top level is ", shown(pk, sd),
                ", expected a dict with key '", opts_.key, "'");
      uint32_t inner = pk.dict_get(sd, opts_.key);
      if (inner == kNoValue) {
        std::string keys;
        const auto& items = pk[sd].items;
        for (size_t k = 0; k + 1 < items.size() && k < 40; k += 2) keys += (k ? ", " : "") + pk.describe(items[k], 0);
        fail(L_, str("pth: no key '", opts_.key, "' at the top level; its keys are: ", keys.empty() ? "none" : keys,
                     " (key \"\" reads a bare state dict)"));
      }
      sd = inner;
    }
    PUP_CHECK(pk[sd].kind == PickleKind::Dict, L_, "pth: state dict ", opts_.key.empty() ? "" : "'" + opts_.key + "' ",
              "is ", shown(pk, sd), ", expected a dict of tensors");
    const auto& items = pk[sd].items;
    for (size_t k = 0; k + 1 < items.size(); k += 2) {
      PUP_CHECK(pk[items[k]].kind == PickleKind::Str, L_, "pth: state dict key ", pk.describe(items[k]),
                " is not a string");
      const std::string& name = pk[items[k]].text;
      Tensor t = build_tensor(pk, items[k + 1], name, resolve);
      auto [it, fresh] = out.tensors.insert_or_assign(name, t);
      (void)it;
      if (fresh) out.order.push_back(name);
    }
  }

  const uint8_t* d_;
  size_t n_;
  std::shared_ptr<void> owner_;
  const std::string& L_;
  const PthOptions& opts_;
  std::map<std::string, RawStorage> storages_;
  int crc_fd_ = -1;
};

// The file mapped copy-on-write: tensors may be written in place (fine-tuning updates weights
// through the optimizer) without touching the file, and pages are read only when a tensor is
// used; pages nobody writes stay the page cache's, shared by every process mapping the file.
struct MappedFile {
  std::shared_ptr<void> map;
  size_t size = 0;
  int fd = -1;
  ~MappedFile() {
    if (fd >= 0) ::close(fd);
  }
};

void map_file(const std::string& path, MappedFile& f) {
  f.fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  PUP_CHECK(f.fd >= 0, path, "pth: cannot open: ", std::strerror(errno));
  struct stat st {};
  PUP_CHECK(::fstat(f.fd, &st) == 0 && S_ISREG(st.st_mode), path, "pth: not a regular file");
  f.size = size_t(st.st_size);
  PUP_CHECK(f.size != 0, path, "pth: file is empty");
  void* p = ::mmap(nullptr, f.size, PROT_READ | PROT_WRITE, MAP_PRIVATE, f.fd, 0);
  PUP_CHECK(p != MAP_FAILED, path, "pth: cannot map ", f.size, " bytes: ", std::strerror(errno));
  size_t n = f.size;
  f.map = std::shared_ptr<void>(p, [n](void* q) { ::munmap(q, n); });
}

}  // namespace

PthCheckpoint parse_pth(const void* data, size_t size, std::shared_ptr<void> owner,
                        const std::string& name_for_errors, const PthOptions& opts) {
  return Reader(static_cast<const uint8_t*>(data), size, std::move(owner), name_for_errors, opts).run();
}

PthCheckpoint load_pth(const std::string& path, const PthOptions& opts) {
  MappedFile f;
  map_file(path, f);
  Reader r(static_cast<const uint8_t*>(f.map.get()), f.size, f.map, path, opts);
  r.set_crc_fd(f.fd);
  return r.run();
}

TensorMap read_pth(const std::string& path, const std::string& key) {
  PthOptions opts;
  opts.key = key;
  return load_pth(path, opts).tensors;
}

}  // namespace pup::io
