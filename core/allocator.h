#pragma once
// Tensor memory. Large blocks are cached after release and handed out again, because on these VMs
// a fresh 100 MB block costs ~0.7 s of page faults while reusing one costs nothing: a model's
// forward allocates the same activation sizes every call. Fresh large blocks are mapped pages,
// zero without being touched, so a zero-initialised 700 MB parameter set that a checkpoint then
// replaces costs no page faults at all. Small blocks go straight to the heap.
#include <cstddef>

#include "core/error.h"

namespace pup {

struct Block {
  void* ptr = nullptr;
  size_t capacity = 0;  // bytes actually reserved (>= the request)
  bool zeroed = false;  // fresh pages from the kernel: already zero and not yet faulted in
};

// 64-byte aligned; initialised only where `zeroed` says so. Throws pup::Error when memory runs out.
Block alloc_block(size_t nbytes);
void free_block(Block b);

struct AllocatorStats {
  size_t cached_bytes = 0;  // released blocks kept for reuse
  size_t hits = 0, misses = 0;
};
AllocatorStats allocator_stats();
// Returns every cached block to the system (e.g. between jobs of a long-running pipeline).
void allocator_trim();

// Memory accounting of large blocks (>= 1 MiB, the ones tensors of any size that matters use):
// bytes handed out and not yet released (cached blocks do not count: they are reusable), and the
// high-water mark of that since the last reset. Process-wide, thread-safe.
size_t allocator_held_bytes();
size_t allocator_peak_bytes();
void allocator_reset_peak();  // peak := held

// Thrown by alloc_block when a large block would take the held bytes past the active limit.
class MemoryLimitError : public Error {
 public:
  using Error::Error;
};

// While alive, large allocations that would make allocator_held_bytes() exceed `bytes` throw
// MemoryLimitError (0 = no limit). Process-wide: the smallest limit of all live scopes, on any
// thread, applies to every allocation, so concurrent jobs share it; scopes may end in any order.
class ScopedMemoryLimit {
 public:
  explicit ScopedMemoryLimit(size_t bytes);
  ~ScopedMemoryLimit();
  ScopedMemoryLimit(const ScopedMemoryLimit&) = delete;
  ScopedMemoryLimit& operator=(const ScopedMemoryLimit&) = delete;

 private:
  size_t bytes_;
};

}  // namespace pup
