#include "core/allocator.h"

#include <atomic>
#include <cstdlib>
#include <map>
#include <set>
#include <mutex>

#include <sys/mman.h>

#include "core/error.h"

namespace pup {

namespace {

constexpr size_t kLarge = size_t(1) << 20;       // below this: plain aligned_alloc/free
constexpr size_t kCacheLimit = size_t(2) << 30;  // never keep more than 2 GiB idle

// Size classes of 1/8 of the enclosing power of two (at most 12.5 % slack), so a request finds a
// cached block of exactly its class.
size_t size_class(size_t n) {
  size_t p = 1;
  while (p < n) p <<= 1;
  size_t step = std::max<size_t>(p / 8, 64);
  return (n + step - 1) / step * step;
}

struct Cache {
  std::mutex mu;
  std::multimap<size_t, void*> free;
  AllocatorStats stats;
};

Cache& cache() {
  static Cache* c = new Cache;  // never destroyed: tensors may be freed during static teardown
  return *c;
}

// Constant-initialised atomics: usable from any static constructor or destructor.
std::atomic<size_t> g_held{0}, g_peak{0}, g_limit{0};

// Counts `cap` as held, or throws when the active limit forbids it.
void take(size_t cap) {
  const size_t now = g_held.fetch_add(cap) + cap;
  const size_t limit = g_limit.load();
  if (limit > 0 && now > limit) {
    g_held.fetch_sub(cap);
    throw MemoryLimitError(str("[alloc] memory budget exceeded: a block of ", cap, " bytes would hold ", now,
                               " bytes of tensors, budget ", limit, " bytes"));
  }
  size_t peak = g_peak.load();
  while (now > peak && !g_peak.compare_exchange_weak(peak, now)) {
  }
}

void* raw_alloc(size_t cap) {
  void* p = std::aligned_alloc(64, cap);
  PUP_CHECK(p != nullptr, "alloc", "out of memory: could not allocate ", cap, " bytes");
  return p;
}

void* map_pages(size_t cap) {
  void* p = mmap(nullptr, cap, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  PUP_CHECK(p != MAP_FAILED, "alloc", "out of memory: could not map ", cap, " bytes");
  return p;
}

}  // namespace

Block alloc_block(size_t nbytes) {
  size_t n = (std::max<size_t>(nbytes, 1) + 63) & ~size_t(63);
  if (n < kLarge) return {raw_alloc(n), n, false};
  size_t cap = size_class(n);
  take(cap);
  Cache& c = cache();
  {
    std::lock_guard<std::mutex> lock(c.mu);
    auto it = c.free.find(cap);
    if (it != c.free.end()) {
      void* p = it->second;
      c.free.erase(it);
      c.stats.cached_bytes -= cap;
      ++c.stats.hits;
      return {p, cap, false};
    }
    ++c.stats.misses;
  }
  try {
    return {map_pages(cap), cap, true};
  } catch (...) {
    g_held.fetch_sub(cap);
    throw;
  }
}

void free_block(Block b) {
  if (!b.ptr) return;
  if (b.capacity < kLarge) {
    std::free(b.ptr);
    return;
  }
  g_held.fetch_sub(b.capacity);
  Cache& c = cache();
  std::lock_guard<std::mutex> lock(c.mu);
  if (c.stats.cached_bytes + b.capacity > kCacheLimit) {
    munmap(b.ptr, b.capacity);
    return;
  }
  c.free.emplace(b.capacity, b.ptr);
  c.stats.cached_bytes += b.capacity;
}

AllocatorStats allocator_stats() {
  Cache& c = cache();
  std::lock_guard<std::mutex> lock(c.mu);
  return c.stats;
}

void allocator_trim() {
  Cache& c = cache();
  std::lock_guard<std::mutex> lock(c.mu);
  for (auto& [cap, p] : c.free) munmap(p, cap);
  c.free.clear();
  c.stats.cached_bytes = 0;
}

size_t allocator_held_bytes() { return g_held.load(); }
size_t allocator_peak_bytes() { return g_peak.load(); }
void allocator_reset_peak() { g_peak.store(g_held.load()); }

namespace {

// The active limits of every thread; scopes may end in any order (concurrent calls), so the
// effective limit is recomputed as the smallest still active rather than restored.
struct Limits {
  std::mutex mu;
  std::multiset<size_t> active;
};

Limits& limits() {
  static Limits* l = new Limits;  // never destroyed, like the cache
  return *l;
}

void update_limit(Limits& l) { g_limit.store(l.active.empty() ? 0 : *l.active.begin()); }

}  // namespace

ScopedMemoryLimit::ScopedMemoryLimit(size_t bytes) : bytes_(bytes) {
  if (bytes_ == 0) return;
  Limits& l = limits();
  std::lock_guard<std::mutex> lock(l.mu);
  l.active.insert(bytes_);
  update_limit(l);
}

ScopedMemoryLimit::~ScopedMemoryLimit() {
  if (bytes_ == 0) return;
  Limits& l = limits();
  std::lock_guard<std::mutex> lock(l.mu);
  l.active.erase(l.active.find(bytes_));
  update_limit(l);
}

}  // namespace pup
