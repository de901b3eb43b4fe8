#pragma once
// One progress line on stderr for long jobs: redrawn in place, shown only on a terminal and not
// with --quiet, so logs and pipes stay clean.
#include <chrono>
#include <string>

namespace pup::cli {

class Progress {
 public:
  explicit Progress(bool enabled);
  ~Progress();
  // `stage` names the step; `fraction` is in [0, 1] for that step.
  void update(const std::string& stage, float fraction);
  void done();

 private:
  bool enabled_;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point start_, last_;
};

}  // namespace pup::cli
