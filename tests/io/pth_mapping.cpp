// .pth storages as views of the file mapping: the torch.save fixtures' tensors point into a
// mapping of the file itself and equal the read-into-memory path bit for bit, two loads share the
// page-cache pages, and the CRC pass of load_weights reads the file without faulting the mapping.
#include <catch2/catch.hpp>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>

#include <unistd.h>

#include "core/pup.h"
#include "fixtures.h"
#include "io/file_bytes.h"
#include "io/pth.h"
#include "io/weights.h"
#include "page_residency.h"

using namespace pup;
using namespace pup::io;

namespace {

std::string pth_dir() { return pup::test::shared_dir() + "/fixtures/torch_pth/"; }

const char* kFiles[] = {"skeleton_tiny_fp32.pth", "skeleton_tiny_fp16.pth", "skeleton_tiny_fp32_legacy.pth",
                        "skinning_tiny_fp32.pth", "skinning_tiny_fp16.pth"};

// The bytes a tensor's view covers (all of these fixtures are contiguous from offset 0).
std::string raw(const Tensor& t) {
  const auto* p = static_cast<const char*>(t.raw_data());
  return std::string(p, size_t(t.numel()) * dtype_size(t.dtype()));
}

// Reads a byte of every 512 of every tensor, so their pages are faulted in.
volatile double g_sink = 0;
void touch(const TensorMap& m) {
  double s = 0;
  for (const auto& [n, t] : m) {
    const auto* p = static_cast<const uint8_t*>(t.raw_data());
    for (size_t k = 0, nb = size_t(t.numel()) * dtype_size(t.dtype()); k < nb; k += 512) s += p[k];
  }
  g_sink = g_sink + s;
}

struct TempCopy {
  std::string path;
  explicit TempCopy(const std::string& src, const std::string& tag) {
    path = (std::filesystem::temp_directory_path() / ("pup_h4_" + tag + "_" + std::to_string(::getpid()) + ".pth"))
               .string();
    std::filesystem::copy_file(src, path, std::filesystem::copy_options::overwrite_existing);
    std::filesystem::permissions(path, std::filesystem::perms::owner_read | std::filesystem::perms::owner_write);
  }
  ~TempCopy() { std::filesystem::remove(path); }
};

}  // namespace

TEST_CASE("io.pth_mapping: fixture tensors are views of the file mapping, equal to the read path bit for bit") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  for (const char* file : kFiles) {
    INFO(file);
    const std::string path = pth_dir() + file;
    PthCheckpoint mapped = load_pth(path);
    std::vector<uint8_t> bytes = read_file_bytes(path, "test");
    // The read path: the same parser over a heap copy of the file.
    auto heap = std::make_shared<std::vector<uint8_t>>(bytes);
    PthCheckpoint read = parse_pth(heap->data(), heap->size(), heap, "heap.pth");
    REQUIRE(mapped.tensors.size() == read.tensors.size());
    REQUIRE(mapped.order == read.order);

    std::vector<pup::test::MappingStats> maps = pup::test::file_mappings(path);
    REQUIRE(maps.size() == 1);
    const pup::test::MappingStats& m = maps[0];
    CHECK(m.end - m.start >= bytes.size());
    int64_t outside = 0;
    for (const auto& [name, t] : mapped.tensors) {
      INFO(name);
      const Tensor& r = read.tensors.at(name);
      REQUIRE(t.dtype() == r.dtype());
      REQUIRE(t.shape() == r.shape());
      CHECK(raw(t) == raw(r));
      if (!m.contains(t.raw_data())) ++outside;
      // A view of the mapping sits at the storage's offset in the file: its bytes are the file's.
      auto off = static_cast<const uint8_t*>(t.raw_data()) - reinterpret_cast<const uint8_t*>(m.start);
      if (m.contains(t.raw_data()))
        CHECK(std::memcmp(bytes.data() + off, t.raw_data(), size_t(t.numel()) * dtype_size(t.dtype())) == 0);
    }
    // torch.save aligns every zip storage to 64 bytes, so nothing is copied; a legacy file's
    // records follow 8-byte counts, so only its 1-byte and 8-byte-aligned storages can be views.
    if (mapped.format == "zip") CHECK(outside == 0);
    else CHECK(outside < int64_t(mapped.tensors.size()));
  }
}

TEST_CASE("io.pth_mapping: two loads of one checkpoint share the page-cache pages") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  const std::string path = pth_dir() + "skinning_tiny_fp32.pth";
  PthCheckpoint a = load_pth(path), b = load_pth(path);
  touch(a.tensors);
  touch(b.tensors);
  std::vector<pup::test::MappingStats> maps = pup::test::file_mappings(path);
  REQUIRE(maps.size() == 2);
  for (const auto& m : maps) {
    INFO("mapping at " << std::hex << m.start << std::dec << " rss " << m.rss_kb << " kB pss " << m.pss_kb);
    // Reading faulted most of the 6.7 MB in; every such page is the page cache's, mapped twice.
    CHECK(m.rss_kb > 4000);
    CHECK(m.private_dirty_kb == 0);
    CHECK(m.shared_clean_kb >= m.rss_kb - 64);
    // Proportional share: each mapping is charged about half of what it maps.
    CHECK(m.pss_kb < m.rss_kb * 6 / 10);
  }
  // A mapping differs from the other only in address: same values.
  for (const auto& [n, t] : a.tensors) CHECK(t.raw_data() != b.tensors.at(n).raw_data());
  CHECK(raw(a.tensors.at(a.order[0])) == raw(b.tensors.at(a.order[0])));
}

TEST_CASE("io.pth_mapping: load_weights checks every CRC by read, without faulting the storages in") {
  REQUIRE_SHARED_OR_SKIP("fixtures/torch_pth");
  const std::string src = pth_dir() + "skinning_tiny_fp32.pth";
  // Present storage pages, and all storage pages, of a load.
  auto residency = [](const TensorMap& w) {
    int64_t present = 0, pages = 0;
    for (const auto& [n, t] : w) {
      present += pup::test::resident_pages(t.raw_data(), size_t(t.numel()) * 4);
      pages += pup::test::page_count(t.raw_data(), size_t(t.numel()) * 4);
    }
    return std::make_pair(present, pages);
  };
  {
    // The parse itself reads the zip headers between the storages, and the kernel maps whole
    // page-cache folios around each such read: that part is the same with and without the CRC.
    auto [plain, pages] = residency(load_pth(src).tensors);
    auto [checked, pages2] = residency(load_weights(src));
    INFO(checked << " of " << pages << " storage pages present after the CRC pass, " << plain << " without it");
    REQUIRE(pages > 1000);
    CHECK(pages2 == pages);
    CHECK(checked <= plain + 16);
    TensorMap w = load_weights(src);
    touch(w);
    CHECK(residency(w).first == pages);  // the check can tell
  }
  // One flipped bit inside a storage's data: caught by load_weights, invisible to a plain load.
  TempCopy bad(src, "crc");
  PthCheckpoint ck = load_pth(src);
  const std::string victim = "blocks.0.self_attn_j.fn.to_q.weight";
  REQUIRE(ck.tensors.count(victim));
  std::vector<pup::test::MappingStats> maps = pup::test::file_mappings(src);
  REQUIRE(maps.size() == 1);
  const size_t off = size_t(static_cast<const uint8_t*>(ck.tensors.at(victim).raw_data()) -
                            reinterpret_cast<const uint8_t*>(maps[0].start)) + 100;
  {
    std::fstream f(bad.path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(std::streamoff(off));
    char c = 0;
    f.read(&c, 1);
    c = char(c ^ 0x10);
    f.seekp(std::streamoff(off));
    f.write(&c, 1);
  }
  CHECK_NOTHROW(load_pth(bad.path));
  CHECK_THROWS_WITH(load_weights(bad.path), Catch::Contains("CRC mismatch") && Catch::Contains(bad.path));
  CHECK_NOTHROW(load_weights(src));
}
