#include "io/atomic_file.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <streambuf>

#include "core/error.h"

namespace pup::io {

namespace {

constexpr const char* kWhere = "write_file_atomic";

std::string errno_str() { return std::strerror(errno); }

class FdSink final : public ByteSink {
 public:
  FdSink(int fd, std::string path) : fd_(fd), path_(std::move(path)) { buf_.reserve(kCap); }
  void write(const void* data, size_t n) override {
    const char* p = static_cast<const char*>(data);
    if (buf_.size() + n > kCap) {
      flush();
      if (n >= kCap) {  // large blocks skip the buffer
        raw_write(p, n);
        return;
      }
    }
    buf_.insert(buf_.end(), p, p + n);
  }
  void flush() {
    raw_write(buf_.data(), buf_.size());
    buf_.clear();
  }

 private:
  static constexpr size_t kCap = size_t(1) << 20;
  void raw_write(const char* p, size_t n) {
    while (n > 0) {
      ssize_t w = ::write(fd_, p, n);
      if (w < 0 && errno == EINTR) continue;
      PUP_CHECK(w > 0, kWhere, "writing '", path_, "' failed: ", errno_str());
      p += w;
      n -= size_t(w);
    }
  }
  int fd_;
  std::string path_;
  std::vector<char> buf_;
};

// An ostream's bytes forwarded to a ByteSink (the sink buffers, so this one does not).
class SinkBuf final : public std::streambuf {
 public:
  explicit SinkBuf(ByteSink& s) : sink_(s) {}

 protected:
  int_type overflow(int_type c) override {
    if (c != traits_type::eof()) {
      char ch = traits_type::to_char_type(c);
      sink_.write(&ch, 1);
    }
    return traits_type::not_eof(c);
  }
  std::streamsize xsputn(const char* s, std::streamsize n) override {
    sink_.write(s, size_t(n));
    return n;
  }

 private:
  ByteSink& sink_;
};

// The live temporaries, readable from a signal handler: fixed storage (no allocation), a slot is
// published by its state flag only after its path is complete. A path too long for a slot is
// simply not registered (exception cleanup still covers it).
constexpr int kSlots = 64;
constexpr size_t kPathMax = 4096;
struct TempSlot {
  std::atomic<int> state{0};  // 0 free, 1 being filled, 2 live
  char path[kPathMax];
};
TempSlot g_slots[kSlots];

int register_temp(const std::string& path) {
  if (path.size() >= kPathMax) return -1;
  for (int i = 0; i < kSlots; ++i) {
    int expected = 0;
    if (!g_slots[i].state.compare_exchange_strong(expected, 1)) continue;
    std::memcpy(g_slots[i].path, path.c_str(), path.size() + 1);
    g_slots[i].state.store(2);
    return i;
  }
  return -1;
}

void unregister_temp(int slot) {
  if (slot >= 0) g_slots[slot].state.store(0);
}

// A slot released after its rename may still be unlinked by a handler racing with it: that
// unlink finds no file (the name is unique to this process and call) and does nothing.
void on_interrupt(int sig) {
  int saved = errno;
  for (TempSlot& s : g_slots)
    if (s.state.load() == 2) ::unlink(s.path);
  errno = saved;
  ::signal(sig, SIG_DFL);
  ::raise(sig);
}

std::string temp_name(const std::filesystem::path& target) {
  static std::atomic<uint64_t> counter{0};
  std::string name = ".";  // appended piecewise: GCC 12 warns falsely on "." + std::string
  name += target.filename().string();
  name += ".tmp-";
  name += std::to_string(::getpid());
  name += '-';
  name += std::to_string(counter.fetch_add(1));
  return (target.parent_path() / name).string();
}

}  // namespace

bool same_file(const std::string& a, const std::string& b) {
  struct stat sa, sb;
  if (::stat(a.c_str(), &sa) != 0 || ::stat(b.c_str(), &sb) != 0) return false;
  return sa.st_dev == sb.st_dev && sa.st_ino == sb.st_ino;
}

void write_file_atomic(const std::string& path, const std::function<void(ByteSink&)>& writer,
                       const AtomicWriteOptions& opts) {
  PUP_CHECK(!path.empty(), kWhere, "empty output path");
  for (const auto& in : opts.inputs)
    PUP_CHECK(!same_file(path, in), kWhere, "refusing to overwrite '", path,
              "': it is the same file as the input '", in, "'");
  std::filesystem::path target(path);
  if (target.parent_path().empty()) target = std::filesystem::path(".") / target;

  std::string tmp;
  int fd = -1, slot = -1;
  for (int attempt = 0; attempt < 100 && fd < 0; ++attempt) {
    tmp = temp_name(target);
    // Registered before it exists, so no instant passes where a signal would orphan it.
    slot = register_temp(tmp);
    fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd < 0) {
      int e = errno;
      unregister_temp(slot);
      slot = -1;
      errno = e;
      if (e != EEXIST) break;
    }
  }
  PUP_CHECK(fd >= 0, kWhere, "cannot create a temporary file next to '", path, "': ", errno_str());

  try {
    // A replaced file keeps its permissions, as an in-place write would.
    struct stat st;
    if (::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode)) ::fchmod(fd, st.st_mode & 07777);
    FdSink sink(fd, path);
    writer(sink);
    sink.flush();
    PUP_CHECK(::fsync(fd) == 0, kWhere, "fsync of '", path, "' failed: ", errno_str());
    int rc = ::close(fd);
    fd = -1;
    PUP_CHECK(rc == 0, kWhere, "closing '", path, "' failed: ", errno_str());
    PUP_CHECK(::rename(tmp.c_str(), path.c_str()) == 0, kWhere, "cannot rename the temporary file to '",
              path, "': ", errno_str());
    unregister_temp(slot);
  } catch (...) {
    if (fd >= 0) ::close(fd);
    ::unlink(tmp.c_str());
    unregister_temp(slot);
    throw;
  }
  // Makes the rename itself durable; best effort (some filesystems refuse fsync on directories).
  int dfd = ::open(target.parent_path().c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
}

void install_interrupt_handlers() {
  struct sigaction sa;
  std::memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_interrupt;
  sigemptyset(&sa.sa_mask);
  // The other interrupt signals wait while one handler runs, so cleanup is not re-entered.
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) sigaddset(&sa.sa_mask, sig);
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) {
    struct sigaction old;
    // A signal the parent told us to ignore (nohup, background jobs) stays ignored.
    if (::sigaction(sig, nullptr, &old) == 0 && old.sa_handler == SIG_IGN) continue;
    ::sigaction(sig, &sa, nullptr);
  }
}

int live_temp_files() {
  int n = 0;
  for (const TempSlot& s : g_slots) n += s.state.load() == 2;
  return n;
}

void write_file_atomic(const std::string& path, std::string_view bytes, const AtomicWriteOptions& opts) {
  write_file_atomic(path, [bytes](ByteSink& s) { s.write(bytes.data(), bytes.size()); }, opts);
}

void write_text_atomic(const std::string& path, const std::function<void(std::ostream&)>& writer,
                       const AtomicWriteOptions& opts) {
  write_file_atomic(
      path,
      [&writer, &path](ByteSink& s) {
        SinkBuf buf(s);
        std::ostream os(&buf);
        os.exceptions(std::ios::badbit);  // the sink's own error reaches the caller, not a flag
        writer(os);
        os.flush();
        PUP_CHECK(!os.bad(), kWhere, "text writer for '", path, "' left the stream in a bad state");
      },
      opts);
}

}  // namespace pup::io
