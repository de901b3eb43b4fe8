// Nothing lost: an interrupted write leaves neither a partial output nor a temporary file, an
// interrupted run exits non-zero, and outputs never replace inputs.
//
// Library level, deterministic: a child process blocks inside write_file_atomic's writer (the
// temporary exists, half written) and is sent the signal there. CLI level: `puppeteer rig` must
// have the handlers installed (its /proc status shows SIGINT and SIGTERM caught), and SIGTERM
// mid-run leaves the output folder as it was.
#include <catch2/catch.hpp>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include "core/error.h"
#include "io/atomic_file.h"
#include "rel_mesh.h"
#include "rel_util.h"

namespace fs = std::filesystem;
using pup::test::list_dir;

namespace {

// Forks a child that (optionally) installs the handlers, starts an atomic write of `target`,
// writes 1 MiB, reports through a pipe and waits to be killed. Returns the wait status.
int interrupted_write(const fs::path& target, int sig, bool handlers) {
  int fds[2];
  REQUIRE(::pipe(fds) == 0);
  pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::close(fds[0]);
    // The test runner's own crash handlers are inherited through fork: back to a plain process.
    for (int s : {SIGINT, SIGTERM, SIGHUP}) ::signal(s, SIG_DFL);
    if (handlers) pup::io::install_interrupt_handlers();
    try {
      pup::io::write_file_atomic(target.string(), [&](pup::io::ByteSink& s) {
        std::string chunk(1 << 20, 'x');
        s.write(chunk.data(), chunk.size());
        s.write(chunk.data(), chunk.size());  // past the sink's buffer: bytes are on disk
        char ready = 'r';
        if (::write(fds[1], &ready, 1) != 1) _exit(10);
        for (;;) ::pause();
      });
    } catch (...) {
    }
    _exit(11);  // not reached: the signal ends the process
  }
  ::close(fds[1]);
  char c = 0;
  REQUIRE(::read(fds[0], &c, 1) == 1);
  ::close(fds[0]);
  ::kill(pid, sig);
  int st = 0;
  REQUIRE(::waitpid(pid, &st, 0) == pid);
  return st;
}

fs::path big_mesh() {
  // Enough work that the run is still going when the test signals it (45 000 triangles: seconds of rigging).
  static fs::path p = [] {
    fs::path q = pup::test::fresh_dir("interrupt_mesh") / "sheet.ply";
    pup::test::write_binary_ply(q, pup::test::grid_mesh(150, 150));
    return q;
  }();
  return p;
}

// True once the child runs the puppeteer binary itself (between fork and exec it is a copy of
// this test process, whose own handlers would show up in its signal mask).
bool execed(pid_t pid) {
  std::error_code ec;
  fs::path exe = fs::read_symlink("/proc/" + std::to_string(pid) + "/exe", ec);
  return !ec && exe.filename() == "puppeteer";
}

// The caught-signal mask of a running process, from /proc/<pid>/status.
unsigned long long caught_signals(pid_t pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("SigCgt:", 0) == 0) return std::stoull(line.substr(7), nullptr, 16);
  return 0;
}

bool caught(unsigned long long mask, int sig) { return (mask >> (sig - 1)) & 1ULL; }

}  // namespace

TEST_CASE("reliability.interrupt: SIGTERM or SIGINT during an atomic write removes the temporary") {
  for (int sig : {SIGTERM, SIGINT}) {
    INFO("signal " << sig);
    fs::path d = pup::test::fresh_dir("interrupt_lib");
    fs::path target = d / "out.glb";
    std::ofstream(target) << "previous content";
    int st = interrupted_write(target, sig, true);
    CHECK(WIFSIGNALED(st));  // died by the signal itself: a non-zero status for any shell
    CHECK((WIFSIGNALED(st) && WTERMSIG(st) == sig));
    CHECK(list_dir(d) == std::vector<std::string>{"out.glb"});
    CHECK(pup::test::slurp(target) == "previous content");
  }
}

TEST_CASE("reliability.interrupt: without the handlers the same signal orphans the temporary") {
  // The control for the test above: proves it observes the handler, not an accident of timing.
  fs::path d = pup::test::fresh_dir("interrupt_ctl");
  int st = interrupted_write(d / "out.glb", SIGTERM, false);
  CHECK(WIFSIGNALED(st));
  std::vector<std::string> names = list_dir(d);
  REQUIRE(names.size() == 1);
  CHECK(names[0].rfind(".out.glb.tmp-", 0) == 0);
}

TEST_CASE("reliability.interrupt: an ignored SIGHUP stays ignored, handlers are idempotent") {
  pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::signal(SIGHUP, SIG_IGN);
    pup::io::install_interrupt_handlers();
    pup::io::install_interrupt_handlers();
    ::raise(SIGHUP);  // ignored: the child carries on
    struct sigaction sa;
    ::sigaction(SIGTERM, nullptr, &sa);
    _exit(sa.sa_handler != SIG_DFL && sa.sa_handler != SIG_IGN ? 0 : 1);
  }
  int st = 0;
  REQUIRE(::waitpid(pid, &st, 0) == pid);
  CHECK(WIFEXITED(st));
  CHECK(WEXITSTATUS(st) == 0);
}

TEST_CASE("reliability.interrupt: a failed write leaves no temporary registered") {
  fs::path d = pup::test::fresh_dir("interrupt_reg");
  int before = pup::io::live_temp_files();
  CHECK_THROWS_AS(pup::io::write_file_atomic((d / "x.bin").string(),
                                             [](pup::io::ByteSink&) { throw pup::Error("[test] writer failed"); }),
                  pup::Error);
  pup::io::write_file_atomic((d / "y.bin").string(), "ok");
  CHECK(pup::io::live_temp_files() == before);
  CHECK(list_dir(d) == std::vector<std::string>{"y.bin"});
}

TEST_CASE("reliability.interrupt: SIGTERM to a running puppeteer rig leaves no output and exits non-zero") {
  fs::path mesh = big_mesh();
  fs::path d = pup::test::fresh_dir("interrupt_cli");
  pup::test::Child c({"rig", mesh.string(), "-o", (d / "out.glb").string(), "--rig-txt", (d / "out.txt").string(),
                      "--quiet"},
                     d.parent_path() / ("interrupt_cli_" + std::to_string(::getpid()) + ".log"));
  // The handlers are installed first thing in main: wait for the exec to get there.
  unsigned long long mask = 0;
  for (int i = 0; i < 400 && c.running(); ++i) {
    if (execed(c.pid())) {
      mask = caught_signals(c.pid());
      if (caught(mask, SIGTERM)) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  CHECK(caught(mask, SIGTERM));
  CHECK(caught(mask, SIGINT));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  REQUIRE(c.running());  // still reading or rigging: the signal lands mid-run
  c.signal(SIGTERM);
  pup::test::ChildResult r = c.wait();
  INFO(r.out);
  CHECK(!(r.exited && r.code == 0));
  CHECK(list_dir(d).empty());
}

TEST_CASE("reliability.interrupt: SIGTERM while the GLB is being written leaves no temporary") {
  // Opportunistic on timing (the write is a short window), so it retries; every attempt that
  // lands inside the window must leave the folder clean, and at least one attempt must land.
  fs::path mesh = big_mesh();
  int landed = 0;
  for (int attempt = 0; attempt < 3 && landed == 0; ++attempt) {
    fs::path d = pup::test::fresh_dir("interrupt_write");
    pup::test::Child c({"rig", mesh.string(), "-o", (d / "out.glb").string(), "--quiet"},
                       d.parent_path() / ("interrupt_write_" + std::to_string(::getpid()) + ".log"));
    bool seen = false;
    while (c.running() && !seen) {
      for (const auto& e : fs::directory_iterator(d))
        if (e.path().filename().string().rfind(".out.glb.tmp-", 0) == 0) seen = true;
      if (!seen) std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    if (seen) c.signal(SIGTERM);
    pup::test::ChildResult r = c.wait();
    INFO(r.out);
    if (!seen || (r.exited && r.code == 0)) continue;  // finished before the signal arrived
    ++landed;
    CHECK(list_dir(d).empty());
  }
  CHECK(landed > 0);
}

TEST_CASE("reliability.interrupt: outputs never replace inputs, by any name") {
  fs::path d = pup::test::fresh_dir("nolost");
  fs::path in = d / "in.obj";
  pup::test::write_obj(in, pup::test::grid_mesh(4, 4));
  std::string original = pup::test::slurp(in);
  fs::create_symlink(in, d / "link.obj");
  fs::create_hard_link(in, d / "hard.obj");
  auto rig = [&](std::vector<std::string> extra) {
    std::vector<std::string> args{"rig", in.string(), "--quiet"};
    args.insert(args.end(), extra.begin(), extra.end());
    return pup::test::run_puppeteer(args, d.parent_path() / ("nolost_" + std::to_string(::getpid()) + ".log"));
  };
  for (const std::string& out : {in.string(), (d / "link.obj").string(), (d / "hard.obj").string(),
                                 (d / "." / "in.obj").string()}) {
    pup::test::ChildResult r = rig({"-o", out});
    INFO(out << "\n" << r.out);
    CHECK(r.code == 2);
    CHECK(r.out.find("refusing to overwrite") != std::string::npos);
  }
  // The rig txt may not replace the mesh, nor the GLB just written.
  pup::test::ChildResult r = rig({"-o", (d / "out.glb").string(), "--rig-txt", in.string()});
  CHECK(r.code == 2);
  r = rig({"-o", (d / "out.glb").string(), "--rig-txt", (d / "out.glb").string()});
  CHECK(r.code == 2);
  CHECK(pup::test::slurp(in) == original);
  CHECK(fs::is_symlink(d / "link.obj"));
}
