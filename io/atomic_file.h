#pragma once
// Writing files so that a reader never sees a half-written result: the bytes go to a temporary file
// in the destination's directory (same filesystem, so rename is atomic), are fsync'ed, and only
// then renamed over the destination. On any failure the temporary is removed and the destination
// is left exactly as it was.
#include <cstddef>
#include <functional>
#include <ostream>
#include <string>
#include <string_view>
#include <vector>

namespace pup::io {

// Where a writer callback sends its bytes (buffered; errors throw pup::Error naming the file).
class ByteSink {
 public:
  virtual ~ByteSink() = default;
  virtual void write(const void* data, size_t n) = 0;
  void write(std::string_view s) { write(s.data(), s.size()); }
};

struct AtomicWriteOptions {
  // Paths the content is derived from; writing onto any of them (same inode, via any spelling,
  // symlink or hard link) is refused, because replacing an input mid-pipeline loses it.
  std::vector<std::string> inputs;
};

void write_file_atomic(const std::string& path, std::string_view bytes,
                       const AtomicWriteOptions& opts = {});
void write_file_atomic(const std::string& path, const std::function<void(ByteSink&)>& writer,
                       const AtomicWriteOptions& opts = {});
// Text writers: the callback gets an std::ostream backed by the temporary file.
void write_text_atomic(const std::string& path, const std::function<void(std::ostream&)>& writer,
                       const AtomicWriteOptions& opts = {});

// True when both paths exist and name the same file (device + inode).
bool same_file(const std::string& a, const std::string& b);

// SIGINT, SIGTERM and SIGHUP handlers that unlink every temporary file a write_file_atomic call
// still has open, then re-raise the signal with its default action, so an interrupted run dies by
// that signal (a non-zero status) leaving neither a partial output nor a temporary behind.
// Destinations are only ever replaced by rename, so they hold the old or the new content. Call
// once, early in main; calling again is harmless.
void install_interrupt_handlers();

// How many temporaries are open right now (tests).
int live_temp_files();

}  // namespace pup::io
