// `puppeteer skin <mesh> --skeleton <rig.txt|rigged.glb> [--weights <ckpt>] -o <out.glb>`: the
// skinning network on a given skeleton, or bone heat when no checkpoint is given.
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <string>

#include "cli/commands.h"
#include "cli/json_writer.h"
#include "cli/neural_models.h"
#include "cli/options.h"
#include "cli/previews.h"
#include "cli/progress.h"
#include "core/error.h"
#include "nn/precision.h"
#include "io/gltf.h"
#include "io/mesh_io.h"
#include "io/rig_txt.h"
#include "rig/bone_heat.h"
#include "rig/neural_rig.h"

namespace pup::cli {

namespace {

const char* kUsage =
    "usage: puppeteer skin <mesh> --skeleton <rig.txt|rigged.glb> [--weights <checkpoint>] -o <out.glb> [options]\n"
    "\n"
    "Predicts skinning weights for a given skeleton (its joint names and order are kept) with a\n"
    "skinning checkpoint (.pth or safetensors), or without one by bone heat (Baran & Popovic, as\n"
    "Blender's automatic weights), and writes the rigged GLB.\n"
    "\n"
    "options:\n"
    "  --skeleton FILE        RigNet txt or a skinned glTF/GLB holding the skeleton (required)\n"
    "  --weights FILE         skinning checkpoint (default: none, bone heat)\n"
    "  -o, --output FILE      GLB to write (required; never one of the inputs)\n"
    "  --rig-txt FILE         also write the rig with its skin lines as RigNet txt\n"
    "  --no-post-filter       skip the 1-ring smoothing of the weights\n"
    "  --joint-limit fallback|error  a skeleton over the model's joint slots (70): bone heat with a\n"
    "                         warning (default), or exit 2\n"
    "  --seed N               shell sampling (default 0)\n"
    "  --points N             query points (default 8192)\n"
    "  --resolution N         watertight shell grid (default 128)\n"
    "  --threads N            worker threads (default: all cores)\n"
    "  --json                 print a JSON report on stdout\n"
    "  --quiet                no progress line\n"
    "  --precision f32|bf16|int8  neural: storage of the large weight matrices (default f32)\n"
    "  --preview DIR          write front.png, side.png and heat maps to DIR\n"
    "  --preview-joints A,B   joints of the heat maps (default: the 4 with the most weight)\n"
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
  PreviewRequest preview;
  nn::Precision precision = nn::Precision::F32;
  bool json = false, quiet = false;
  int rc = parse_or_usage(kUsage, [&] {
    OptionParser p("skin", argc, argv);
    while (p.next()) {
      if (p.is("--weights")) {
        weights = p.value();
      } else if (p.is("--skeleton")) {
        skeleton_file = p.value();
      } else if (p.is("--rig-txt")) {
        rig_txt = p.value();
      } else if (p.is("--no-post-filter")) {
        opts.post_filter = false;
      } else if (p.is("--joint-limit")) {
        opts.joint_limit = p.choice({"fallback", "error"}) == "error" ? rig::JointLimitPolicy::Error
                                                                      : rig::JointLimitPolicy::Fallback;
      } else if (!neural_option(p, opts.num_points, opts.resolution, precision) && !preview_option(p, preview)) {
        p.unknown();
      }
    }
    if (p.help) return false;
    p.expect_positional(0, 1, "one input mesh");
    if (p.positional.empty() || p.output.empty() || skeleton_file.empty())
      p.fail("needs a mesh, --skeleton and -o");
    input = p.positional[0];
    output = p.output;
    if (p.seed) opts.seed = *p.seed;
    json = p.json;
    quiet = p.quiet;
    return true;
  });
  if (rc >= 0) return rc;

  auto t0 = std::chrono::steady_clock::now();
  auto secs = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  Progress progress(!quiet && !json);
  rig::Mesh mesh = io::read_mesh(input);
  rig::validate(mesh);
  rig::Skeleton skeleton = read_skeleton_file(skeleton_file, "skin");
  const bool neural = !weights.empty();
  SkinModel m;
  m.variant = "bone heat";
  if (neural) m = load_skin_model(weights, "skin", precision);
  double t_load = secs();

  rig::SkinWeights w;
  // Which skinning ran and why, for both reports.
  std::string skin_method = "bone_heat", skin_reason = "no skinning checkpoint given";
  if (neural) {
    opts.progress = [&](const std::string& stage, float f) { progress.update(stage, f); };
    rig::SkinPrediction sp = rig::predict_skin_full(mesh, skeleton, *m.model, opts);
    w = std::move(sp.weights);
    skin_method = sp.method;
    skin_reason = sp.reason;
    m.warnings.insert(m.warnings.end(), sp.warnings.begin(), sp.warnings.end());
  } else {
    progress.update("bone heat", 0);
    rig::BoneHeatReport report;
    w = rig::bone_heat(mesh, skeleton, rig::BoneHeatOptions{}, &report);
    m.warnings.insert(m.warnings.end(), report.warnings.begin(), report.warnings.end());
    progress.update("bone heat", 1);
  }
  for (const std::string& warning : m.warnings) std::fprintf(stderr, "warning: %s\n", warning.c_str());
  double t_skin = secs();

  std::vector<std::string> inputs{input, skeleton_file};
  if (neural) inputs.push_back(weights);
  io::GlbWriteOptions glb;
  glb.inputs = inputs;
  io::write_glb(output, mesh, skeleton, w, glb);
  if (!rig_txt.empty()) {
    io::RigTxtWriteOptions o;
    o.inputs = inputs;
    o.inputs.push_back(output);
    io::write_rig_txt(rig_txt, skeleton, &w, o);
  }
  preview.inputs = inputs;
  preview.inputs.push_back(output);
  write_previews(preview, mesh, skeleton, &w, "skin");
  progress.done();
  double t_total = secs();
  if (json) {
    std::vector<std::string> warnings;
    for (const std::string& x : m.warnings) warnings.push_back(json_quoted(x));
    std::printf("{\"input\":\"%s\",\"output\":\"%s\",\"method\":\"%s\",\"precision\":\"%s\",\"variant\":\"%s\",\"vertices\":%lld,"
                "\"joints\":%d,\"skin_method\":\"%s\",\"skin_method_reason\":\"%s\",\"warnings\":%s,"
                "\"seconds\":{\"load\":%.3f,\"skinning\":%.3f,\"total\":%.3f}}\n",
                json_string(input).c_str(), json_string(output).c_str(), neural ? "neural" : "geometric",
                nn::precision_name(precision), m.variant.c_str(), (long long)mesh.num_vertices(), skeleton.num_joints(),
                skin_method.c_str(), json_string(skin_reason).c_str(), json_array(warnings).c_str(), t_load,
                t_skin - t_load, t_total);
  } else {
    std::printf("%s: %lld vertices, %d joints (%s), wrote %s in %.2f s\n", input.c_str(),
                (long long)mesh.num_vertices(), skeleton.num_joints(), m.variant.c_str(), output.c_str(), t_total);
    std::printf("skinning: %s (%s)\n", skin_method.c_str(), skin_reason.c_str());
  }
  return 0;
}

}  // namespace pup::cli
