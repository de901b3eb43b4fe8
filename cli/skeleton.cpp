// `puppeteer skeleton <mesh> [--weights <ckpt>] -o <out.txt|out.glb>`: SkeletonGPT on a mesh, or the
// geometric skeleton (curve skeleton of the volume) when no checkpoint is given.
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <string>

#include "cli/commands.h"
#include "cli/neural_models.h"
#include "cli/options.h"
#include "cli/previews.h"
#include "cli/progress.h"
#include "core/error.h"
#include "nn/precision.h"
#include "io/gltf.h"
#include "io/mesh_io.h"
#include "io/rig_txt.h"
#include "rig/geometric_skeleton.h"
#include "rig/neural_rig.h"

namespace pup::cli {

namespace {

const char* kUsage =
    "usage: puppeteer skeleton <mesh> [--weights <checkpoint>] -o <out.txt|out.glb> [options]\n"
    "\n"
    "Generates a skeleton with a SkeletonGPT checkpoint (.pth or safetensors), or without one with\n"
    "the geometric rigger (a curve skeleton of the volume), and writes it as RigNet txt (.txt) or as\n"
    "a GLB skinned rigidly to the nearest joint (.glb).\n"
    "\n"
    "options:\n"
    "  --weights FILE         skeleton checkpoint (default: none, the geometric skeleton)\n"
    "  --joints N             geometric: target joint count (default: automatic)\n"
    "  --detail low|medium|high  geometric: joint density when --joints is not given\n"
    "  -o, --output FILE      .txt or .glb to write (required; never one of the inputs)\n"
    "  --mode constrained|greedy|sample  token choice (default constrained)\n"
    "  --seed N               point sampling and sample-mode draws (default 0)\n"
    "  --points N             input cloud size (default 8192)\n"
    "  --resolution N         watertight shell grid (default 128)\n"
    "  --threads N            worker threads (default: all cores)\n"
    "  --json                 print a JSON report on stdout\n"
    "  --quiet                no progress line\n"
    "  --precision f32|bf16|int8  neural: storage of the large weight matrices (default f32)\n"
    "  --preview DIR          write front.png and side.png (skeleton over the mesh) to DIR\n"
    "\n"
    "exit codes: 0 ok, 1 usage, 2 bad input, 3 internal error\n";

bool ends_with(const std::string& s, const std::string& e) {
  return s.size() >= e.size() && s.compare(s.size() - e.size(), e.size(), e) == 0;
}

}  // namespace

int run_skeleton(int argc, char** argv) {
  std::string input, output, weights;
  rig::SkeletonOptions opts;
  rig::GeometricSkeletonOptions geo;
  PreviewRequest preview;
  nn::Precision precision = nn::Precision::F32;
  bool json = false, quiet = false;
  int rc = parse_or_usage(kUsage, [&] {
    OptionParser p("skeleton", argc, argv);
    while (p.next()) {
      if (p.is("--weights")) {
        weights = p.value();
      } else if (p.is("--mode")) {
        std::string m = p.choice({"constrained", "greedy", "sample"});
        opts.mode = m == "greedy" ? rig::DecodeMode::Greedy
                    : m == "sample" ? rig::DecodeMode::Sample
                                    : rig::DecodeMode::Constrained;
      } else if (!geometric_option(p, geo) && !neural_option(p, opts.num_points, opts.resolution, precision) &&
                 !preview_option(p, preview)) {
        p.unknown();
      }
    }
    if (p.help) return false;
    p.expect_positional(0, 1, "one input mesh");
    if (p.positional.empty() || p.output.empty()) p.fail("needs a mesh and -o");
    input = p.positional[0];
    output = p.output;
    if (p.seed) opts.seed = *p.seed;
    json = p.json;
    quiet = p.quiet;
    if (!ends_with(output, ".txt") && !ends_with(output, ".glb"))
      p.fail(str("-o: got '", output, "', expected a .txt or .glb file"));
    return true;
  });
  if (rc >= 0) return rc;

  auto t0 = std::chrono::steady_clock::now();
  auto secs = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  Progress progress(!quiet && !json);
  rig::Mesh mesh = io::read_mesh(input);
  rig::validate(mesh);
  const bool neural = !weights.empty();
  SkeletonModel m;
  m.variant = "geometric";
  if (neural) m = load_skeleton_model(weights, "skeleton", precision);
  for (const std::string& w : m.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  double t_load = secs();

  rig::SkeletonResult r;
  if (neural) {
    DecodeMeter meter(progress, "decoding", m.model->config().decoder.joint_token_layout() ? "joints" : "bones");
    opts.progress = [&](const std::string& stage, float f) { meter.stage(stage, stage, f); };
    opts.decode_progress = [&](const rig::DecodeProgress& d) { meter.on_token(d); };
    r = rig::generate_skeleton_full(mesh, *m.model, opts);
  } else {
    geo.progress = [&](float f) { progress.update("skeleton", f); };
    r.skeleton = rig::geometric_skeleton(mesh, geo);
  }
  double t_gen = secs();
  std::vector<std::string> inputs{input};
  if (neural) inputs.push_back(weights);

  if (ends_with(output, ".txt")) {
    io::RigTxtWriteOptions o;
    o.inputs = inputs;
    io::write_rig_txt(output, r.skeleton, nullptr, o);
  } else {
    // No weights: write_glb binds every vertex to its nearest joint.
    rig::SkinWeights none;
    none.num_vertices = mesh.num_vertices();
    none.num_joints = r.skeleton.num_joints();
    none.w.assign(size_t(none.num_vertices) * size_t(none.num_joints), 0.0f);
    io::GlbWriteOptions o;
    o.inputs = inputs;
    io::write_glb(output, mesh, r.skeleton, none, o);
  }
  preview.inputs = inputs;
  preview.inputs.push_back(output);
  write_previews(preview, mesh, r.skeleton, nullptr, "skeleton");
  progress.done();
  double t_total = secs();
  if (json) {
    std::printf("{\"input\":\"%s\",\"output\":\"%s\",\"method\":\"%s\",\"precision\":\"%s\",\"variant\":\"%s\",\"joints\":%d,"
                "\"tokens\":%zu,\"eos\":%s,\"seconds\":{\"load\":%.3f,\"skeleton\":%.3f,\"total\":%.3f}}\n",
                json_string(input).c_str(), json_string(output).c_str(), neural ? "neural" : "geometric",
                nn::precision_name(precision), m.variant.c_str(), r.skeleton.num_joints(),
                r.decode.tokens.size(), r.decode.ended_with_eos ? "true" : "false", t_load, t_gen - t_load, t_total);
  } else {
    std::printf("%s -> %d joints (%s), wrote %s in %.2f s\n", input.c_str(), r.skeleton.num_joints(),
                m.variant.c_str(), output.c_str(), t_total);
  }
  return 0;
}

}  // namespace pup::cli
