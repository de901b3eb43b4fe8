// `puppeteer skeleton <mesh> --weights <ckpt> -o <out.txt|out.glb>`: SkeletonGPT on a mesh.
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <string>

#include "cli/commands.h"
#include "cli/neural_models.h"
#include "cli/progress.h"
#include "core/error.h"
#include "io/gltf.h"
#include "io/mesh_io.h"
#include "io/rig_txt.h"
#include "rig/neural_rig.h"

namespace pup::cli {

namespace {

const char* kUsage =
    "usage: puppeteer skeleton <mesh> --weights <checkpoint> -o <out.txt|out.glb> [options]\n"
    "\n"
    "Generates a skeleton with a SkeletonGPT checkpoint (.pth or safetensors) and writes it as\n"
    "RigNet txt (.txt) or as a GLB skinned rigidly to the nearest joint (.glb).\n"
    "\n"
    "options:\n"
    "  --weights FILE         skeleton checkpoint (required)\n"
    "  -o, --output FILE      .txt or .glb to write (required; never one of the inputs)\n"
    "  --mode constrained|greedy|sample  token choice (default constrained)\n"
    "  --seed N               point sampling and sample-mode draws (default 0)\n"
    "  --points N             input cloud size (default 8192)\n"
    "  --resolution N         watertight shell grid (default 128)\n"
    "  --threads N            worker threads (default: all cores)\n"
    "  --json                 print a JSON report on stdout\n"
    "  --quiet                no progress line\n"
    "\n"
    "exit codes: 0 ok, 1 usage, 2 bad input, 3 internal error\n";

bool ends_with(const std::string& s, const std::string& e) {
  return s.size() >= e.size() && s.compare(s.size() - e.size(), e.size(), e) == 0;
}

}  // namespace

int run_skeleton(int argc, char** argv) {
  std::string input, output, weights;
  rig::SkeletonOptions opts;
  bool json = false, quiet = false;
  try {
    for (int i = 0; i < argc; ++i) {
      std::string a = argv[i];
      auto value = [&](const char* name) -> std::string {
        if (i + 1 >= argc) throw UsageError(str("[skeleton] ", name, " needs a value"));
        return argv[++i];
      };
      if (a == "--help" || a == "-h") {
        std::fputs(kUsage, stdout);
        return 0;
      } else if (a == "-o" || a == "--output") {
        output = value("-o");
      } else if (a == "--weights") {
        weights = value("--weights");
      } else if (a == "--mode") {
        std::string m = value("--mode");
        if (m == "constrained") opts.mode = rig::DecodeMode::Constrained;
        else if (m == "greedy") opts.mode = rig::DecodeMode::Greedy;
        else if (m == "sample") opts.mode = rig::DecodeMode::Sample;
        else throw UsageError(str("[skeleton] --mode: got '", m, "', expected constrained, greedy or sample"));
      } else if (a == "--seed") {
        opts.seed = uint64_t(parse_int_option(value("--seed"), "--seed"));
      } else if (a == "--points") {
        opts.num_points = parse_int_option(value("--points"), "--points");
      } else if (a == "--resolution") {
        opts.resolution = parse_int_option(value("--resolution"), "--resolution");
      } else if (a == "--threads") {
        omp_set_num_threads(int(std::max<int64_t>(1, parse_int_option(value("--threads"), "--threads"))));
      } else if (a == "--json") {
        json = true;
      } else if (a == "--quiet") {
        quiet = true;
      } else if (!a.empty() && a[0] == '-') {
        throw UsageError(str("[skeleton] unknown option: got '", a, "'"));
      } else if (input.empty()) {
        input = a;
      } else {
        throw UsageError(str("[skeleton] more than one input mesh: got '", a, "' after '", input, "'"));
      }
    }
    if (input.empty() || output.empty() || weights.empty())
      throw UsageError("[skeleton] needs a mesh, --weights and -o");
    if (!ends_with(output, ".txt") && !ends_with(output, ".glb"))
      throw UsageError(str("[skeleton] -o: got '", output, "', expected a .txt or .glb file"));
  } catch (const UsageError& e) {
    std::fprintf(stderr, "%s\n\n%s", e.what(), kUsage);
    return 1;
  }

  auto t0 = std::chrono::steady_clock::now();
  auto secs = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  Progress progress(!quiet && !json);
  rig::Mesh mesh = io::read_mesh(input);
  rig::validate(mesh);
  SkeletonModel m = load_skeleton_model(weights, "skeleton");
  for (const std::string& w : m.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  double t_load = secs();

  opts.progress = [&](const std::string& stage, float f) { progress.update(stage, f); };
  rig::SkeletonResult r = rig::generate_skeleton_full(mesh, *m.model, opts);
  double t_gen = secs();

  if (ends_with(output, ".txt")) {
    io::RigTxtWriteOptions o;
    o.inputs = {input, weights};
    io::write_rig_txt(output, r.skeleton, nullptr, o);
  } else {
    // No weights: write_glb binds every vertex to its nearest joint.
    rig::SkinWeights none;
    none.num_vertices = mesh.num_vertices();
    none.num_joints = r.skeleton.num_joints();
    none.w.assign(size_t(none.num_vertices) * size_t(none.num_joints), 0.0f);
    io::GlbWriteOptions o;
    o.inputs = {input, weights};
    io::write_glb(output, mesh, r.skeleton, none, o);
  }
  progress.done();
  double t_total = secs();
  if (json) {
    std::printf("{\"input\":\"%s\",\"output\":\"%s\",\"method\":\"neural\",\"variant\":\"%s\",\"joints\":%d,"
                "\"tokens\":%zu,\"eos\":%s,\"seconds\":{\"load\":%.3f,\"skeleton\":%.3f,\"total\":%.3f}}\n",
                json_string(input).c_str(), json_string(output).c_str(), m.variant.c_str(), r.skeleton.num_joints(),
                r.decode.tokens.size(), r.decode.ended_with_eos ? "true" : "false", t_load, t_gen - t_load, t_total);
  } else {
    std::printf("%s -> %d joints (%s), wrote %s in %.2f s\n", input.c_str(), r.skeleton.num_joints(),
                m.variant.c_str(), output.c_str(), t_total);
  }
  return 0;
}

}  // namespace pup::cli
