#pragma once
// PyTorch checkpoints (torch.save) read without Python: the zip format of torch >= 1.6 (<prefix>/
// data.pkl plus one raw little-endian storage per <prefix>/data/<key>) and the legacy format
// (_use_new_zipfile_serialization=False: magic, protocol and sys_info pickles, the data pickle,
// the storage-key list, then each storage as an 8-byte element count and its bytes).
//
// The data pickle runs in the inert VM of io/pickle.h; only the tensor rebuild functions and
// storage types are given meaning, so a checkpoint can never run code. Tensors keep their stored
// dtype (half and bfloat16 stay F16/BF16, except int16/int8, which core lacks, widened to I32),
// their strides and storage offset, and tensors that shared a storage in torch (tied weights)
// share one Storage here. Where alignment allows they are zero-copy views of the file mapping.
//
// Mapping rules (load_pth): the file is mapped MAP_PRIVATE (copy-on-write, so in-place training
// updates never reach the file). A storage that is a stored (method 0) zip entry, or a legacy
// record, whose first byte is aligned to its element size becomes a view of the mapping; torch
// aligns zip entries to 64 bytes, so this is every storage of a torch.save file. Deflated
// entries are inflated (CRC checked) and misaligned ones copied, once per storage. Dtype changes
// (f16/bf16 -> f32 at bind, int8/int16 widening here) copy. Untouched pages of the views are the
// page cache's and shared by every process that maps the file.
#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include "core/tensor_map.h"
#include "io/pickle.h"

namespace pup::io {

struct PthOptions {
  // Entry of the top-level dict holding the state dict; "" when the top level is the state dict.
  std::string key = "model";
  // Check the zip CRC of data.pkl and of every storage used (reads every byte once; torch skips
  // this). load_pth computes it with read() calls on the file, not through the mapping, so the
  // check does not make the storages resident in this process. io::load_weights turns it on.
  bool verify_crc = false;
  PickleLimits pickle_limits;
};

struct PthCheckpoint {
  TensorMap tensors;
  std::vector<std::string> order;  // state-dict order
  std::string format;              // "zip" or "legacy"
};

TensorMap read_pth(const std::string& path, const std::string& key = "model");
PthCheckpoint load_pth(const std::string& path, const PthOptions& opts = {});
// Parses a checkpoint image in memory; tensors may point into `data`, which `owner` keeps alive.
PthCheckpoint parse_pth(const void* data, size_t size, std::shared_ptr<void> owner,
                        const std::string& name_for_errors, const PthOptions& opts = {});

}  // namespace pup::io
