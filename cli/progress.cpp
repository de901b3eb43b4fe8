#include "cli/progress.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>

namespace pup::cli {

Progress::Progress(bool enabled)
    : enabled_(enabled && isatty(STDERR_FILENO)), start_(std::chrono::steady_clock::now()), last_(start_) {}

Progress::~Progress() { done(); }

void Progress::update(const std::string& stage, float fraction, const std::string& detail) {
  if (!enabled_) return;
  auto now = std::chrono::steady_clock::now();
  if (drawn_ && fraction < 1 && now - last_ < std::chrono::milliseconds(100)) return;
  last_ = now;
  double secs = std::chrono::duration<double>(now - start_).count();
  int width = 30, filled = int(fraction * float(width) + 0.5f);
  std::string bar(size_t(filled), '#');
  bar.resize(size_t(width), '.');
  char line[512];
  int n = std::snprintf(line, sizeof line, "%-22s [%s] %3d%%  %6.1fs%s%s", stage.c_str(), bar.c_str(),
                        int(fraction * 100), secs, detail.empty() ? "" : "  ", detail.c_str());
  size_t len = n < 0 ? 0 : std::min(size_t(n), sizeof line - 1);
  std::fprintf(stderr, "\r%s%*s", line, int(width_ > len ? width_ - len : 0), "");
  width_ = len;
  std::fflush(stderr);
  drawn_ = true;
}

void Progress::done() {
  if (enabled_ && drawn_) std::fprintf(stderr, "\n");
  drawn_ = false;
  width_ = 0;
}

}  // namespace pup::cli
