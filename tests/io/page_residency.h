#pragma once
// What the kernel says about this process's memory: which pages of a range are mapped in right
// now (/proc/self/pagemap) and the smaps counters of the mappings of one file. Linux only; the
// helpers return -1 / nothing when /proc cannot tell, and the tests then skip those checks.
#include <fcntl.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace pup::test {

// Pages of [p, p + n) present in this process's page table (bit 63 of each pagemap entry).
inline int64_t resident_pages(const void* p, size_t n) {
  if (n == 0) return 0;
  const uintptr_t ps = uintptr_t(::sysconf(_SC_PAGESIZE));
  const uintptr_t a = reinterpret_cast<uintptr_t>(p) / ps, b = (reinterpret_cast<uintptr_t>(p) + n - 1) / ps + 1;
  int fd = ::open("/proc/self/pagemap", O_RDONLY | O_CLOEXEC);
  if (fd < 0) return -1;
  int64_t count = 0;
  std::vector<uint64_t> buf(b - a);
  ssize_t got = ::pread(fd, buf.data(), buf.size() * 8, off_t(a * 8));
  ::close(fd);
  if (got != ssize_t(buf.size() * 8)) return -1;
  for (uint64_t v : buf) count += int64_t(v >> 63 & 1);
  return count;
}

inline int64_t page_count(const void* p, size_t n) {
  const uintptr_t ps = uintptr_t(::sysconf(_SC_PAGESIZE));
  if (n == 0) return 0;
  return int64_t((reinterpret_cast<uintptr_t>(p) + n - 1) / ps - reinterpret_cast<uintptr_t>(p) / ps + 1);
}

struct MappingStats {
  uintptr_t start = 0, end = 0;
  int64_t rss_kb = 0, pss_kb = 0, shared_clean_kb = 0, private_clean_kb = 0, private_dirty_kb = 0;
  bool contains(const void* p) const {
    auto q = reinterpret_cast<uintptr_t>(p);
    return q >= start && q < end;
  }
};

// Every mapping of `path` (compared as canonical paths) with its smaps counters.
inline std::vector<MappingStats> file_mappings(const std::string& path) {
  std::vector<MappingStats> out;
  std::error_code ec;
  const std::string want = std::filesystem::canonical(path, ec).string();
  std::ifstream f("/proc/self/smaps");
  std::string line;
  MappingStats* cur = nullptr;
  while (std::getline(f, line)) {
    unsigned long lo = 0, hi = 0;
    char perms[8] = {0};
    int name_at = -1;
    if (std::sscanf(line.c_str(), "%lx-%lx %7s %*s %*s %*s %n", &lo, &hi, perms, &name_at) == 3 && name_at > 0) {
      std::string name = line.substr(size_t(name_at));
      cur = nullptr;
      if (name == want) {
        out.push_back({uintptr_t(lo), uintptr_t(hi)});
        cur = &out.back();
      }
      continue;
    }
    if (!cur) continue;
    std::istringstream ls(line);
    std::string key;
    int64_t kb = 0;
    ls >> key >> kb;
    if (key == "Rss:") cur->rss_kb = kb;
    else if (key == "Pss:") cur->pss_kb = kb;
    else if (key == "Shared_Clean:") cur->shared_clean_kb = kb;
    else if (key == "Private_Clean:") cur->private_clean_kb = kb;
    else if (key == "Private_Dirty:") cur->private_dirty_kb = kb;
  }
  return out;
}

}  // namespace pup::test
