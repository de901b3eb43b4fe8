#pragma once
// One progress line on stderr for long jobs: redrawn in place, shown only on a terminal and not
// with --quiet, so logs and pipes stay clean.
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

#include "rig/skeleton_decode.h"

namespace pup::cli {

class Progress {
 public:
  explicit Progress(bool enabled);
  ~Progress();
  // `stage` names the step; `fraction` is in [0, 1] for that step; `detail` follows the bar.
  void update(const std::string& stage, float fraction, const std::string& detail = "");
  void done();
  bool enabled() const { return enabled_; }

 private:
  bool enabled_;
  bool drawn_ = false;
  size_t width_ = 0;  // of the last line drawn, to blank what a shorter one leaves behind
  std::chrono::steady_clock::time_point start_, last_;
};

// The decode detail of the progress line: "120 tokens (30 joints), 41 ms/token, ETA <= 52 s".
// The ETA runs to the budget: decoding usually stops at <eos> well before, so it is an upper
// bound. ms_per_token <= 0 (no step timed yet) leaves the rate and the ETA out.
inline std::string decode_progress_text(int64_t tokens, int64_t joints, int64_t budget, double ms_per_token,
                                        const char* unit = "joints") {
  char b[160];
  int n = std::snprintf(b, sizeof b, "%lld tokens (%lld %s)", (long long)tokens, (long long)joints, unit);
  if (ms_per_token > 0 && n > 0 && size_t(n) < sizeof b) {
    const double eta = double(budget > tokens ? budget - tokens : 0) * ms_per_token / 1000.0;
    std::snprintf(b + n, sizeof b - size_t(n), ", %.*f ms/token, ETA <= %.0f s", ms_per_token < 10 ? 1 : 0,
                  ms_per_token, eta);
  }
  return b;
}

// Draws SkeletonGPT's decode on a Progress: the fraction of the budget with
// decode_progress_text, the rate measured from the first token on (the prefill comes before it).
// Hand on_token() to rig::SkeletonOptions::decode_progress and route the plain "decoding"
// fractions through stage() so the two do not fight over the line.
class DecodeMeter {
 public:
  DecodeMeter(Progress& p, std::string label, const char* unit) : p_(p), label_(std::move(label)), unit_(unit) {}
  void on_token(const rig::DecodeProgress& d) {
    auto now = std::chrono::steady_clock::now();
    if (d.step <= 1) first_ = now;
    const double ms = d.step > 1 ? std::chrono::duration<double, std::milli>(now - first_).count() / double(d.step - 1) : 0;
    detail_ = decode_progress_text(d.step, d.groups, d.max_steps, ms, unit_);
    p_.update(label_, d.max_steps > 0 ? float(d.step) / float(d.max_steps) : 0.0f, detail_);
  }
  // The plain callback of one stage of the job.
  void stage(const std::string& label, const std::string& stage, float f) {
    if (stage == "decoding" && f < 1) return;  // on_token draws these, with the detail
    p_.update(label, f, stage == "decoding" ? detail_ : std::string());
  }

 private:
  Progress& p_;
  std::string label_;
  const char* unit_;
  std::string detail_;
  std::chrono::steady_clock::time_point first_;
};

}  // namespace pup::cli
