#pragma once
// What the end-to-end benches share: the real asset they run on, and per-part wall and CPU times
// reported as benchmark counters (on a shared machine the CPU time is the steadier figure).
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <chrono>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <string>

namespace pup::bench {

// PUP_BENCH_ASSET, else CesiumMan from ../shared next to the working directory or the checkout.
inline std::string asset_path() {
  const char* e = std::getenv("PUP_BENCH_ASSET");
  if (e && *e) return e;
  const std::string rel = "../shared/assets/CesiumMan/CesiumMan.glb";
  if (std::filesystem::exists(rel)) return rel;
  return std::string(PUP_SOURCE_DIR) + "/" + rel;
}

inline double cpu_ms() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) * 1e3 + double(ts.tv_nsec) * 1e-6;
}

inline double maxrss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return double(u.ru_maxrss) / 1024.0;
}

// Wall and CPU milliseconds of one part into counters <name>_ms and <name>_cpu_ms.
struct Timer {
  benchmark::State& st;
  template <class F>
  auto operator()(const char* name, F&& f) {
    auto t0 = std::chrono::steady_clock::now();
    double c0 = cpu_ms();
    auto r = f();
    st.counters[std::string(name) + "_ms"] =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    st.counters[std::string(name) + "_cpu_ms"] = cpu_ms() - c0;
    return r;
  }
};

}  // namespace pup::bench
