// Peak memory of the neural jobs at full size, per weight precision: one fresh child process per
// configuration (exec'd, so nothing of the parent's heap counts), its peak RSS from wait4's
// ru_maxrss, and the shared/private split of its RSS from /proc/self/smaps_rollup.
//
//   bench_memory [--dir DIR] [--points N] [--tokens N] [--only skeleton|skin|pth]
//
// The first run writes full-size checkpoints with random weights (SkeletonGPT joint-token:
// Michelangelo + OPT-350M decoder; SkinningNetStacked at the official size) as safetensors into
// DIR (default $TMPDIR/pup_memory) and reuses them afterwards. Jobs:
//   skeleton  load, Michelangelo encoder on 8192 points, prefill of the 257 prefix rows, N decode
//             steps (default 50) on the KV cache
//   skin      load, one forward at N points (default 8192) x 70 joint slots
//   pth       the torch.save fixtures (../shared/fixtures/torch_pth) loaded by two processes at
//             once: the mapping is charged half to each (Pss), the rest is the page cache's
// "x2" rows run two identical children at once and measure both at a common point, so the
// shared part of their RSS is what the page cache holds once for both.
// Not a Google Benchmark: it defines main (benchmark_main is not pulled in).
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "core/pup.h"
#include "io/neural_models.h"
#include "io/pth.h"
#include "io/safetensors.h"
#include "io/weights.h"
#include "nn/skeleton_gpt.h"
#include "nn/skinning_model.h"

using namespace pup;

namespace {

struct Rollup {
  double rss = 0, pss = 0, shared = 0, priv = 0, anon = 0;  // MB
};

Rollup rollup() {
  Rollup r;
  std::ifstream f("/proc/self/smaps_rollup");
  std::string key;
  double kb = 0;
  std::string line;
  while (std::getline(f, line)) {
    std::istringstream ls(line);
    if (!(ls >> key >> kb)) continue;
    if (key == "Rss:") r.rss = kb / 1024;
    else if (key == "Pss:") r.pss = kb / 1024;
    else if (key == "Shared_Clean:" || key == "Shared_Dirty:") r.shared += kb / 1024;
    else if (key == "Private_Clean:" || key == "Private_Dirty:") r.priv += kb / 1024;
    else if (key == "Anonymous:") r.anon = kb / 1024;
  }
  return r;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// ---- checkpoints with random weights --------------------------------------------------------

void fill_random(nn::ParamRegistry& reg, uint64_t seed) {
  Generator g(seed);
  for (auto& [name, t] : reg.named_parameters()) {
    const bool norm = name.find("norm") != std::string::npos || name.find("ln_") != std::string::npos;
    const bool table = name.find("embed") != std::string::npos || name.find("query") != std::string::npos;
    if (t.dim() == 1 && norm && name.find(".weight") != std::string::npos) {
      copy_into(t, ones(t.shape()));
    } else if (t.dim() <= 1) {
      copy_into(t, uniform(t.shape(), -0.05, 0.05, g));
    } else {
      const double sd = table ? 1.0 : 1.0 / std::sqrt(double(t.numel() / t.size(0)));
      copy_into(t, normal(t.shape(), 0.0, sd, g));
    }
  }
}

void write_skeleton(const std::string& path) {
  auto m = std::make_unique<nn::SkeletonGPT>(nn::SkeletonGPTConfig::joint_token());
  fill_random(m->registry, 1);
  io::write_safetensors(path, m->registry.state_dict(), {{"puppeteer.variant", "skeleton-joint"}});
}

void write_skin(const std::string& path) {
  auto m = std::make_unique<nn::SkinningModel>();
  fill_random(m->registry, 2);
  io::write_safetensors(path, m->registry.state_dict());
}

// ---- child jobs ------------------------------------------------------------------------------

struct Barrier {  // a child reports "ready" on fd `up` and waits for a byte on fd `down`
  int up = -1, down = -1;
  void wait() const {
    if (up < 0) return;
    char c = 'r';
    if (::write(up, &c, 1) != 1) return;
    if (::read(down, &c, 1) != 1) return;
  }
};

void report(const char* stage, const Rollup& r) {
  std::printf("%s rss=%.1f pss=%.1f shared=%.1f private=%.1f anon=%.1f\n", stage, r.rss, r.pss, r.shared, r.priv,
              r.anon);
}

int child_skeleton(const std::string& path, nn::Precision p, bool release, int tokens, const Barrier& bar) {
  auto t0 = std::chrono::steady_clock::now();
  nn::PrecisionOptions o;
  o.release_f32 = release;
  io::SkeletonModel m = io::load_skeleton_model(path, "bench_memory", p, o);
  std::printf("load_s %.2f\n", seconds_since(t0));
  report("after_load", rollup());
  NoGrad ng;
  Generator g(5);
  Tensor pts = uniform({1, 8192, 3}, -0.9, 0.9, g), nrm = normal({1, 8192, 3}, 0, 1, g);
  nrm = div(nrm, sqrt(sum(mul(nrm, nrm), {-1}, true)));
  auto t1 = std::chrono::steady_clock::now();
  Tensor prefix = m.model->prefix_embeds(concat({pts, nrm}, -1));
  std::printf("encoder_s %.2f\n", seconds_since(t1));
  nn::SkeletonDecoderSession s(m.model->decoder);
  auto t2 = std::chrono::steady_clock::now();
  std::span<const float> l = s.prefill(prefix);
  std::printf("prefill_s %.2f\n", seconds_since(t2));
  auto t3 = std::chrono::steady_clock::now();
  for (int k = 0; k < tokens; ++k) {
    int64_t best = 3;
    for (size_t v = 3; v < l.size(); ++v)
      if (l[v] > l[size_t(best)]) best = int64_t(v);
    l = s.step(best);
  }
  std::printf("decode_ms_per_token %.1f\n", 1e3 * seconds_since(t3) / std::max(tokens, 1));
  bar.wait();
  report("after_job", rollup());
  bar.wait();
  return 0;
}

int child_skin(const std::string& path, nn::Precision p, bool release, int points, const Barrier& bar) {
  auto t0 = std::chrono::steady_clock::now();
  nn::PrecisionOptions o;
  o.release_f32 = release;
  io::SkinModel m = io::load_skin_model(path, "bench_memory", p, o);
  std::printf("load_s %.2f\n", seconds_since(t0));
  report("after_load", rollup());
  NoGrad ng;
  Generator g(7);
  const int64_t slots = 70, joints = 40;
  Tensor query = uniform({1, points, 6}, -0.5, 0.5, g);
  Tensor pc = uniform({1, 8192, 6}, -0.9, 0.9, g);
  Tensor bones = zeros({1, slots, 6});
  copy_into(narrow(bones, 1, 0, joints), uniform({1, joints, 6}, -0.5, 0.5, g));
  std::vector<uint8_t> vmask(size_t(slots), 0);
  std::vector<float> d(size_t(slots * slots), 999.0f);
  for (int64_t a = 0; a < joints; ++a) {
    vmask[size_t(a)] = 1;
    for (int64_t b = 0; b < joints; ++b) d[size_t(a * slots + b)] = float(std::abs(a - b));  // a chain
  }
  Tensor valid = from_vector<uint8_t>(vmask, {1, slots}, DType::Bool);
  Tensor dist = from_vector<float>(d, {1, slots, slots});
  auto t1 = std::chrono::steady_clock::now();
  nn::SkinningPrediction r = m.model->predict(query, pc, bones, valid, dist);
  std::printf("forward_s %.2f\n", seconds_since(t1));
  bar.wait();
  report("after_job", rollup());
  bar.wait();
  return r.weights.defined() ? 0 : 1;
}

int child_pth(const Barrier& bar, const std::string& dir) {
  std::vector<TensorMap> keep;
  for (const char* f : {"skeleton_tiny_fp32.pth", "skinning_tiny_fp32.pth"}) {
    keep.push_back(io::load_weights(dir + f));
    double s = 0;
    for (const auto& [n, t] : keep.back()) {
      const auto* q = static_cast<const uint8_t*>(t.raw_data());
      for (size_t k = 0, nb = size_t(t.numel()) * dtype_size(t.dtype()); k < nb; k += 1024) s += q[k];
    }
    std::printf("touched %s %.0f\n", f, s);
  }
  bar.wait();
  // Only the checkpoint mappings: smaps entries whose name ends in .pth.
  std::ifstream f("/proc/self/smaps");
  std::string line;
  bool in = false;
  double rss = 0, pss = 0, shared = 0;
  while (std::getline(f, line)) {
    unsigned long lo, hi;
    char perms[8] = {0};
    if (std::sscanf(line.c_str(), "%lx-%lx %7s", &lo, &hi, perms) == 3) {
      in = line.size() > 4 && line.compare(line.size() - 4, 4, ".pth") == 0;
      continue;
    }
    if (!in) continue;
    std::istringstream ls(line);
    std::string key;
    double kb = 0;
    ls >> key >> kb;
    if (key == "Rss:") rss += kb / 1024;
    if (key == "Pss:") pss += kb / 1024;
    if (key == "Shared_Clean:") shared += kb / 1024;
  }
  std::printf("pth_mappings rss=%.2f pss=%.2f shared=%.2f\n", rss, pss, shared);
  report("after_job", rollup());
  bar.wait();
  return 0;
}

// ---- parent ----------------------------------------------------------------------------------

struct Result {
  std::string name;
  double maxrss_mb = 0;
  std::map<std::string, std::string> lines;  // first word -> rest of line
  int status = 0;
};

// Runs `n` copies of the child at once; each stops at its barrier until all have reached it.
std::vector<Result> run(const std::string& self, const std::string& name, std::vector<std::string> args, int n) {
  const size_t count = size_t(n);
  std::vector<int> downs(count, -1), outs(count, -1), ready_r(count, -1);
  std::vector<pid_t> pids(count, -1);
  for (int i = 0; i < n; ++i) {
    int up[2], down[2], out[2];
    if (::pipe(up) || ::pipe(down) || ::pipe(out)) return {};
    pid_t pid = ::fork();
    if (pid == 0) {
      ::dup2(out[1], 1);
      ::close(up[0]);
      ::close(down[1]);
      ::close(out[0]);
      std::vector<std::string> a = {self, "--child"};
      a.insert(a.end(), args.begin(), args.end());
      if (n > 1) {
        a.push_back("--barrier");
        a.push_back(std::to_string(up[1]) + "," + std::to_string(down[0]));
      }
      std::vector<char*> av;
      for (auto& s : a) av.push_back(s.data());
      av.push_back(nullptr);
      ::execv(self.c_str(), av.data());
      std::_Exit(127);
    }
    ::close(up[1]);
    ::close(down[0]);
    ::close(out[1]);
    pids[size_t(i)] = pid;
    ready_r[size_t(i)] = up[0];
    downs[size_t(i)] = down[1];
    outs[size_t(i)] = out[0];
  }
  // Two rounds: all measure together, then all stay alive until every one has measured.
  for (int round = 0; n > 1 && round < 2; ++round) {
    for (int i = 0; i < n; ++i) {
      char c;
      if (::read(ready_r[size_t(i)], &c, 1) != 1) break;
    }
    for (int i = 0; i < n; ++i) {
      char c = 'g';
      if (::write(downs[size_t(i)], &c, 1) != 1) break;
    }
  }
  std::vector<Result> res;
  for (int i = 0; i < n; ++i) {
    Result r;
    r.name = name + (n > 1 ? " #" + std::to_string(i + 1) : "");
    std::string text;
    char buf[4096];
    ssize_t k;
    while ((k = ::read(outs[size_t(i)], buf, sizeof buf)) > 0) text.append(buf, size_t(k));
    int st = 0;
    struct rusage ru {};
    ::wait4(pids[size_t(i)], &st, 0, &ru);
    r.maxrss_mb = double(ru.ru_maxrss) / 1024.0;
    r.status = st;
    std::istringstream ts(text);
    std::string line;
    while (std::getline(ts, line)) {
      size_t sp = line.find(' ');
      if (sp != std::string::npos) r.lines[line.substr(0, sp)] = line.substr(sp + 1);
    }
    ::close(outs[size_t(i)]);
    ::close(ready_r[size_t(i)]);
    ::close(downs[size_t(i)]);
    res.push_back(r);
  }
  return res;
}

std::string field(const Result& r, const std::string& line, const std::string& key) {
  auto it = r.lines.find(line);
  if (it == r.lines.end()) return "-";
  std::string s = it->second;
  size_t at = s.find(key + "=");
  if (at == std::string::npos) return key.empty() ? s : "-";
  at += key.size() + 1;
  return s.substr(at, s.find(' ', at) - at);
}

void print_row(const Result& r, const std::string& time_key) {
  std::printf("| %-28s | %8.0f | %8s | %8s | %8s | %8s | %8s | %s |%s\n", r.name.c_str(), r.maxrss_mb,
              field(r, "after_load", "rss").c_str(), field(r, "after_job", "rss").c_str(),
              field(r, "after_job", "pss").c_str(), field(r, "after_job", "shared").c_str(),
              field(r, "after_job", "private").c_str(), field(r, time_key, "").c_str(),
              r.status == 0 ? "" : "  (child failed)");
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  std::string dir = (std::filesystem::temp_directory_path() / "pup_memory").string();
  int points = 8192, tokens = 50;
  std::string only;
  bool child = false;
  Barrier bar;
  std::vector<std::string> rest;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto next = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--dir") dir = next();
    else if (a == "--points") points = std::atoi(next().c_str());
    else if (a == "--tokens") tokens = std::atoi(next().c_str());
    else if (a == "--only") only = next();
    else if (a == "--child") child = true;
    else if (a == "--barrier") std::sscanf(next().c_str(), "%d,%d", &bar.up, &bar.down);
    else rest.push_back(a);
  }
  // ../shared beside the repository, as the tests find it (PUP_SHARED overrides).
  const char* env_shared = std::getenv("PUP_SHARED");
  const std::string shared =
      (env_shared ? std::filesystem::path(env_shared)
                  : std::filesystem::path(__FILE__).parent_path().parent_path().parent_path() / "shared")
          .string() +
      "/fixtures/torch_pth/";
  try {
    if (child) {
      // rest: job path precision release
      const std::string job = rest.at(0);
      if (job == "write-skeleton") return write_skeleton(rest.at(1)), 0;
      if (job == "write-skin") return write_skin(rest.at(1)), 0;
      if (job == "pth") return child_pth(bar, shared);
      const nn::Precision p = nn::parse_precision(rest.at(2));
      const bool release = rest.at(3) == "release";
      if (job == "skeleton") return child_skeleton(rest.at(1), p, release, tokens, bar);
      if (job == "skin") return child_skin(rest.at(1), p, release, points, bar);
      return 2;
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "child: %s\n", e.what());
    return 1;
  }

  char selfbuf[4096];
  ssize_t n = ::readlink("/proc/self/exe", selfbuf, sizeof selfbuf - 1);
  if (n <= 0) return 1;
  const std::string self(selfbuf, size_t(n));
  std::filesystem::create_directories(dir);
  const std::string skel = dir + "/skeleton_joint_random.safetensors", skin = dir + "/skin_random.safetensors";
  const std::vector<std::string> tail = {"--points", std::to_string(points), "--tokens", std::to_string(tokens)};
  auto with_tail = [&](std::vector<std::string> a) {
    a.insert(a.end(), tail.begin(), tail.end());
    return a;
  };
  std::printf("threads: OMP_NUM_THREADS=%s; load: ", std::getenv("OMP_NUM_THREADS") ? std::getenv("OMP_NUM_THREADS") : "(unset)");
  std::fflush(stdout);
  std::system("uptime");
  std::printf("\n| %-28s | %8s | %8s | %8s | %8s | %8s | %8s | %s\n", "job (MB)", "peak RSS", "RSS load", "RSS end",
              "Pss end", "shared", "private", "seconds / ms");
  std::printf("|------------------------------|----------|----------|----------|----------|----------|----------|------\n");
  if (only.empty() || only == "skeleton") {
    if (!std::filesystem::exists(skel)) run(self, "write", {"write-skeleton", skel}, 1);
    for (const char* cfg : {"f32", "bf16", "int8"}) {
      auto r = run(self, std::string("skeleton ") + cfg, with_tail({"skeleton", skel, cfg, "release"}), 1);
      if (!r.empty()) print_row(r[0], "decode_ms_per_token");
    }
    auto k = run(self, "skeleton bf16 keep-f32", with_tail({"skeleton", skel, "bf16", "keep"}), 1);
    if (!k.empty()) print_row(k[0], "decode_ms_per_token");
    for (const char* cfg : {"f32", "bf16"})
      for (const Result& r : run(self, std::string("skeleton ") + cfg + " x2", with_tail({"skeleton", skel, cfg, "release"}), 2))
        print_row(r, "decode_ms_per_token");
  }
  if (only.empty() || only == "skin") {
    if (!std::filesystem::exists(skin)) run(self, "write", {"write-skin", skin}, 1);
    for (const char* cfg : {"f32", "bf16"}) {
      auto r = run(self, std::string("skin ") + cfg + " " + std::to_string(points) + "x70",
                   with_tail({"skin", skin, cfg, "release"}), 1);
      if (!r.empty()) print_row(r[0], "forward_s");
    }
    auto k = run(self, "skin bf16 keep-f32", with_tail({"skin", skin, "bf16", "keep"}), 1);
    if (!k.empty()) print_row(k[0], "forward_s");
  }
  if ((only.empty() || only == "pth") && std::filesystem::exists(shared)) {
    for (const Result& r : run(self, "pth fixtures x2", {"pth"}, 2)) {
      std::printf("%s: .pth mappings %s\n", r.name.c_str(), r.lines.count("pth_mappings") ? r.lines.at("pth_mappings").c_str() : "-");
      print_row(r, "");
    }
  }
  return 0;
}
