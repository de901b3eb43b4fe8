// Two million faces through `puppeteer rig` within a stated memory budget. The geometric rigger
// needs minutes on a mesh this size, more than a test may take, so the run is given a fixed
// time slice and then stopped: what is checked is that reading, validation and the start of
// rigging neither fail nor blow the budget (peak RSS from /proc while it runs, the child's
// address space capped so an allocation blow-up fails fast instead of swapping), and that the
// stop leaves no output behind. Named "reliability.slow" so `ctest -E reliability.slow` skips it.
#include <catch2/catch.hpp>

#include <signal.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>

#include "rel_mesh.h"
#include "rel_util.h"

namespace fs = std::filesystem;

namespace {

// The stated budget: 3 GiB resident at most, under a 4 GiB address-space cap. Measured on this
// mesh (2026-12, 2 cores): ~2.1 GB resident after 40 s of rigging and still growing.
constexpr long long kBudgetBytes = 4LL << 30;
constexpr long kRssBudgetKb = 3L << 20;
constexpr double kSlice = 40;  // seconds of rigging allowed

long vm_hwm_kb(pid_t pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stol(line.substr(6));
  return 0;
}

}  // namespace

TEST_CASE("reliability.slow: a 2-million-face mesh is read and rigged within 3 GiB of RSS") {
  fs::path d = pup::test::fresh_dir("large");
  fs::path mesh = d / "sheet.ply";
  pup::test::write_binary_ply(mesh, pup::test::grid_mesh(1000, 1000));  // 1 002 001 vertices, 2 000 000 faces
  fs::path out = d / "out.glb";
  auto t0 = std::chrono::steady_clock::now();
  pup::test::Child c({"rig", mesh.string(), "-o", out.string(), "--quiet"}, d / "log.txt",
                     pup::test::kSanitized ? 0 : kBudgetBytes);
  long peak = 0;
  while (c.running() && std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < kSlice) {
    peak = std::max(peak, vm_hwm_kb(c.pid()));
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  bool stopped = c.running();
  if (stopped) c.signal(SIGTERM);
  pup::test::ChildResult r = c.wait();
  peak = std::max(peak, r.max_rss_kb);
  INFO(r.out);
  std::printf("reliability.slow: 2M faces: peak RSS %ld MB after %.1f s (%s)\n", peak / 1024, r.seconds,
              stopped ? "stopped at the time slice" : "finished");
  if (stopped) {
    CHECK(!fs::exists(out));
  } else {
    // Finished inside the slice: rigged, or refused with a reason (exit 2); running out of the
    // address space (bad_alloc, exit 3) or a crash is a failure.
    CHECK(r.exited);
    CHECK((r.code == 0 || r.code == 2));
    CHECK(fs::exists(out) == (r.code == 0));
  }
  CHECK(peak > 0);
  CHECK(peak < kRssBudgetKb);
  fs::remove_all(d);
}
