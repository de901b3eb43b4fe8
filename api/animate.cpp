// The animation calls of the embedding API: frames in memory -> the same job `puppeteer animate`
// runs (io/animate_job.h), and the animated GLB out.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <exception>
#include <filesystem>

#include "anim/camera.h"
#include "anim/optimize.h"
#include "anim/result_clip.h"
#include "api/boundary.h"
#include "api/budget.h"
#include "io/animate_job.h"
#include "io/camera_json.h"
#include "io/frames.h"
#include "io/gltf.h"
#include "io/image.h"
#include "puppeteer/puppeteer.h"

namespace puppeteer {

using detail::guarded;
using detail::report;

namespace {

constexpr const char* kAnimate = "puppeteer::animate";

pup::io::Image to_io(const Image& im, const std::string& name) {
  PUP_CHECK(im.width > 0 && im.height > 0 && im.width <= 16384 && im.height <= 16384, kAnimate, name, ": got a ",
            im.width, "x", im.height, " image, expected 1..16384 pixels a side");
  PUP_CHECK(im.rgba.size() == size_t(im.width) * size_t(im.height) * 4, kAnimate, name, ": rgba: got ",
            im.rgba.size(), " bytes, expected width x height x 4 = ", size_t(im.width) * size_t(im.height) * 4);
  pup::io::Image out;
  out.width = im.width;
  out.height = im.height;
  out.channels = 4;
  out.pixels = im.rgba;
  return out;
}

Image from_io(const pup::io::Image& im) {
  pup::io::Image c = pup::io::convert_channels(im, 4);
  Image out;
  out.width = c.width;
  out.height = c.height;
  out.rgba = std::move(c.pixels);
  return out;
}

template <size_t N>
void check_finite(const std::optional<std::array<double, N>>& a, const char* field) {
  if (!a) return;
  for (double x : *a) PUP_CHECK(std::isfinite(x), kAnimate, "camera.", field, ": got ", x, ", expected finite values");
}

pup::anim::CameraDesc to_desc(const Camera& c) {
  for (double x : {c.fov_deg, c.znear, c.zfar, c.blender_x_fov})
    PUP_CHECK(std::isfinite(x), kAnimate, "camera: got a non-finite value (", x, ") in fov, clip planes or x_fov");
  PUP_CHECK(c.fov_deg >= 0 && c.fov_deg < 180, kAnimate, "camera.fov_deg: got ", c.fov_deg, ", expected 0 (default) or (0, 180)");
  PUP_CHECK(c.znear > 0 && c.zfar > c.znear, kAnimate, "camera clip planes: got ", c.znear, "..", c.zfar,
            ", expected 0 < znear < zfar");
  check_finite(c.position, "position");
  check_finite(c.look_at, "look_at");
  check_finite(c.up, "up");
  check_finite(c.world_to_camera_gl, "world_to_camera_gl");
  check_finite(c.R_w2c, "R_w2c");
  check_finite(c.T, "T");
  check_finite(c.blender_matrix_world, "blender_matrix_world");
  check_finite(c.light_position, "light_position");
  pup::anim::CameraDesc d;
  d.view = c.view;
  d.width = c.width;
  d.height = c.height;
  d.fov_deg = c.fov_deg;
  d.znear = c.znear;
  d.zfar = c.zfar;
  d.R_w2c = c.R_w2c;
  d.T = c.T;
  d.world_to_camera_gl = c.world_to_camera_gl;
  d.position = c.position;
  d.look_at = c.look_at;
  d.up = c.up;
  d.blender_matrix_world = c.blender_matrix_world;
  d.blender_x_fov = c.blender_x_fov;
  d.light_position = c.light_position;
  return d;
}

Camera from_desc(const pup::anim::CameraDesc& d) {
  Camera c;
  c.view = d.view.empty() ? c.view : d.view;
  c.width = int(d.width);
  c.height = int(d.height);
  c.fov_deg = d.fov_deg;
  c.znear = d.znear;
  c.zfar = d.zfar;
  c.R_w2c = d.R_w2c;
  c.T = d.T;
  c.world_to_camera_gl = d.world_to_camera_gl;
  c.position = d.position;
  c.look_at = d.look_at;
  c.up = d.up;
  c.blender_matrix_world = d.blender_matrix_world;
  c.blender_x_fov = d.blender_x_fov;
  c.light_position = d.light_position;
  return c;
}

bool has_pose(const Camera& c) {
  return c.position || c.world_to_camera_gl || c.R_w2c || c.blender_matrix_world || c.fov_deg > 0;
}

Animation from_clip(const pup::rig::AnimationClip& c, double fps) {
  Animation a;
  a.name = c.name;
  a.fps = fps;
  a.num_joints = c.num_joints;
  a.times = c.times;
  a.rotations.assign(c.rotations.begin(), c.rotations.end());
  a.translations.assign(c.translations.begin(), c.translations.end());
  return a;
}

pup::rig::AnimationClip to_clip(const Animation& a, const Skeleton& s, const char* where) {
  PUP_CHECK(a.num_joints == s.num_joints(), where, "animation: got ", a.num_joints, " joints, expected the rig's ",
            s.num_joints());
  const size_t n = a.times.size() * size_t(std::max(0, a.num_joints));
  PUP_CHECK(a.rotations.size() == n && a.translations.size() == n, where, "animation: got ", a.rotations.size(),
            " rotations and ", a.translations.size(), " translations, expected frames x joints = ", n);
  pup::rig::AnimationClip c;
  c.name = a.name;
  c.num_joints = a.num_joints;
  c.times = a.times;
  c.rotations.assign(a.rotations.begin(), a.rotations.end());
  c.translations.assign(a.translations.begin(), a.translations.end());
  c.scales.assign(n, pup::rig::Vec3{1, 1, 1});
  pup::rig::validate(c, s, where);
  return c;
}

}  // namespace

Result<Camera> load_camera(const std::string& path) {
  Camera c;
  Status s = guarded("puppeteer::load_camera", [&] {
    c = from_desc(pup::io::read_camera_json(path));
    return Status();
  });
  if (!s.ok()) return s;
  return c;
}

Result<Video> load_video(const std::string& frames_dir, const VideoLoadOptions& options) {
  Video v;
  Status s = guarded("puppeteer::load_video", [&] {
    PUP_CHECK(options.max_frames >= 0, "puppeteer::load_video", "max_frames: got ", options.max_frames, ", expected >= 0");
    PUP_CHECK(std::isfinite(options.fps) && options.fps > 0 && options.fps < 1000, "puppeteer::load_video",
              "fps: got ", options.fps, ", expected a rate in (0, 1000)");
    namespace fs = std::filesystem;
    // read_frames' listing and checks (folder, count, sizes), then the pixels as they are.
    std::vector<std::string> files, masks;
    auto list = [](const std::string& dir, const char* what) {
      std::error_code ec;
      PUP_CHECK(fs::is_directory(dir, ec), "puppeteer::load_video", what, " '", dir, "' is not a folder");
      std::vector<std::string> out;
      for (const auto& e : fs::directory_iterator(dir, ec)) {
        std::string ext = e.path().extension().string();
        for (char& ch : ext) ch = char(std::tolower(static_cast<unsigned char>(ch)));
        if (e.is_regular_file() && (ext == ".png" || ext == ".jpg" || ext == ".jpeg")) out.push_back(e.path().string());
      }
      std::sort(out.begin(), out.end(), [](const std::string& a, const std::string& b) {
        return fs::path(a).filename().string() < fs::path(b).filename().string();
      });
      PUP_CHECK(!out.empty(), "puppeteer::load_video", what, " '", dir, "' holds no PNG or JPEG images");
      return out;
    };
    files = list(frames_dir, "frames folder");
    if (!options.masks_dir.empty()) {
      masks = list(options.masks_dir, "masks folder");
      PUP_CHECK(masks.size() == files.size(), "puppeteer::load_video", "masks folder '", options.masks_dir, "': got ",
                masks.size(), " masks, expected one per frame (", files.size(), ")");
    }
    size_t n = files.size();
    if (options.max_frames > 0) n = std::min(n, size_t(options.max_frames));
    for (size_t t = 0; t < n; ++t) {
      v.frames.push_back(from_io(pup::io::read_image(files[t])));
      v.names.push_back(files[t]);
      if (!masks.empty()) v.masks.push_back(from_io(pup::io::read_image(masks[t])));
    }
    if (!options.camera_file.empty()) v.camera = from_desc(pup::io::read_camera_json(options.camera_file));
    v.fps = options.fps;
    return Status();
  });
  if (!s.ok()) return s;
  return v;
}

Result<Animation> animate(const Mesh& mesh, const Rig& rig, const Video& video, const AnimateOptions& options) {
  Animation out;
  Status s = guarded(kAnimate, [&] {
    detail::ThreadScope threads(options.threads);
    pup::rig::validate(mesh);
    detail::check_rig(mesh, rig, kAnimate);
    PUP_CHECK(video.frames.size() >= 2, kAnimate, "video frames: got ", video.frames.size(), ", expected at least 2");
    PUP_CHECK(video.masks.empty() || video.masks.size() == video.frames.size(), kAnimate, "video masks: got ",
              video.masks.size(), ", expected none or one per frame (", video.frames.size(), ")");
    PUP_CHECK(video.names.empty() || video.names.size() == video.frames.size(), kAnimate, "video names: got ",
              video.names.size(), ", expected none or one per frame (", video.frames.size(), ")");
    PUP_CHECK(std::isfinite(video.fps) && video.fps > 0 && video.fps < 1000, kAnimate, "video fps: got ", video.fps,
              ", expected a rate in (0, 1000)");
    PUP_CHECK(options.size >= 16 && options.size <= 4096, kAnimate, "size: got ", options.size, ", expected 16..4096");
    PUP_CHECK(options.iterations >= 0, kAnimate, "iterations: got ", options.iterations, ", expected >= 0");
    PUP_CHECK(options.vertex_tracks >= 0, kAnimate, "vertex_tracks: got ", options.vertex_tracks, ", expected >= 0");
    const pup::anim::CameraDesc desc = to_desc(video.camera);
    detail::check_budget(kAnimate, detail::estimate_animate(mesh, rig.skeleton.num_joints(), video, options),
                         options.memory_budget);
    detail::BudgetScope budget(options.memory_budget);

    std::vector<pup::io::Image> frames, masks;
    for (size_t t = 0; t < video.frames.size(); ++t) {
      const std::string name = video.names.empty() ? pup::str("frame ", t) : video.names[t];
      frames.push_back(to_io(video.frames[t], name));
      if (!video.masks.empty()) masks.push_back(to_io(video.masks[t], "mask of " + name));
    }
    pup::io::FrameOptions fo;
    fo.size = options.size;
    fo.max_frames = int64_t(frames.size());
    pup::io::VideoFrames vf = pup::io::frames_from_images(frames, masks, fo, video.names);
    pup::io::AnimationRig r = pup::io::animation_rig(mesh, rig.skeleton, rig.weights);
    if (options.log)
      for (const std::string& w : r.warnings) options.log(LogLevel::Warning, w);

    pup::anim::Camera cam = has_pose(video.camera) ? pup::anim::make_camera(desc)
                                                   : pup::anim::named_view(video.camera.view, options.size);
    cam.width = cam.height = options.size;

    report(options.progress, "tracking", 0);
    pup::io::AnimateTargetOptions to;
    to.size = options.size;
    to.use_rgb = options.rgb;
    to.fps = video.fps;
    to.vertex_tracks = options.vertex_tracks;
    to.seed = options.seed;
    pup::io::AnimateTargets at = pup::io::animate_targets(r, vf, cam, to, [&](int64_t size) {
      pup::io::FrameOptions tf = fo;
      tf.size = int(size);
      return pup::io::frames_from_images(frames, masks, tf, video.names).rgb;
    });
    report(options.progress, "tracking", 1);

    pup::anim::OptimizeOptions oo;
    oo.iters = options.iterations;
    oo.use_rgb = options.rgb;
    if (desc.light_position) oo.shading.light_location = *desc.light_position;
    // The optimiser is told to stop instead of being unwound: a cancel or a throwing callback is
    // re-raised once it has returned.
    bool stop = false;
    std::exception_ptr failure;
    oo.progress = [&](const pup::anim::OptimizeProgress& pr) {
      if (!options.progress) return true;
      try {
        // pr.iter counts the iterations done (1-based).
        stop = !options.progress("optimising", std::min(1.0f, float(pr.iter) / float(std::max(1, pr.iters))));
      } catch (...) {
        failure = std::current_exception();
        stop = true;
      }
      return !stop;
    };
    report(options.progress, "optimising", 0);
    pup::anim::AnimationResult res = pup::anim::optimize_animation(r.rm, at.targets, oo);
    if (failure) std::rethrow_exception(failure);
    if (stop) throw detail::Cancelled{};
    if (options.log)
      options.log(LogLevel::Info, pup::str("animate: ", vf.rgb.size(0), " frames, ", res.iters_run,
                                           " iterations, best loss ", res.best_loss, " at ", res.best_iter));
    pup::rig::AnimationClip clip = pup::anim::result_to_clip(res, r.rm.kin, r.norm, video.fps, r.order, "animate");
    out = from_clip(clip, video.fps);
    return Status();
  });
  if (!s.ok()) return s;
  return out;
}

Status write_animated_glb(const std::string& path, const Mesh& mesh, const Rig& rig, const Animation& animation,
                          const WriteOptions& options) {
  return guarded("puppeteer::write_animated_glb", [&] {
    detail::check_rig(mesh, rig, "puppeteer::write_animated_glb");
    pup::io::GlbWriteOptions glb;
    glb.influences = options.influences;
    glb.inputs = options.inputs;
    glb.animations = {to_clip(animation, rig.skeleton, "puppeteer::write_animated_glb")};
    report(options.progress, "write", 0);
    pup::io::write_glb(path, mesh, rig.skeleton, rig.weights, glb);
    report(options.progress, "write", 1);
    return Status();
  });
}

}  // namespace puppeteer
