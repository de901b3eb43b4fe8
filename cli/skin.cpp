// `puppeteer skin <mesh> --skeleton <rig.txt|rigged.glb> --weights <ckpt> -o <out.glb>`: the
// skinning network on a given skeleton.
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
    "usage: puppeteer skin <mesh> --skeleton <rig.txt|rigged.glb> --weights <checkpoint> -o <out.glb> [options]\n"
    "\n"
    "Predicts skinning weights for a skeleton with a skinning checkpoint (.pth or safetensors) and\n"
    "writes the rigged GLB.\n"
    "\n"
    "options:\n"
    "  --skeleton FILE        RigNet txt or a skinned glTF/GLB holding the skeleton (required)\n"
    "  --weights FILE         skinning checkpoint (required)\n"
    "  -o, --output FILE      GLB to write (required; never one of the inputs)\n"
    "  --rig-txt FILE         also write the rig with its skin lines as RigNet txt\n"
    "  --no-post-filter       skip the 1-ring smoothing of the weights\n"
    "  --seed N               shell sampling (default 0)\n"
    "  --points N             query points (default 8192)\n"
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

static rig::Skeleton read_skeleton_file(const std::string& path, const std::string& where) {
  if (ends_with(path, ".txt")) return io::read_rig_txt(path).skeleton;
  io::GltfReadOptions ro;
  ro.animations = false;
  io::GltfModel g = io::read_gltf(path, ro);
  PUP_CHECK(g.has_skin(), where, "--skeleton '", path, "': the file has no skin (no skeleton to use)");
  return g.skeleton;
}

int run_skin(int argc, char** argv) {
  std::string input, output, weights, skeleton_file, rig_txt;
  rig::SkinOptions opts;
  bool json = false, quiet = false;
  try {
    for (int i = 0; i < argc; ++i) {
      std::string a = argv[i];
      auto value = [&](const char* name) -> std::string {
        if (i + 1 >= argc) throw UsageError(str("[skin] ", name, " needs a value"));
        return argv[++i];
      };
      if (a == "--help" || a == "-h") {
        std::fputs(kUsage, stdout);
        return 0;
      } else if (a == "-o" || a == "--output") {
        output = value("-o");
      } else if (a == "--weights") {
        weights = value("--weights");
      } else if (a == "--skeleton") {
        skeleton_file = value("--skeleton");
      } else if (a == "--rig-txt") {
        rig_txt = value("--rig-txt");
      } else if (a == "--no-post-filter") {
        opts.post_filter = false;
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
        throw UsageError(str("[skin] unknown option: got '", a, "'"));
      } else if (input.empty()) {
        input = a;
      } else {
        throw UsageError(str("[skin] more than one input mesh: got '", a, "' after '", input, "'"));
      }
    }
    if (input.empty() || output.empty() || weights.empty() || skeleton_file.empty())
      throw UsageError("[skin] needs a mesh, --skeleton, --weights and -o");
  } catch (const UsageError& e) {
    std::fprintf(stderr, "%s\n\n%s", e.what(), kUsage);
    return 1;
  }

  auto t0 = std::chrono::steady_clock::now();
  auto secs = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  Progress progress(!quiet && !json);
  rig::Mesh mesh = io::read_mesh(input);
  rig::validate(mesh);
  rig::Skeleton skeleton = read_skeleton_file(skeleton_file, "skin");
  SkinModel m = load_skin_model(weights, "skin");
  for (const std::string& w : m.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  double t_load = secs();

  opts.progress = [&](const std::string& stage, float f) { progress.update(stage, f); };
  rig::SkinWeights w = rig::predict_skin(mesh, skeleton, *m.model, opts);
  double t_skin = secs();

  io::GlbWriteOptions glb;
  glb.inputs = {input, weights, skeleton_file};
  io::write_glb(output, mesh, skeleton, w, glb);
  if (!rig_txt.empty()) {
    io::RigTxtWriteOptions o;
    o.inputs = {input, weights, skeleton_file, output};
    io::write_rig_txt(rig_txt, skeleton, &w, o);
  }
  progress.done();
  double t_total = secs();
  if (json) {
    std::printf("{\"input\":\"%s\",\"output\":\"%s\",\"method\":\"neural\",\"variant\":\"%s\",\"vertices\":%lld,"
                "\"joints\":%d,\"seconds\":{\"load\":%.3f,\"skinning\":%.3f,\"total\":%.3f}}\n",
                json_string(input).c_str(), json_string(output).c_str(), m.variant.c_str(),
                (long long)mesh.num_vertices(), skeleton.num_joints(), t_load, t_skin - t_load, t_total);
  } else {
    std::printf("%s: %lld vertices, %d joints (%s), wrote %s in %.2f s\n", input.c_str(),
                (long long)mesh.num_vertices(), skeleton.num_joints(), m.variant.c_str(), output.c_str(), t_total);
  }
  return 0;
}

}  // namespace pup::cli
