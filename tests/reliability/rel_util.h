#pragma once
// Child processes of the `puppeteer` binary with what the reliability tests need beyond
// tests/cli/cli_util.h: the exit status told apart from death by a signal, the peak resident set
// of the child alone (wait4's rusage), the wall time, and a handle to signal it while it runs.
#include <catch2/catch.hpp>

#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

namespace pup::test {

struct ChildResult {
  bool exited = false;   // normal exit (then `code`), else killed by `signal`
  int code = -1, signal = 0;
  long max_rss_kb = 0;
  bool timed_out = false;  // killed by wait() after its timeout
  double seconds = 0;
  std::string out;       // stdout and stderr together
};

class Child {
 public:
  // Starts `puppeteer args...` with stdout and stderr sent to `log`; `address_space` > 0 caps the
  // child's virtual memory (RLIMIT_AS, bytes), so an allocation blow-up fails instead of swapping.
  Child(const std::vector<std::string>& args, const std::filesystem::path& log, long long address_space = 0)
      : log_(log) {
    std::vector<std::string> argv{std::string(PUP_BINARY_DIR) + "/puppeteer"};
    argv.insert(argv.end(), args.begin(), args.end());
    t0_ = std::chrono::steady_clock::now();
    pid_ = ::fork();
    REQUIRE(pid_ >= 0);
    if (pid_ == 0) {
      int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (fd < 0) _exit(127);
      if (address_space > 0) {
        struct rlimit rl {rlim_t(address_space), rlim_t(address_space)};
        ::setrlimit(RLIMIT_AS, &rl);
      }
      ::dup2(fd, 1);
      ::dup2(fd, 2);
      std::vector<char*> p;
      for (auto& a : argv) p.push_back(a.data());
      p.push_back(nullptr);
      ::execv(p[0], p.data());
      _exit(127);
    }
  }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;
  ~Child() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  pid_t pid() const { return pid_; }
  bool running() const { return pid_ > 0 && ::kill(pid_, 0) == 0; }
  void signal(int sig) const { ::kill(pid_, sig); }
  // Waits for the exit; past `timeout_s` the child is killed (a hang is a failure, not a stuck suite).
  ChildResult wait(double timeout_s = 300) {
    ChildResult r;
    int st = 0;
    struct rusage ru {};
    for (;;) {
      pid_t got = ::wait4(pid_, &st, WNOHANG, &ru);
      REQUIRE(got >= 0);
      if (got == pid_) break;
      if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count() > timeout_s) {
        ::kill(pid_, SIGKILL);
        REQUIRE(::wait4(pid_, &st, 0, &ru) == pid_);
        r.timed_out = true;
        break;
      }
      ::usleep(2000);
    }
    pid_ = -1;
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
    r.max_rss_kb = ru.ru_maxrss;
    r.exited = WIFEXITED(st);
    if (r.exited) r.code = WEXITSTATUS(st);
    if (WIFSIGNALED(st)) r.signal = WTERMSIG(st);
    std::ifstream f(log_, std::ios::binary);
    r.out.assign(std::istreambuf_iterator<char>(f), {});
    return r;
  }

 private:
  pid_t pid_ = -1;
  std::filesystem::path log_;
  std::chrono::steady_clock::time_point t0_;
};

inline ChildResult run_puppeteer(const std::vector<std::string>& args, const std::filesystem::path& log,
                                 long long address_space = 0, double timeout_s = 300) {
  Child c(args, log, address_space);
  return c.wait(timeout_s);
}

// A folder private to this test process and tag, emptied first.
inline std::filesystem::path fresh_dir(const std::string& tag) {
  std::filesystem::path d =
      std::filesystem::temp_directory_path() / ("pup_rel_" + tag + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

inline std::vector<std::string> list_dir(const std::filesystem::path& d) {
  std::vector<std::string> names;
  for (const auto& e : std::filesystem::directory_iterator(d)) names.push_back(e.path().filename().string());
  return names;
}

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

// Builds with ASan reserve terabytes of shadow memory, so address-space limits cannot apply there.
#if defined(__SANITIZE_ADDRESS__)
constexpr bool kSanitized = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif
#else
constexpr bool kSanitized = false;
#endif

}  // namespace pup::test
