#pragma once
// Tensor memory. Large blocks are cached after release and handed out again, because on these VMs
// a fresh 100 MB block costs ~0.7 s of page faults while reusing one costs nothing: a model's
// forward allocates the same activation sizes every call. Fresh large blocks are mapped pages,
// zero without being touched, so a zero-initialised 700 MB parameter set that a checkpoint then
// replaces costs no page faults at all. Small blocks go straight to the heap.
#include <cstddef>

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

}  // namespace pup
