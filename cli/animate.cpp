// `puppeteer animate <rigged.glb> --video <frames_dir> -o <animated.glb>`: fits per-frame joint
// rotations and root motion so that the skinned, rendered mesh follows a video (spec 5), and writes
// the input model with the skin and one animation. With --ground-truth it also scores the result
// against a ../shared/clips case.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <string>

#include "anim/anim_eval.h"
#include "anim/optimize.h"
#include "anim/preview.h"
#include "anim/result_clip.h"
#include "cli/commands.h"
#include "cli/json_writer.h"
#include "cli/options.h"
#include "cli/previews.h"
#include "core/error.h"
#include "core/ops/index.h"
#include "core/ops/view.h"
#include "io/animate_job.h"
#include "io/camera_json.h"
#include "io/clip_case.h"
#include "io/frames.h"
#include "io/gltf.h"
#include "io/image.h"

namespace pup::cli {

namespace {

namespace fs = std::filesystem;

const char* kUsage =
    "usage: puppeteer animate <rigged.glb> --video <frames_dir> -o <animated.glb> [options]\n"
    "\n"
    "Animates a rigged model from a video of it moving: optimises per-frame local joint rotations\n"
    "and root motion (frame 0 = the rest pose) so that the skinned mesh, rendered with the video's\n"
    "camera, matches the frames' silhouettes, colours and 2D point tracks. Writes the input model\n"
    "(meshes, materials, UVs, skin) with one animation at the video's frame rate.\n"
    "\n"
    "options:\n"
    "  -o, --output FILE      animated GLB to write (required; never one of the inputs)\n"
    "  --video DIR            frames (PNG/JPEG, sorted by name; any size, squared and resized)\n"
    "  --masks DIR            foreground masks (default: alpha, else keyed from the white background)\n"
    "  --camera FILE          camera.json (../shared/clips format or the reference's camera json)\n"
    "  --view NAME            one of the reference views: front back left right front_left\n"
    "                         front_right back_left back_right (default front)\n"
    "  --tracks FILE          joint tracks .npy [T, J, 2] (or [1, T, J, 2]) in frame pixels, as\n"
    "                         CoTracker writes them (default: the built-in Lucas-Kanade tracker seeded\n"
    "                         at the projected joints and visible vertices of frame 0)\n"
    "  --vertex-tracks N      built-in tracker: visible vertices to track (default 1000, 0 = none)\n"
    "  --iters N              optimiser iterations (default 200)\n"
    "  --size S               working image size (default 256)\n"
    "  --fps F                frame rate of the video (default 10, or the case's with --ground-truth)\n"
    "  --no-rgb               silhouette and tracks only (no colour term)\n"
    "  --depth-drift W        weight of the prior against the root sliding along the view ray\n"
    "                         (default 100 x the reference term; 0 turns it off)\n"
    "  --lr-masks X           peak learning rate without the colour term (default 5e-3)\n"
    "  --ground-truth DIR     a ../shared/clips case: prints the errors against its ground truth and\n"
    "                         the rest-pose baseline. The rig is then taken from the case (its\n"
    "                         frame-0 mesh, joints, parents and weights, as its README prescribes; in\n"
    "                         clipstart mode the frame-0 pose is the rest pose); the GLB still gives\n"
    "                         materials and UVs when its vertices are in the case's order. The\n"
    "                         camera and fps default to the case's.\n"
    "  --frames N             use only the first N frames\n"
    "  --raw DIR              also write local_quats.npy (w,x,y,z), root_quats.npy (w,x,y,z),\n"
    "                         root_pos.npy and rest_local_positions.npy (normalised frame)\n"
    "  --flow DIR             optional optical flow: T-1 Middlebury .flo files (frame t -> t+1, source\n"
    "                         pixels, sorted by name), resampled to the working size\n"
    "  --depth FILE           optional relative depth per frame: a [T, H, W] .npy at the frames' size\n"
    "                         (e.g. a monocular depth net's inverse-depth output)\n"
    "  --preview DIR          also write DIR/compare.png: chosen frames of the video (top of each\n"
    "                         pair) above our render of the fitted pose, and DIR/frames.png, the\n"
    "                         rendered animation as a contact sheet\n"
    "  --threads N            worker threads (default: all cores)\n"
    "  --seed N               vertex-track sampling seed (default 0)\n"
    "  --json                 print a JSON report on stdout\n"
    "  --quiet                no progress line\n"
    "\n"
    "examples:\n"
    "  puppeteer animate fox_rigged.glb --video fox/frames --view right -o fox_anim.glb\n"
    "  puppeteer animate ../shared/assets/Whale/whale.glb --video ../shared/clips/Whale_swim_right/frames \\\n"
    "      --ground-truth ../shared/clips/Whale_swim_right --no-rgb --size 128 --iters 60 -o whale.glb\n"
    "\n"
    "exit codes: 0 ok, 1 usage, 2 bad input, 3 internal error\n";

std::string errors_json(const anim::AnimErrors& e) {
  JsonObject o;
  o.num("vertex", e.mean_vertex).num("mpjpe", e.mean_mpjpe).num("joint_2d_px", e.mean_joint_2d);
  o.num("joint_2d_visible_px", e.mean_joint_2d_visible).integer("visible_joints", e.visible_joints);
  return o.dump();
}

std::string fmt_time(double s) {
  char b[32];
  if (s >= 60) std::snprintf(b, sizeof b, "%dm%02ds", int(s) / 60, int(s) % 60);
  else std::snprintf(b, sizeof b, "%.0fs", s);
  return b;
}

}  // namespace

anim::RgbImage to_rgb_image(const Tensor& rgb_frame) {  // [S, S, 3] in [0, 1]
  const int64_t H = rgb_frame.size(0), W = rgb_frame.size(1);
  std::vector<float> v = rgb_frame.contiguous().to_vector<float>();
  anim::RgbImage img(static_cast<int>(W), static_cast<int>(H));
  for (size_t i = 0; i < v.size(); ++i) img.pixels[i] = uint8_t(std::lround(std::clamp(v[i], 0.f, 1.f) * 255.f));
  return img;
}

// What a user checks first: does the fitted pose sit on the video? Up to six frames spread over
// the clip, each the video above our render of the result from the same camera.
void write_animation_previews(const std::string& dir, const io::AnimationRig& r, const anim::AnimationResult& res,
                              const io::VideoFrames& vf, const anim::Camera& cam, int64_t T,
                              const std::vector<std::string>& inputs) {
  fs::create_directories(dir);
  auto [pv, pj] = anim::pose_result(r.rm, res);
  const int64_t V = pv.size(1);
  std::vector<double> all = pv.to_vector<double>();
  rig::Mesh m;
  m.triangles.resize(size_t(r.rm.faces.size(0)));
  std::vector<int64_t> f = r.rm.faces.to_vector<int64_t>();
  for (size_t i = 0; i < m.triangles.size(); ++i)
    m.triangles[i] = {int32_t(f[i * 3]), int32_t(f[i * 3 + 1]), int32_t(f[i * 3 + 2])};
  const anim::PreviewFrame identity;  // the optimiser's frame is the camera's world
  auto render_frame = [&](int64_t t) {
    m.positions.resize(size_t(V));
    for (int64_t v = 0; v < V; ++v)
      for (int c = 0; c < 3; ++c) m.positions[size_t(v)][size_t(c)] = float(all[size_t((t * V + v) * 3 + c)]);
    return anim::render_mesh(m, cam, identity).image;
  };
  const int64_t shown = std::min<int64_t>(T, 6);
  std::vector<anim::RgbImage> tiles;
  std::vector<std::string> labels;
  std::vector<anim::RgbImage> cols;
  for (int64_t k = 0; k < shown; ++k) {
    const int64_t t = shown == 1 ? 0 : k * (T - 1) / (shown - 1);
    anim::RgbImage video = to_rgb_image(select(vf.rgb, 0, t)), ours = render_frame(t);
    anim::RgbImage pair(video.width, video.height * 2 + 2);
    for (int y = 0; y < video.height; ++y)
      for (int x = 0; x < video.width; ++x) {
        pair.set(y, x, video.get(y, x));
        pair.set(y + video.height + 2, x, ours.get(y, x));
      }
    tiles.push_back(std::move(pair));
    labels.push_back("F" + std::to_string(t));
  }
  save_png(anim::contact_sheet(tiles, int(shown), labels), (fs::path(dir) / "compare.png").string(), inputs);
  std::vector<anim::RgbImage> frames;
  std::vector<std::string> flabels;
  const int64_t step = std::max<int64_t>(1, T / 24);  // at most ~24 tiles
  for (int64_t t = 0; t < T; t += step) {
    frames.push_back(render_frame(t));
    flabels.push_back(std::to_string(t));
  }
  save_png(anim::contact_sheet(frames, 0, flabels), (fs::path(dir) / "frames.png").string(), inputs);
}

int run_animate(int argc, char** argv) {
  std::string input, output, video, masks, camera_file, view, tracks_file, gt_dir, raw_dir, preview_dir, flow_dir, depth_file;
  int64_t iters = 200, size = 256, vertex_tracks = 1000, max_frames = 0;
  double fps = 0;
  std::optional<double> depth_drift, lr_masks;
  bool no_rgb = false, json = false, quiet = false;
  uint64_t seed = 0;
  int rc = parse_or_usage(kUsage, [&] {
    OptionParser p("animate", argc, argv);
    while (p.next()) {
      if (p.is("--video")) video = p.value();
      else if (p.is("--masks")) masks = p.value();
      else if (p.is("--camera")) camera_file = p.value();
      else if (p.is("--view")) view = p.choice({"front", "back", "left", "right", "front_left", "front_right", "back_left", "back_right"});
      else if (p.is("--tracks")) tracks_file = p.value();
      else if (p.is("--vertex-tracks")) vertex_tracks = p.int_value(0, 100000);
      else if (p.is("--iters")) iters = p.int_value(0, 1000000);
      else if (p.is("--size")) size = p.int_value(16, 4096);
      else if (p.is("--frames")) max_frames = p.int_value(2, 100000);
      else if (p.is("--fps")) {
        fps = p.double_value();
        if (!(fps > 0 && fps < 1000)) p.fail(str("--fps: got ", fps, ", expected a rate in (0, 1000)"));
      } else if (p.is("--depth-drift")) {
        depth_drift = p.double_value();
        if (!(*depth_drift >= 0 && *depth_drift < 1e9)) p.fail(str("--depth-drift: got ", *depth_drift, ", expected a weight >= 0"));
      } else if (p.is("--lr-masks")) {
        lr_masks = p.double_value();
        if (!(*lr_masks > 0 && *lr_masks < 1)) p.fail(str("--lr-masks: got ", *lr_masks, ", expected a rate in (0, 1)"));
      } else if (p.is("--no-rgb")) no_rgb = true;
      else if (p.is("--ground-truth")) gt_dir = p.value();
      else if (p.is("--raw")) raw_dir = p.value();
      else if (p.is("--preview")) preview_dir = p.value();
      else if (p.is("--flow")) flow_dir = p.value();
      else if (p.is("--depth")) depth_file = p.value();
      else p.unknown();
    }
    if (p.help) return false;
    p.expect_positional(0, 1, "one rigged GLB");
    if (p.positional.empty() || p.output.empty() || video.empty()) p.fail("needs a rigged GLB, --video and -o");
    if (!camera_file.empty() && !view.empty()) p.fail("--camera and --view exclude each other");
    input = p.positional[0];
    output = p.output;
    if (p.seed) seed = *p.seed;
    json = p.json;
    quiet = p.quiet;
    return true;
  });
  if (rc >= 0) return rc;

  auto t0 = std::chrono::steady_clock::now();
  auto secs = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  std::vector<std::string> warnings;

  io::GltfModel g = io::read_gltf(input);
  PUP_CHECK(g.has_skin(), "animate", "'", input, "': no skin: rig it first (puppeteer rig)");
  io::FrameOptions fo;
  fo.size = int(size);
  fo.masks_dir = masks;
  io::VideoFrames vf = io::read_frames(video, fo);
  int64_t T = vf.rgb.size(0);
  if (max_frames > 0 && max_frames < T) {
    T = max_frames;
    vf.rgb = narrow(vf.rgb, 0, 0, T).contiguous();
    vf.mask = narrow(vf.mask, 0, 0, T).contiguous();
  }
  PUP_CHECK(T >= 2, "animate", "'", video, "': frames: got ", T, ", expected at least 2");

  io::ClipCase cc;
  const bool have_gt = !gt_dir.empty();
  if (have_gt) {
    io::ClipCaseOptions co;
    co.max_frames = T;
    cc = io::read_clip_case(gt_dir, co);
    PUP_CHECK(cc.num_frames == T, "animate", "'", gt_dir, "': ground truth has ", cc.num_frames,
              " frames, the video ", T);
  }
  io::AnimationRig r = have_gt ? io::animation_rig_from_case(cc, &g.mesh) : io::animation_rig(g.mesh, g.skeleton, g.weights);
  for (const std::string& w : r.warnings) warnings.push_back(w);
  if (fps <= 0) fps = have_gt ? cc.fps : 10.0;

  anim::Camera cam;
  std::optional<std::array<double, 3>> light;
  if (!camera_file.empty()) {
    anim::CameraDesc d = io::read_camera_json(camera_file);
    cam = anim::make_camera(d);
    light = d.light_position;
  } else if (!view.empty()) {
    cam = anim::named_view(view, size);
  } else if (have_gt) {
    cam = anim::make_camera(cc.camera);
    light = cc.camera.light_position;
  } else {
    cam = anim::named_view("front", size);
  }
  anim::Camera eval_cam = cam;  // the ground truth's pixels are at its own image size
  cam.width = cam.height = size;
  if (have_gt) eval_cam.width = eval_cam.height = cc.image_size;
  double t_read = secs();

  // Frame-0 visibility and 2D tracks.
  io::AnimateTargetOptions to;
  to.size = size;
  to.use_rgb = !no_rgb;
  to.fps = fps;
  to.vertex_tracks = vertex_tracks;
  to.seed = seed;
  to.tracks_file = tracks_file;
  to.flow_dir = flow_dir;
  to.depth_file = depth_file;
  io::AnimateTargets at = io::animate_targets(r, vf, cam, to, [&](int64_t s) {
    io::FrameOptions tf = fo;
    tf.size = int(s);
    return io::read_frames(video, tf).rgb;
  });
  const anim::VideoTargets& vt = at.targets;
  const std::vector<std::string>& wo_inputs = at.inputs;  // side inputs the outputs must not replace
  const int64_t n_vert_tracks = at.vertex_tracks;
  const int32_t J = r.rm.kin.num_joints();
  Tensor joints0 = from_vector<double>(r.rm.kin.rest_joints, {J, 3}, DType::F32);
  double t_track = secs();

  anim::OptimizeOptions oo;
  oo.iters = int(iters);
  oo.use_rgb = !no_rgb;
  if (depth_drift) oo.depth_drift = *depth_drift;
  if (lr_masks) oo.lr_masks = *lr_masks;
  if (light) oo.shading.light_location = *light;
  const bool show = !quiet && !json && isatty(STDERR_FILENO);
  auto last_draw = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  oo.progress = [&](const anim::OptimizeProgress& pr) {
    if (!show) return true;
    auto now = std::chrono::steady_clock::now();
    if (pr.iter + 1 < pr.iters && now - last_draw < std::chrono::milliseconds(200)) return true;
    last_draw = now;
    std::string terms;
    for (const auto& [k, v] : pr.terms) {
      char b[64];
      std::snprintf(b, sizeof b, " %s %.3g", k.c_str(), v);
      terms += b;
    }
    std::fprintf(stderr, "\r\033[Kiter %d/%d  loss %.4g (best %.4g)%s  resets %d  left %s", pr.iter, pr.iters,
                 pr.loss, pr.best, terms.c_str(), pr.resets, fmt_time(pr.eta_s).c_str());
    std::fflush(stderr);
    return true;
  };
  anim::AnimationResult res = anim::optimize_animation(r.rm, vt, oo);
  if (show) std::fprintf(stderr, "\n");
  double t_opt = secs();

  rig::AnimationClip clip = anim::result_to_clip(res, r.rm.kin, r.norm, fps, r.order, "animate");
  io::GlbWriteOptions wo;
  wo.animations = {clip};
  wo.inputs = {input};
  wo.inputs.insert(wo.inputs.end(), wo_inputs.begin(), wo_inputs.end());
  if (!camera_file.empty()) wo.inputs.push_back(camera_file);
  if (!tracks_file.empty()) wo.inputs.push_back(tracks_file);
  for (const std::string& f : vf.files) wo.inputs.push_back(f);
  io::write_glb(output, r.mesh, r.skeleton, r.weights, wo);
  if (!raw_dir.empty()) {
    fs::create_directories(raw_dir);
    auto wxyz = [](const Tensor& q) {
      Tensor c = q.to(DType::F32).contiguous();
      std::vector<float> v = c.to_vector<float>();
      for (size_t i = 0; i + 3 < v.size(); i += 4) {
        float w = v[i + 3];
        v[i + 3] = v[i + 2];
        v[i + 2] = v[i + 1];
        v[i + 1] = v[i];
        v[i] = w;
      }
      return from_vector<float>(v, c.shape());
    };
    std::vector<std::string> ins = wo.inputs;
    ins.push_back(output);
    io::write_npy((fs::path(raw_dir) / "local_quats.npy").string(), wxyz(res.local_quats), ins);
    io::write_npy((fs::path(raw_dir) / "root_quats.npy").string(), wxyz(res.root_quats), ins);
    io::write_npy((fs::path(raw_dir) / "root_pos.npy").string(), res.root_trans.to(DType::F32).contiguous(), ins);
    io::write_npy((fs::path(raw_dir) / "rest_local_positions.npy").string(),
                  anim::rest_local_positions(r.rm.kin, DType::F32), ins);
  }
  if (!preview_dir.empty()) {
    std::vector<std::string> ins = wo.inputs;
    ins.push_back(output);
    write_animation_previews(preview_dir, r, res, vf, cam, T, ins);
  }
  double t_write = secs();

  anim::AnimErrors ours, rest;
  double track_err = -1;
  if (have_gt) {
    auto [pv, pj] = anim::pose_result(r.rm, res);
    anim::AnimGroundTruth gt;
    gt.vertices = cc.vertices;
    gt.joints = cc.joint_positions;
    gt.joints_2d = cc.joints_2d;
    gt.joint_visible = from_vector<uint8_t>(cc.joint_visible0, {J}).to(DType::F32);
    ours = anim::evaluate_animation(pv, pj, gt, eval_cam);
    // How good the 2D evidence was: tracked joints (source pixels) against the true projections.
    std::vector<float> tj = vt.joint_tracks.to_vector<float>(), g2 = cc.joints_2d.to_vector<float>();
    std::vector<float> tv = vt.track_valid.defined() ? vt.track_valid.to_vector<float>() : std::vector<float>();
    double sum = 0, cnt = 0;
    for (int64_t t = 1; t < T; ++t)
      for (int32_t j = 0; j < J; ++j) {
        if (!cc.joint_visible0[size_t(j)] || (!tv.empty() && tv[size_t(t * J + j)] <= 0)) continue;
        const size_t i = size_t((t * J + j) * 2);
        sum += std::hypot(tj[i] * vf.scale - vf.pad_x - g2[i], tj[i + 1] * vf.scale - vf.pad_y - g2[i + 1]);
        cnt += 1;
      }
    track_err = cnt > 0 ? sum / cnt : -1;
    rest = anim::evaluate_rest_pose(r.rm.vertices, joints0, gt, eval_cam);
  }

  if (json) {
    JsonObject o;
    o.str("input", input).str("output", output).str("video", video).integer("frames", T);
    o.integer("vertices", r.rm.vertices.size(0)).integer("joints", J).integer("size", size);
    o.num("fps", fps).integer("iters", res.iters_run).num("best_loss", res.best_loss).integer("best_iter", res.best_iter);
    o.integer("resets", res.resets).integer("vertex_tracks", n_vert_tracks).boolean("rgb", !no_rgb);
    o.str("mask_source", vf.mask_source);
    JsonObject cal;
    for (const auto& [k, v] : res.calibration) cal.num(k, v);
    o.raw("calibration", cal.dump());
    if (have_gt) {
      JsonObject e;
      e.str("case", cc.name).str("mode", cc.mode).raw("ours", errors_json(ours)).raw("rest", errors_json(rest));
      e.num("joint_track_px", track_err);
      o.raw("ground_truth", e.dump());
    }
    JsonObject s;
    s.num("read", t_read, 4).num("tracking", t_track - t_read, 4).num("optimize", t_opt - t_track, 4);
    s.num("per_iter", res.iters_run > 0 ? (t_opt - t_track) / res.iters_run : 0, 4).num("write", t_write - t_opt, 4);
    s.num("total", secs(), 4);
    o.raw("seconds", s.dump());
    std::vector<std::string> ws;
    for (const std::string& w : warnings) ws.push_back(json_quoted(w));
    o.raw("warnings", json_array(ws));
    std::printf("%s\n", o.dump().c_str());
  } else {
    std::printf("%s: %lld frames, %lld vertices, %d joints, %d iterations (best %.4g at %d) -> %s in %.1f s\n",
                input.c_str(), (long long)T, (long long)r.rm.vertices.size(0), J, res.iters_run, res.best_loss,
                res.best_iter, output.c_str(), secs());
    if (have_gt) {
      std::printf("ground truth %s: vertex error %.4f (rest %.4f), MPJPE %.4f (rest %.4f), 2D joints %.2f px (rest %.2f),"
                  " visible %.2f px (rest %.2f); joint tracks %.2f px off\n",
                  cc.name.c_str(), ours.mean_vertex, rest.mean_vertex, ours.mean_mpjpe, rest.mean_mpjpe,
                  ours.mean_joint_2d, rest.mean_joint_2d, ours.mean_joint_2d_visible, rest.mean_joint_2d_visible, track_err);
    }
    for (const std::string& w : warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  }
  return 0;
}

}  // namespace pup::cli
