// The allocator's accounting of large blocks and the scoped limit the embedding API's
// memory_budget relies on: counts follow allocation and release (cached reuse included), a block
// over the limit throws MemoryLimitError and leaves the count unchanged, nested limits keep the
// tightest and restore on exit, small blocks are never refused.
#include <catch2/catch.hpp>

#include "core/allocator.h"

using namespace pup;

TEST_CASE("core.allocator: held and peak bytes follow the large blocks") {
  allocator_trim();
  const size_t base = allocator_held_bytes();
  Block a = alloc_block(size_t(3) << 20);
  CHECK(allocator_held_bytes() == base + a.capacity);
  CHECK(a.capacity >= size_t(3) << 20);
  allocator_reset_peak();
  Block b = alloc_block(size_t(2) << 20);
  const size_t both = base + a.capacity + b.capacity;
  CHECK(allocator_held_bytes() == both);
  free_block(b);
  CHECK(allocator_held_bytes() == base + a.capacity);
  CHECK(allocator_peak_bytes() == both);
  // A cached block handed out again counts again.
  Block c = alloc_block(size_t(2) << 20);
  CHECK(allocator_stats().hits >= 1);
  CHECK(allocator_held_bytes() == both);
  free_block(c);
  free_block(a);
  CHECK(allocator_held_bytes() == base);
  // Small blocks are not counted.
  Block s = alloc_block(1000);
  CHECK(allocator_held_bytes() == base);
  free_block(s);
}

TEST_CASE("core.allocator: a scoped limit refuses blocks over it and nests") {
  allocator_trim();
  const size_t base = allocator_held_bytes();
  {
    ScopedMemoryLimit limit(base + (size_t(4) << 20));
    Block a = alloc_block(size_t(3) << 20);
    try {
      (void)alloc_block(size_t(2) << 20);
      FAIL("no MemoryLimitError");
    } catch (const MemoryLimitError& e) {
      CHECK(std::string(e.what()).find("memory budget exceeded") != std::string::npos);
    }
    CHECK(allocator_held_bytes() == base + a.capacity);
    Block small = alloc_block(100000);  // below the large-block size: never refused
    free_block(small);
    {
      ScopedMemoryLimit looser(size_t(1) << 40);  // a looser inner limit does not lift the outer one
      CHECK_THROWS_AS(alloc_block(size_t(2) << 20), MemoryLimitError);
      ScopedMemoryLimit tighter(base + a.capacity);
      CHECK_THROWS_AS(alloc_block(size_t(1) << 20), MemoryLimitError);
    }
    CHECK_THROWS_AS(alloc_block(size_t(2) << 20), MemoryLimitError);
    free_block(a);
    Block again = alloc_block(size_t(2) << 20);  // room again once released
    free_block(again);
  }
  Block big = alloc_block(size_t(8) << 20);  // no limit after the scope
  CHECK(big.capacity >= size_t(8) << 20);
  free_block(big);
  CHECK(allocator_held_bytes() == base);
}

TEST_CASE("core.allocator: limits of concurrent scopes may end in any order") {
  allocator_trim();
  const size_t base = allocator_held_bytes();
  auto* a = new ScopedMemoryLimit(base + (size_t(64) << 20));
  auto* b = new ScopedMemoryLimit(base + (size_t(4) << 20));
  CHECK_THROWS_AS(alloc_block(size_t(8) << 20), MemoryLimitError);
  delete a;  // the first scope ends before the second: the second's limit still holds
  CHECK_THROWS_AS(alloc_block(size_t(8) << 20), MemoryLimitError);
  delete b;  // and nothing is left behind
  Block big = alloc_block(size_t(80) << 20);
  free_block(big);
  CHECK(allocator_held_bytes() == base);
}
