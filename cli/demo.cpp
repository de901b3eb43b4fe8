// `puppeteer demo`: the whole pipeline on the bundled 0 A.D. crow, into one folder. It rigs the
// crow with the geometric rigger (no weights needed), renders the crow's own authored flight clip
// with our renderer as the "reference video" (the rig being animated is ours, not the artist's,
// so the optimiser has real work to do), animates the rig from that video, and writes every
// result with previews. `--engine` instead trains a tiny MLP: a quick check of tensors, autograd
// and the RNG.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "anim/camera.h"
#include "anim/preview.h"
#include "anim/result_clip.h"
#include "cli/commands.h"
#include "cli/options.h"
#include "cli/previews.h"
#include "core/error.h"
#include "core/pup.h"
#include "io/gltf.h"
#include "io/image.h"
#include "rig/animation.h"

namespace fs = std::filesystem;

namespace pup::cli {

namespace {

const char* kUsage =
    "usage: puppeteer demo [-o DIR] [options]\n"
    "\n"
    "Rigs and animates the bundled sample (samples/0AD_crow) end to end and writes the results\n"
    "and previews into DIR (default: puppeteer_demo):\n"
    "  rigged.glb, rig.txt, previews/        the geometric rig, skeleton and weight previews\n"
    "  video/frame_*.png                      the crow's authored clip rendered by our renderer\n"
    "  animated.glb, anim_previews/           our rig animated to follow that video\n"
    "\n"
    "options:\n"
    "  -o, --output DIR       folder to write (created; files in it are replaced)\n"
    "  --input FILE           another rigged GLB with a clip instead of the crow\n"
    "  --weights DIR          rig with the neural models of DIR instead of the geometric rigger\n"
    "  --joint-limit fallback|error  with --weights: a skeleton over the skinning model's joint\n"
    "                         slots gets bone heat with a warning (default), or stops the demo\n"
    "  --frames N             video frames (default 10)\n"
    "  --size S               video and working size in pixels (default 128)\n"
    "  --iters N              optimiser iterations (default 200)\n"
    "  --engine               only train a tiny MLP (a smoke test of the engine)\n"
    "  --steps N              --engine: training steps (default 200)\n"
    "  --threads N, --quiet   as everywhere\n"
    "\n"
    "example:\n"
    "  puppeteer demo -o crow_demo\n";

int engine_demo(int steps) {
  Generator gen(1);
  Tensor x = uniform({256, 2}, -1, 1, gen);
  Tensor y = unsqueeze(sin(add(mul(select(x, 1, 0), 3.0), mul(select(x, 1, 1), 2.0))), 1);
  Tensor w1 = normal({32, 2}, 0, 0.7, gen).requires_grad_(), b1 = zeros({32}).requires_grad_();
  Tensor w2 = normal({1, 32}, 0, 0.2, gen).requires_grad_(), b2 = zeros({1}).requires_grad_();
  std::vector<Tensor> params{w1, b1, w2, b2};
  double first = 0, last = 0;
  for (int s = 0; s < steps; ++s) {
    Tensor loss = mean(square(sub(linear(tanh(linear(x, w1, b1)), w2, b2), y)));
    for (auto& p : params) p.zero_grad();
    loss.backward();
    NoGrad ng;
    for (auto& p : params) copy_into(p, sub(p, mul(p.grad(), 0.1)));
    last = loss.item();
    if (s == 0) first = last;
    if (s % 50 == 0 || s == steps - 1) std::printf("step %4d  loss %.6f\n", s, last);
  }
  std::printf("loss %.6f -> %.6f\n", first, last);
  return last < first ? 0 : 3;
}

// The bundled sample next to the working directory or next to the binary (build/puppeteer).
std::string find_sample() {
  const std::string rel = "samples/0AD_crow/0AD_crow.glb";
  if (fs::exists(rel)) return rel;
  std::error_code ec;
  fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  for (fs::path d = exe.parent_path(); !ec && !d.empty() && d != d.root_path(); d = d.parent_path())
    if (fs::exists(d / rel)) return (d / rel).string();
  throw Error(str("[demo] the bundled sample: got no ", rel, " near the working directory or the binary, expected "
                  "--input FILE"));
}

// Runs another command in-process with the given arguments.
int run(int (*cmd)(int, char**), std::vector<std::string> args) {
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  return cmd(int(args.size()), argv.data());
}

}  // namespace

int run_demo(int argc, char** argv) {
  std::string dir = "puppeteer_demo", input, weights, joint_limit;
  int64_t frames = 10, size = 128, iters = 200, steps = 200;
  bool engine = false, quiet = false;
  int rc = parse_or_usage(kUsage, [&] {
    OptionParser p("demo", argc, argv);
    while (p.next()) {
      if (p.is("--input")) input = p.value();
      else if (p.is("--weights")) weights = p.value();
      else if (p.is("--joint-limit")) joint_limit = p.choice({"fallback", "error"});
      else if (p.is("--frames")) frames = p.int_value(2, 1000);
      else if (p.is("--size")) size = p.int_value(32, 2048);
      else if (p.is("--iters")) iters = p.int_value(0, 100000);
      else if (p.is("--steps")) steps = p.int_value(1, 1000000);
      else if (p.is("--engine")) engine = true;
      else p.unknown();
    }
    if (p.help) return false;
    p.expect_positional(0, 0, "no positional arguments");
    if (!joint_limit.empty() && weights.empty()) p.fail("--joint-limit needs --weights DIR");
    if (!p.output.empty()) dir = p.output;
    quiet = p.quiet;
    return true;
  });
  if (rc >= 0) return rc;
  if (engine) return engine_demo(int(steps));

  if (input.empty()) input = find_sample();
  fs::create_directories(dir);
  const fs::path d(dir);
  auto with_quiet = [&](std::vector<std::string> a) {
    if (quiet) a.push_back("--quiet");
    return a;
  };

  // 1. Rig: the geometric rigger, as `puppeteer rig` on a fresh machine, or the neural models.
  std::printf("[1/3] rigging %s%s\n", input.c_str(), weights.empty() ? "" : " with the neural models");
  std::fflush(stdout);
  std::vector<std::string> rig_args{input, "-o", (d / "rigged.glb").string(), "--rig-txt", (d / "rig.txt").string(),
                                    "--preview", (d / "previews").string()};
  if (!weights.empty()) rig_args.insert(rig_args.end(), {"--weights", weights});
  if (!joint_limit.empty()) rig_args.insert(rig_args.end(), {"--joint-limit", joint_limit});
  rc = run(run_rig, with_quiet(rig_args));
  if (rc != 0) return rc;

  // 2. A reference video: the sample's authored clip, skinned with the artist's rig and rendered
  // from the front in the frame `animate` normalises the rigged mesh to.
  io::GltfModel g = io::read_gltf(input);
  PUP_CHECK(g.has_skin() && !g.animations.empty(), "demo", "'", input,
            "': needs a skin and an animation clip to make the reference video");
  const rig::AnimationClip& clip = g.animations[0];
  std::printf("[2/3] rendering %lld frames of '%s' at %lldx%lld\n", (long long)frames, clip.name.c_str(),
              (long long)size, (long long)size);
  std::fflush(stdout);
  const anim::Normalization n = anim::bbox_normalization(g.mesh.positions);
  const anim::Camera cam = anim::named_view("front", size);
  const fs::path video = d / "video";
  fs::create_directories(video);
  for (const auto& e : fs::directory_iterator(video))
    if (e.path().extension() == ".png") fs::remove(e.path());
  rig::Mesh posed = g.mesh;
  // Frame 0 is the bind pose (the optimiser holds frame 0 at the rest pose, as the reference
  // does), then the clip at 10 frames per second, as the reference's ffmpeg -vf fps=10 extraction.
  for (int64_t t = 0; t < frames; ++t) {
    std::vector<rig::Vec3> v = g.mesh.positions;
    if (t > 0) {
      const float time = clip.times.front() + float(t - 1) * 0.1f;
      int32_t k = 0;
      while (k + 1 < clip.num_frames() && clip.times[size_t(k + 1)] <= time) ++k;
      v = rig::skin_vertices(g.mesh.positions, g.weights, rig::skinning_matrices(g.skeleton, clip, k));
    }
    for (size_t i = 0; i < v.size(); ++i)
      for (int c = 0; c < 3; ++c) posed.positions[i][size_t(c)] = float((v[i][size_t(c)] - n.center[size_t(c)]) * n.scale);
    anim::RgbImage img = anim::render_mesh(posed, cam, anim::PreviewFrame{}).image;
    char name[32];
    std::snprintf(name, sizeof name, "frame_%04lld.png", (long long)t);
    save_png(img, (video / name).string(), {input});
  }

  // 3. Animate our rig from that video (masks keyed from the white background, built-in tracks).
  std::printf("[3/3] animating the rig from the video (%lld iterations)\n", (long long)iters);
  std::fflush(stdout);
  rc = run(run_animate, with_quiet({(d / "rigged.glb").string(), "--video", video.string(), "--view", "front",
                                   "--size", std::to_string(size), "--iters", std::to_string(iters), "--no-rgb",
                                   "--preview", (d / "anim_previews").string(), "-o", (d / "animated.glb").string()}));
  if (rc != 0) return rc;
  std::printf("demo written to %s/: rigged.glb, rig.txt, previews/, video/, animated.glb, anim_previews/\n",
              dir.c_str());
  return 0;
}

}  // namespace pup::cli
