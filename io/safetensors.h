#pragma once
// safetensors: u64 little-endian header length N, N bytes of JSON header, raw row-major data.
// Reading maps the file and hands out zero-copy tensors that keep the mapping alive; every header
// field is validated so a damaged file gives an error naming the file and the tensor, never a crash.
#include <cstddef>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "core/tensor_map.h"

namespace pup::io {

struct SafetensorsFile {
  TensorMap tensors;
  std::vector<std::string> order;  // tensor names in header order
  std::map<std::string, std::string> metadata;
};

// mmap = false reads the file into memory instead (for files that may change while in use).
SafetensorsFile read_safetensors(const std::string& path, bool mmap = true);

// Parses a safetensors image already in memory. Tensors point into `data` where it is aligned for
// their dtype (else they are copied); `owner` keeps `data` alive for as long as any tensor lives.
SafetensorsFile parse_safetensors(const void* data, size_t size, std::shared_ptr<void> owner,
                                  const std::string& name_for_errors);

// Writes the tensors in the given order (non-contiguous ones are made contiguous), header padded
// with spaces to a multiple of 8 so every tensor of a standard file starts 8-byte aligned, atomically.
void write_safetensors(const std::string& path, const std::vector<std::pair<std::string, Tensor>>& tensors,
                       const std::map<std::string, std::string>& metadata = {});

// "F32", "BF16", ... as written in headers.
const char* safetensors_dtype_name(DType t);

}  // namespace pup::io
