// `puppeteer batch <dir|list.txt> -o <outdir> [rig options]`: `puppeteer rig` on many meshes,
// one JSON line per asset on stdout, going on past failures. Each asset runs in a child process
// of this same binary, so a crash or an exhausted allocation on one asset costs that asset only.
#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <csignal>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "cli/json_writer.h"
#include "cli/options.h"
#include "core/error.h"

namespace pup::cli {

namespace {

namespace fs = std::filesystem;

const char* kUsage =
    "usage: puppeteer batch <dir|list.txt> -o <outdir> [options] [rig options]\n"
    "\n"
    "Rigs every mesh (.glb .gltf .obj .ply .stl) under a folder (recursively, in name order) or\n"
    "listed in a text file (one path per line, relative to the list; '#' comments), writing\n"
    "<outdir>/<name>.glb for each, and prints one JSON line per asset on stdout:\n"
    "  {\"input\":...,\"status\":\"ok\"|\"error\",\"exit_code\":...,\"output\":...,\"joints\":...,\n"
    "   \"seconds\":...,\"report\":{the rig --json report}|\"error\":\"...\"}\n"
    "A failure does not stop the batch. Names that repeat get _2, _3, ... in input order.\n"
    "\n"
    "options:\n"
    "  -o, --output DIR       output folder (created; required)\n"
    "  --rig-txt              also write <outdir>/<name>.txt\n"
    "  --previews             also write previews to <outdir>/<name>_preview/\n"
    "  --timeout S            give up on an asset after S seconds (default: none)\n"
    "  --quiet                no summary line on stderr\n"
    "  rig options            --joints --detail --method --weights --weights-skeleton --weights-skin\n"
    "                         --points --resolution --precision --preview-joints --seed --threads\n"
    "                         are passed to every `puppeteer rig`\n"
    "\n"
    "Scale out by splitting the list: each process takes its own part (for example\n"
    "`split -n l/8 list.txt part_` and one `puppeteer batch part_aa -o out --threads 1` per part\n"
    "under GNU parallel, or a Slurm array task per part), all writing to the same output folder.\n"
    "\n"
    "exit codes: 0 every asset ok, 1 usage, 2 some asset failed (or none found), 3 internal error\n";

bool is_mesh_file(const fs::path& p) {
  std::string e = p.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return e == ".glb" || e == ".gltf" || e == ".obj" || e == ".ply" || e == ".stl";
}

std::vector<std::string> collect_inputs(const std::string& src, const fs::path& outdir) {
  std::vector<std::string> inputs;
  if (fs::is_directory(src)) {
    std::error_code ec;
    fs::path out_abs = fs::weakly_canonical(outdir, ec);
    for (auto it = fs::recursive_directory_iterator(src, fs::directory_options::skip_permission_denied);
         it != fs::recursive_directory_iterator(); ++it) {
      if (it->is_directory() && fs::weakly_canonical(it->path(), ec) == out_abs) {
        it.disable_recursion_pending();  // never rig our own outputs
        continue;
      }
      if (it->is_regular_file() && is_mesh_file(it->path())) inputs.push_back(it->path().string());
    }
    std::sort(inputs.begin(), inputs.end());
    return inputs;
  }
  std::ifstream f(src);
  PUP_CHECK(f.good(), "batch", "cannot open '", src, "': expected a folder or a list file");
  fs::path base = fs::path(src).parent_path();
  std::string line;
  while (std::getline(f, line)) {
    size_t a = line.find_first_not_of(" \t\r"), b = line.find_last_not_of(" \t\r");
    if (a == std::string::npos || line[a] == '#') continue;
    fs::path p = line.substr(a, b - a + 1);
    inputs.push_back((p.is_absolute() ? p : base / p).string());
  }
  return inputs;
}

struct ChildResult {
  int code = -1;  // exit code, or 128 + signal
  std::string out, err;
  bool timed_out = false;
};

ChildResult run_child(const std::vector<std::string>& args, double timeout) {
  int out_pipe[2], err_pipe[2];
  PUP_CHECK(pipe(out_pipe) == 0 && pipe(err_pipe) == 0, "batch", "pipe: ", std::strerror(errno));
  pid_t pid = fork();
  PUP_CHECK(pid >= 0, "batch", "fork: ", std::strerror(errno));
  if (pid == 0) {
    dup2(out_pipe[1], 1);
    dup2(err_pipe[1], 2);
    close(out_pipe[0]), close(out_pipe[1]), close(err_pipe[0]), close(err_pipe[1]);
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv("/proc/self/exe", argv.data());
    std::fprintf(stderr, "exec failed: %s\n", std::strerror(errno));
    _exit(3);
  }
  close(out_pipe[1]), close(err_pipe[1]);
  ChildResult r;
  pollfd fds[2] = {{out_pipe[0], POLLIN, 0}, {err_pipe[0], POLLIN, 0}};
  std::string* sinks[2] = {&r.out, &r.err};
  auto t0 = std::chrono::steady_clock::now();
  int open_fds = 2;
  while (open_fds > 0) {
    int ms = 1000;
    if (timeout > 0) {
      double left = timeout - std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (left <= 0) {
        kill(pid, SIGKILL);
        r.timed_out = true;
        break;
      }
      ms = int(std::min(1000.0, left * 1000) + 1);
    }
    int n = poll(fds, 2, ms);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) break;
    for (int k = 0; k < 2; ++k) {
      if (fds[k].fd < 0 || !(fds[k].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      char buf[4096];
      ssize_t got = read(fds[k].fd, buf, sizeof buf);
      if (got > 0) {
        sinks[k]->append(buf, size_t(got));
      } else {
        close(fds[k].fd);
        fds[k].fd = -1;
        --open_fds;
      }
    }
  }
  for (auto& f : fds)
    if (f.fd >= 0) close(f.fd);
  int st = 0;
  waitpid(pid, &st, 0);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : WIFSIGNALED(st) ? 128 + WTERMSIG(st) : -1;
  return r;
}

std::string last_line(const std::string& s) {
  size_t e = s.find_last_not_of("\n\r ");
  if (e == std::string::npos) return "";
  size_t b = s.find_last_of('\n', e);
  return s.substr(b == std::string::npos ? 0 : b + 1, e - (b == std::string::npos ? 0 : b + 1) + 1);
}

// The integer after "key": in a flat JSON report, or -1.
int64_t json_int(const std::string& json, const std::string& key) {
  size_t p = json.find("\"" + key + "\":");
  if (p == std::string::npos) return -1;
  return std::strtoll(json.c_str() + p + key.size() + 3, nullptr, 10);
}

}  // namespace

int run_batch(int argc, char** argv) {
  std::vector<std::string> forward;  // rig options
  bool rig_txt = false, previews = false, quiet = false;
  double timeout = 0;
  std::string src, outdir;
  int rc = parse_or_usage(kUsage, [&] {
    OptionParser p("batch", argc, argv);
    while (p.next()) {
      if (p.is("--rig-txt")) {
        rig_txt = true;
      } else if (p.is("--previews")) {
        previews = true;
      } else if (p.is("--timeout")) {
        timeout = p.double_value();
      } else if (p.is("--joints") || p.is("--detail") || p.is("--method") || p.is("--weights") ||
                 p.is("--weights-skeleton") || p.is("--weights-skin") || p.is("--points") || p.is("--resolution") ||
                 p.is("--precision") || p.is("--preview-joints")) {
        std::string opt = p.arg();
        forward.push_back(opt);
        forward.push_back(p.value());
      } else if (p.is("--preview")) {
        p.fail("--preview: use --previews (one folder per asset inside the output folder)");
      } else {
        p.unknown();
      }
    }
    if (p.help) return false;
    p.expect_positional(1, 1, "one folder or list file");
    if (p.output.empty()) p.fail("needs -o <outdir>");
    src = p.positional[0];
    outdir = p.output;
    quiet = p.quiet;
    if (p.seed) forward.insert(forward.end(), {"--seed", std::to_string(*p.seed)});
    if (p.threads) forward.insert(forward.end(), {"--threads", std::to_string(p.threads)});
    return true;
  });
  if (rc >= 0) return rc;

  std::vector<std::string> inputs = collect_inputs(src, outdir);
  PUP_CHECK(!inputs.empty(), "batch", "'", src, "': no mesh files (.glb .gltf .obj .ply .stl) found");
  fs::create_directories(outdir);
  std::set<std::string> used;
  int ok = 0, failed = 0;
  for (const std::string& in : inputs) {
    std::string stem = fs::path(in).stem().string(), name = stem;
    for (int k = 2; used.count(name); ++k) name = stem + "_" + std::to_string(k);
    used.insert(name);
    std::string out = (fs::path(outdir) / (name + ".glb")).string();
    std::vector<std::string> args{"puppeteer", "rig", in, "-o", out, "--json", "--quiet"};
    if (rig_txt) args.insert(args.end(), {"--rig-txt", (fs::path(outdir) / (name + ".txt")).string()});
    if (previews) args.insert(args.end(), {"--preview", (fs::path(outdir) / (name + "_preview")).string()});
    args.insert(args.end(), forward.begin(), forward.end());
    auto t0 = std::chrono::steady_clock::now();
    ChildResult r = run_child(args, timeout);
    double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::string report = last_line(r.out);
    bool good = r.code == 0 && !report.empty() && report.front() == '{';
    JsonObject o;
    o.str("input", in).str("status", good ? "ok" : "error").integer("exit_code", r.code);
    o.str("output", good ? out : "").num("seconds", secs, 4);
    if (good) {
      o.integer("joints", json_int(report, "joints")).raw("report", report);
      ++ok;
    } else {
      std::string why = r.timed_out ? str("timed out after ", timeout, " s")
                        : r.code > 128 ? str("killed by signal ", r.code - 128)
                                       : last_line(r.err);
      o.str("error", why.empty() ? str("exit code ", r.code) : why);
      ++failed;
    }
    std::printf("%s\n", o.dump().c_str());
    std::fflush(stdout);
  }
  if (!quiet) std::fprintf(stderr, "batch: %d ok, %d failed, outputs in %s\n", ok, failed, outdir.c_str());
  return failed ? 2 : 0;
}

}  // namespace pup::cli
