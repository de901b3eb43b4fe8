// `puppeteer rig <mesh> -o <out.glb>`: a skeleton and skinning weights for any mesh the readers
// know. Without model weights it runs the geometric rigger (curve skeleton + bone heat), so it
// works on a fresh machine with nothing downloaded.
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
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
#include "rig/bone_heat.h"
#include "rig/geometric_skeleton.h"
#include "rig/neural_rig.h"

namespace pup::cli {

namespace {

const char* kUsage =
    "usage: puppeteer rig <mesh> -o <out.glb> [options]\n"
    "\n"
    "Rigs a mesh (glTF/GLB, OBJ, PLY, STL): predicts a skeleton and skinning weights and writes a\n"
    "rigged GLB that keeps the original meshes, materials and UVs.\n"
    "\n"
    "options:\n"
    "  -o, --output FILE      rigged GLB to write (required; never one of the inputs)\n"
    "  --rig-txt FILE         also write the rig as RigNet txt\n"
    "  --joints N             target joint count (default: automatic)\n"
    "  --detail low|medium|high  joint density when --joints is not given (default medium)\n"
    "  --method neural|geometric  the rigger (default neural when weights are given)\n"
    "  --weights DIR          directory holding a skeleton and a skinning checkpoint\n"
    "  --weights-skeleton F   SkeletonGPT checkpoint (.pth or safetensors)\n"
    "  --weights-skin F       skinning checkpoint (.pth or safetensors)\n"
    "  --joint-limit fallback|error  neural: a skeleton over the skinning model's joint slots (70):\n"
    "                         bone heat with a warning (default), or exit 2\n"
    "  --seed N               neural: point sampling seed (default 0)\n"
    "  --points N             neural: input cloud size (default 8192)\n"
    "  --resolution N         neural: watertight shell grid (default 128)\n"
    "  --threads N            worker threads (default: all cores)\n"
    "  --json                 print a JSON report on stdout\n"
    "  --quiet                no progress line\n"
    "  --precision f32|bf16|int8  neural: storage of the large weight matrices (default f32)\n"
    "  --preview DIR          write front.png, side.png (skeleton over the mesh) and heat maps to DIR\n"
    "  --preview-joints A,B   joints of the heat maps (default: the 4 with the most weight)\n"
    "\n"
    "example:\n"
    "  puppeteer rig samples/0AD_crow/0AD_crow.glb -o crow_rigged.glb --rig-txt crow_rig.txt\n"
    "\n"
    "exit codes: 0 ok, 1 usage, 2 bad input, 3 internal error\n";

std::string json_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) < 0x20) continue;
    o += c;
  }
  return o;
}

}  // namespace

int run_rig(int argc, char** argv) {
  std::string input, output, rig_txt, method, weights_dir, weights_skel, weights_skin;
  rig::SkeletonOptions nsk;
  rig::SkinOptions nskin;
  rig::GeometricSkeletonOptions sk_opts;
  PreviewRequest preview;
  nn::Precision precision = nn::Precision::F32;
  bool json = false, quiet = false;
  int rc = parse_or_usage(kUsage, [&] {
    OptionParser p("rig", argc, argv);
    while (p.next()) {
      if (p.is("--rig-txt")) {
        rig_txt = p.value();
      } else if (p.is("--method")) {
        method = p.choice({"neural", "geometric"});
      } else if (p.is("--weights")) {
        weights_dir = p.value();
      } else if (p.is("--weights-skeleton")) {
        weights_skel = p.value();
      } else if (p.is("--weights-skin")) {
        weights_skin = p.value();
      } else if (p.is("--joint-limit")) {
        nskin.joint_limit = p.choice({"fallback", "error"}) == "error" ? rig::JointLimitPolicy::Error
                                                                       : rig::JointLimitPolicy::Fallback;
      } else if (!geometric_option(p, sk_opts) && !neural_option(p, nsk.num_points, nsk.resolution, precision) &&
                 !preview_option(p, preview)) {
        p.unknown();
      }
    }
    if (p.help) return false;
    nskin.num_points = nsk.num_points;  // both stages sample the same shell
    nskin.resolution = nsk.resolution;
    p.expect_positional(1, 1, "one input mesh");
    if (p.output.empty()) p.fail("needs -o <out.glb>");
    input = p.positional[0];
    output = p.output;
    if (p.seed) nsk.seed = nskin.seed = *p.seed;
    json = p.json;
    quiet = p.quiet;
    const bool have_weights = !weights_dir.empty() || !weights_skel.empty() || !weights_skin.empty();
    if (method.empty()) method = have_weights ? "neural" : "geometric";
    if (method == "neural" && weights_dir.empty() && (weights_skel.empty() || weights_skin.empty()))
      p.fail("--method neural needs --weights DIR or both --weights-skeleton and --weights-skin");
    if (method == "geometric" && have_weights) p.fail("--method geometric takes no weights");
    return true;
  });
  if (rc >= 0) return rc;

  auto t0 = std::chrono::steady_clock::now();
  auto secs = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  Progress progress(!quiet && !json);
  rig::Mesh mesh = io::read_mesh(input);
  rig::validate(mesh);
  double t_read = secs();

  rig::Skeleton skeleton;
  rig::SkinWeights weights;
  rig::BoneHeatReport report;
  double t_skel = 0, t_skin = 0;
  std::string skin_method = "bone_heat", skin_reason = "the geometric rigger";
  std::vector<std::string> limit_warnings;  // shown on stderr in every mode
  if (method == "neural") {
    if (!weights_dir.empty()) {
      CheckpointPaths found = find_checkpoints(weights_dir, "rig");
      if (weights_skel.empty()) weights_skel = found.skeleton;
      if (weights_skin.empty()) weights_skin = found.skin;
    }
    {
      SkeletonModel sm = load_skeleton_model(weights_skel, "rig", precision);
      for (const std::string& w : sm.warnings) report.warnings.push_back(w);
      DecodeMeter meter(progress, "skeleton: decoding",
                        sm.model->config().decoder.joint_token_layout() ? "joints" : "bones");
      nsk.progress = [&](const std::string& stage, float f) { meter.stage("skeleton: " + stage, stage, f); };
      nsk.decode_progress = [&](const rig::DecodeProgress& d) { meter.on_token(d); };
      skeleton = rig::generate_skeleton(mesh, *sm.model, nsk);
    }  // the skeleton model's memory goes before the skinning model's
    t_skel = secs();
    SkinModel km = load_skin_model(weights_skin, "rig", precision);
    for (const std::string& w : km.warnings) report.warnings.push_back(w);
    nskin.progress = [&](const std::string& stage, float f) { progress.update("skinning: " + stage, f); };
    rig::SkinPrediction sp = rig::predict_skin_full(mesh, skeleton, *km.model, nskin);
    weights = std::move(sp.weights);
    skin_method = sp.method;
    skin_reason = sp.reason;
    if (sp.method != "network" && !sp.warnings.empty()) limit_warnings.push_back(sp.warnings.front());
    report.warnings.insert(report.warnings.end(), sp.warnings.begin(), sp.warnings.end());
    t_skin = secs();
  } else {
    sk_opts.progress = [&](float f) { progress.update("skeleton", f); };
    skeleton = rig::geometric_skeleton(mesh, sk_opts);
    t_skel = secs();
    progress.update("skinning", 0);
    rig::BoneHeatOptions heat;
    weights = rig::bone_heat(mesh, skeleton, heat, &report);
    progress.update("skinning", 1);
    t_skin = secs();
  }

  io::GlbWriteOptions glb;
  glb.inputs = {input};
  if (!weights_skel.empty()) glb.inputs.push_back(weights_skel);
  if (!weights_skin.empty()) glb.inputs.push_back(weights_skin);
  io::write_glb(output, mesh, skeleton, weights, glb);
  if (!rig_txt.empty()) {
    io::RigTxtWriteOptions o;
    o.inputs = glb.inputs;
    o.inputs.push_back(output);
    io::write_rig_txt(rig_txt, skeleton, &weights, o);
  }
  preview.inputs = glb.inputs;
  preview.inputs.push_back(output);
  std::vector<std::string> previews = write_previews(preview, mesh, skeleton, &weights, "rig");
  progress.done();
  double t_total = secs();

  if (json) {
    std::string pv;
    for (const std::string& f : previews) pv += (pv.empty() ? "\"" : ",\"") + json_escape(f) + "\"";
    std::printf("{\"input\":\"%s\",\"output\":\"%s\",\"method\":\"%s\",\"precision\":\"%s\",\"vertices\":%lld,\"triangles\":%lld,"
                "\"joints\":%d,\"skin_method\":\"%s\",\"skin_method_reason\":\"%s\",\"warnings\":%zu,\"previews\":[%s],\"seconds\":{\"read\":%.3f,\"skeleton\":%.3f,\"skinning\":%.3f,"
                "\"total\":%.3f}}\n",
                json_escape(input).c_str(), json_escape(output).c_str(), method.c_str(), nn::precision_name(precision),
                (long long)mesh.num_vertices(), (long long)mesh.num_triangles(), skeleton.num_joints(),
                skin_method.c_str(), json_escape(skin_reason).c_str(), report.warnings.size(), pv.c_str(), t_read, t_skel - t_read, t_skin - t_skel, t_total);
  } else {
    std::printf("%s: %lld vertices, %lld triangles -> %d joints (%s), wrote %s in %.2f s\n", input.c_str(),
                (long long)mesh.num_vertices(), (long long)mesh.num_triangles(), skeleton.num_joints(),
                method.c_str(), output.c_str(), t_total);
    std::printf("skinning: %s (%s)\n", skin_method.c_str(), skin_reason.c_str());
    for (const std::string& w : report.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  }
  if (json)
    for (const std::string& w : limit_warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  return 0;
}

}  // namespace pup::cli
