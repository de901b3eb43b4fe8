// The C API: thin wrappers over puppeteer.h that keep the last error message per thread.
#include "puppeteer/puppeteer_c.h"

#include <memory>
#include <string>

#include "puppeteer/puppeteer.h"

struct pup_mesh {
  puppeteer::Mesh mesh;
};
struct pup_rig {
  puppeteer::Rig rig;
};
struct pup_video {
  puppeteer::Video video;
};
struct pup_animation {
  puppeteer::Animation animation;
};

namespace {

thread_local std::string g_last_error;

int fail(puppeteer::StatusCode code, std::string message) noexcept {
  try {
    g_last_error = std::move(message);
  } catch (...) {
    g_last_error.clear();  // no memory for the message: the status still tells
  }
  return int(code);
}

// The wrappers build std::strings and std::functions, which can throw; nothing may reach C.
template <class F>
int c_guard(const char* where, F&& body) noexcept {
  try {
    return body();
  } catch (const std::exception& e) {
    return fail(puppeteer::StatusCode::Internal, std::string("[") + where + "] " + e.what());
  } catch (...) {
    return fail(puppeteer::StatusCode::Internal, "unknown exception");
  }
}

int finish(const puppeteer::Status& s) {
  if (s.ok()) return PUP_OK;
  return fail(s.code(), s.message());
}

puppeteer::RigOptions to_cpp(const pup_rig_options* o) {
  puppeteer::RigOptions r;
  if (!o) return r;
  r.joints = o->joints;
  r.detail = o->detail == PUP_DETAIL_LOW    ? puppeteer::Detail::Low
             : o->detail == PUP_DETAIL_HIGH ? puppeteer::Detail::High
                                            : puppeteer::Detail::Medium;
  r.symmetry = o->symmetry != 0;
  r.threads = o->threads;
  r.max_influences = o->max_influences;
  r.memory_budget = size_t(o->memory_budget);
  if (o->progress) {
    pup_progress_fn fn = o->progress;
    void* user = o->user;
    r.progress = [fn, user](const std::string& stage, float f) { return fn(user, stage.c_str(), f) != 0; };
  }
  if (o->log) {
    pup_log_fn fn = o->log;
    void* user = o->user;
    r.log = [fn, user](puppeteer::LogLevel l, const std::string& m) {
      fn(user, l == puppeteer::LogLevel::Warning ? 1 : 0, m.c_str());
    };
  }
  return r;
}

puppeteer::AnimateOptions to_cpp(const pup_animate_options* o) {
  puppeteer::AnimateOptions r;
  if (!o) return r;
  r.iterations = o->iterations;
  r.size = o->size;
  r.rgb = o->rgb != 0;
  r.seed = o->seed;
  r.vertex_tracks = o->vertex_tracks;
  r.threads = o->threads;
  r.memory_budget = size_t(o->memory_budget);
  pup_rig_options ro;
  pup_rig_options_init(&ro);
  ro.progress = o->progress;
  ro.log = o->log;
  ro.user = o->user;
  puppeteer::RigOptions callbacks = to_cpp(&ro);
  r.progress = callbacks.progress;
  r.log = callbacks.log;
  return r;
}

// The caller's skeleton arrays as a rig without weights.
std::unique_ptr<pup_rig> skeleton_rig(int32_t num_joints, const float* joints, const int32_t* parents,
                                      const char* const* names);

// new can throw; nothing may escape into C.
template <class T, class... A>
T* make(A&&... a) noexcept {
  try {
    return new T{std::forward<A>(a)...};
  } catch (...) {
    return nullptr;
  }
}

std::unique_ptr<pup_rig> skeleton_rig(int32_t num_joints, const float* joints, const int32_t* parents,
                                      const char* const* names) {
  std::unique_ptr<pup_rig> rig(make<pup_rig>());
  if (!rig) return rig;
  puppeteer::Skeleton& s = rig->rig.skeleton;
  for (int32_t j = 0; j < num_joints; ++j) {
    s.joints.push_back({joints[3 * j], joints[3 * j + 1], joints[3 * j + 2]});
    s.parents.push_back(parents[j]);
    s.names.push_back(names && names[j] ? std::string(names[j]) : "joint_" + std::to_string(j));
  }
  return rig;
}

#define PUP_C_REQUIRE(cond, where, what) \
  if (!(cond)) return fail(puppeteer::StatusCode::InvalidInput, std::string("[") + where + "] " + what)

}  // namespace

extern "C" {

void pup_rig_options_init(pup_rig_options* o) {
  if (!o) return;
  puppeteer::RigOptions d;
  o->joints = d.joints;
  o->detail = PUP_DETAIL_MEDIUM;
  o->symmetry = d.symmetry ? 1 : 0;
  o->threads = d.threads;
  o->max_influences = d.max_influences;
  o->progress = nullptr;
  o->log = nullptr;
  o->user = nullptr;
  o->memory_budget = 0;
  o->points = 0;
  o->resolution = 0;
}

void pup_animate_options_init(pup_animate_options* o) {
  if (!o) return;
  puppeteer::AnimateOptions d;
  o->iterations = d.iterations;
  o->size = d.size;
  o->rgb = d.rgb ? 1 : 0;
  o->seed = d.seed;
  o->vertex_tracks = d.vertex_tracks;
  o->threads = d.threads;
  o->memory_budget = 0;
  o->progress = nullptr;
  o->log = nullptr;
  o->user = nullptr;
}

const char* pup_version(void) { return puppeteer::version(); }
const char* pup_last_error(void) { return g_last_error.c_str(); }

int pup_mesh_load(const char* path, pup_mesh** out) {
  return c_guard("pup_mesh_load", [&]() -> int {
    PUP_C_REQUIRE(path && out, "pup_mesh_load", "path and out must not be NULL");
    *out = nullptr;
    auto r = puppeteer::load_mesh(path);
    if (!r.ok()) return finish(r.status());
    *out = make<pup_mesh>(std::move(r).value());
    if (!*out) return fail(puppeteer::StatusCode::Internal, "[pup_mesh_load] out of memory");
    return PUP_OK;
  });
}

void pup_mesh_free(pup_mesh* m) { delete m; }
int64_t pup_mesh_num_vertices(const pup_mesh* m) { return m ? m->mesh.num_vertices() : 0; }
int64_t pup_mesh_num_triangles(const pup_mesh* m) { return m ? m->mesh.num_triangles() : 0; }
const float* pup_mesh_positions(const pup_mesh* m) {
  return m && !m->mesh.positions.empty() ? m->mesh.positions[0].data() : nullptr;
}

int pup_rig_geometric(const pup_mesh* mesh, const pup_rig_options* options, pup_rig** out) {
  return c_guard("pup_rig_geometric", [&]() -> int {
    PUP_C_REQUIRE(mesh && out, "pup_rig_geometric", "mesh and out must not be NULL");
    *out = nullptr;
    auto r = puppeteer::rig_geometric(mesh->mesh, to_cpp(options));
    if (!r.ok()) return finish(r.status());
    *out = make<pup_rig>(std::move(r).value());
    if (!*out) return fail(puppeteer::StatusCode::Internal, "[pup_rig_geometric] out of memory");
    return PUP_OK;
  });
}

int pup_rig_neural(const pup_mesh* mesh, const char* skeleton_weights, const char* skin_weights,
                   const char* precision, const pup_rig_options* options, pup_rig** out) {
  return c_guard("pup_rig_neural", [&]() -> int {
    PUP_C_REQUIRE(mesh && out && skeleton_weights && skin_weights, "pup_rig_neural",
                  "mesh, both checkpoint paths and out must not be NULL");
    *out = nullptr;
    puppeteer::RigOptions ro = to_cpp(options);
    puppeteer::NeuralRigOptions no;
    no.skeleton_weights = skeleton_weights;
    no.skin_weights = skin_weights;
    if (precision) no.precision = precision;
    no.threads = ro.threads;
    no.memory_budget = ro.memory_budget;
    if (options && options->points > 0) no.points = options->points;
    if (options && options->resolution > 0) no.resolution = options->resolution;
    no.progress = ro.progress;
    no.log = ro.log;
    auto r = puppeteer::rig_neural(mesh->mesh, no);
    if (!r.ok()) return finish(r.status());
    *out = make<pup_rig>(std::move(r).value());
    if (!*out) return fail(puppeteer::StatusCode::Internal, "[pup_rig_neural] out of memory");
    return PUP_OK;
  });
}

int pup_skin_geometric(const pup_mesh* mesh, int32_t num_joints, const float* joints, const int32_t* parents,
                       const char* const* names, const pup_rig_options* options, pup_rig** out) {
  return c_guard("pup_skin_geometric", [&]() -> int {
    PUP_C_REQUIRE(mesh && out && joints && parents, "pup_skin_geometric",
                  "mesh, joints, parents and out must not be NULL");
    PUP_C_REQUIRE(num_joints > 0, "pup_skin_geometric", "num_joints: got " + std::to_string(num_joints) + ", expected > 0");
    *out = nullptr;
    std::unique_ptr<pup_rig> rig = skeleton_rig(num_joints, joints, parents, names);
    if (!rig) return fail(puppeteer::StatusCode::Internal, "[pup_skin_geometric] out of memory");
    puppeteer::RigOptions ro = to_cpp(options);
    puppeteer::SkinOptions so;
    so.threads = ro.threads;
    so.max_influences = options ? options->max_influences : so.max_influences;
    so.memory_budget = ro.memory_budget;
    so.progress = ro.progress;
    so.log = ro.log;
    auto r = puppeteer::skin_geometric(mesh->mesh, rig->rig.skeleton, so);
    if (!r.ok()) return finish(r.status());
    rig->rig.weights = std::move(r).value();
    *out = rig.release();
    return PUP_OK;
  });
}

int pup_skin_neural(const pup_mesh* mesh, int32_t num_joints, const float* joints, const int32_t* parents,
                    const char* const* names, const char* skin_weights, const char* precision,
                    const pup_rig_options* options, pup_rig** out) {
  return c_guard("pup_skin_neural", [&]() -> int {
    PUP_C_REQUIRE(mesh && out && joints && parents && skin_weights, "pup_skin_neural",
                  "mesh, joints, parents, skin_weights and out must not be NULL");
    PUP_C_REQUIRE(num_joints > 0, "pup_skin_neural", "num_joints: got " + std::to_string(num_joints) + ", expected > 0");
    *out = nullptr;
    std::unique_ptr<pup_rig> rig = skeleton_rig(num_joints, joints, parents, names);
    if (!rig) return fail(puppeteer::StatusCode::Internal, "[pup_skin_neural] out of memory");
    puppeteer::RigOptions ro = to_cpp(options);
    puppeteer::NeuralSkinOptions so;
    so.skin_weights = skin_weights;
    if (precision) so.precision = precision;
    so.threads = ro.threads;
    so.memory_budget = ro.memory_budget;
    if (options && options->points > 0) so.points = options->points;
    if (options && options->resolution > 0) so.resolution = options->resolution;
    so.progress = ro.progress;
    so.log = ro.log;
    auto r = puppeteer::skin_neural(mesh->mesh, rig->rig.skeleton, so);
    if (!r.ok()) return finish(r.status());
    rig->rig.weights = std::move(r).value();
    *out = rig.release();
    return PUP_OK;
  });
}

void pup_rig_free(pup_rig* r) { delete r; }
int32_t pup_rig_num_joints(const pup_rig* r) { return r ? r->rig.skeleton.num_joints() : 0; }
const char* pup_rig_joint_name(const pup_rig* r, int32_t j) {
  if (!r || j < 0 || j >= r->rig.skeleton.num_joints()) return nullptr;
  return r->rig.skeleton.names[size_t(j)].c_str();
}
int32_t pup_rig_joint_parent(const pup_rig* r, int32_t j) {
  if (!r || j < 0 || j >= r->rig.skeleton.num_joints()) return -1;
  return r->rig.skeleton.parents[size_t(j)];
}
int pup_rig_joint_position(const pup_rig* r, int32_t j, float xyz[3]) {
  PUP_C_REQUIRE(r && xyz, "pup_rig_joint_position", "rig and xyz must not be NULL");
  PUP_C_REQUIRE(j >= 0 && j < r->rig.skeleton.num_joints(), "pup_rig_joint_position",
                "joint: got " + std::to_string(j) + ", expected 0.." + std::to_string(r->rig.skeleton.num_joints() - 1));
  for (int k = 0; k < 3; ++k) xyz[k] = r->rig.skeleton.joints[size_t(j)][size_t(k)];
  return PUP_OK;
}
int64_t pup_rig_num_vertices(const pup_rig* r) { return r ? r->rig.weights.num_vertices : 0; }
const float* pup_rig_weights(const pup_rig* r) { return r && !r->rig.weights.w.empty() ? r->rig.weights.w.data() : nullptr; }

int pup_write_rigged_glb(const char* path, const pup_mesh* mesh, const pup_rig* rig, int influences) {
  return c_guard("pup_write_rigged_glb", [&]() -> int {
    PUP_C_REQUIRE(path && mesh && rig, "pup_write_rigged_glb", "path, mesh and rig must not be NULL");
    puppeteer::WriteOptions o;
    if (influences > 0) o.influences = influences;
    return finish(puppeteer::write_rigged_glb(path, mesh->mesh, rig->rig, o));
  });
}

int pup_write_rig_txt(const char* path, const pup_mesh* mesh, const pup_rig* rig) {
  return c_guard("pup_write_rig_txt", [&]() -> int {
    PUP_C_REQUIRE(path && mesh && rig, "pup_write_rig_txt", "path, mesh and rig must not be NULL");
    return finish(puppeteer::write_rig_txt(path, mesh->mesh, rig->rig));
  });
}

int pup_video_load(const char* frames_dir, const char* masks_dir, const char* camera_file, double fps,
                   int max_frames, pup_video** out) {
  return c_guard("pup_video_load", [&]() -> int {
    PUP_C_REQUIRE(frames_dir && out, "pup_video_load", "frames_dir and out must not be NULL");
    *out = nullptr;
    puppeteer::VideoLoadOptions o;
    if (masks_dir) o.masks_dir = masks_dir;
    if (camera_file) o.camera_file = camera_file;
    if (fps > 0) o.fps = fps;
    o.max_frames = max_frames;
    auto r = puppeteer::load_video(frames_dir, o);
    if (!r.ok()) return finish(r.status());
    *out = make<pup_video>(std::move(r).value());
    if (!*out) return fail(puppeteer::StatusCode::Internal, "[pup_video_load] out of memory");
    return PUP_OK;
  });
}

int pup_video_from_rgba(int32_t count, int32_t width, int32_t height, const uint8_t* const* frames,
                        const char* camera_file, double fps, pup_video** out) {
  return c_guard("pup_video_from_rgba", [&]() -> int {
    PUP_C_REQUIRE(out && (frames || count == 0), "pup_video_from_rgba", "frames and out must not be NULL");
    PUP_C_REQUIRE(count >= 0 && width > 0 && height > 0 && width <= 16384 && height <= 16384, "pup_video_from_rgba",
                  "got " + std::to_string(count) + " frames of " + std::to_string(width) + "x" +
                      std::to_string(height) + ", expected count >= 0 and 1..16384 pixels a side");
    *out = nullptr;
    std::unique_ptr<pup_video> v(make<pup_video>());
    if (!v) return fail(puppeteer::StatusCode::Internal, "[pup_video_from_rgba] out of memory");
    if (camera_file) {
      auto cam = puppeteer::load_camera(camera_file);
      if (!cam.ok()) return finish(cam.status());
      v->video.camera = std::move(cam).value();
    }
    const size_t n = size_t(width) * size_t(height) * 4;
    for (int32_t t = 0; t < count; ++t) {
      PUP_C_REQUIRE(frames[t], "pup_video_from_rgba", "frame " + std::to_string(t) + " is NULL");
      puppeteer::Image im;
      im.width = width;
      im.height = height;
      im.rgba.assign(frames[t], frames[t] + n);
      v->video.frames.push_back(std::move(im));
    }
    if (fps > 0) v->video.fps = fps;
    *out = v.release();
    return PUP_OK;
  });
}

void pup_video_free(pup_video* v) { delete v; }
int32_t pup_video_num_frames(const pup_video* v) { return v ? int32_t(v->video.frames.size()) : 0; }

int pup_animate(const pup_mesh* mesh, const pup_rig* rig, const pup_video* video, const pup_animate_options* options,
                pup_animation** out) {
  return c_guard("pup_animate", [&]() -> int {
    PUP_C_REQUIRE(mesh && rig && video && out, "pup_animate", "mesh, rig, video and out must not be NULL");
    *out = nullptr;
    auto r = puppeteer::animate(mesh->mesh, rig->rig, video->video, to_cpp(options));
    if (!r.ok()) return finish(r.status());
    *out = make<pup_animation>(std::move(r).value());
    if (!*out) return fail(puppeteer::StatusCode::Internal, "[pup_animate] out of memory");
    return PUP_OK;
  });
}

void pup_animation_free(pup_animation* a) { delete a; }
int32_t pup_animation_num_frames(const pup_animation* a) { return a ? a->animation.num_frames() : 0; }
int32_t pup_animation_num_joints(const pup_animation* a) { return a ? a->animation.num_joints : 0; }
double pup_animation_fps(const pup_animation* a) { return a ? a->animation.fps : 0; }
const float* pup_animation_rotations(const pup_animation* a) {
  return a && !a->animation.rotations.empty() ? a->animation.rotations[0].data() : nullptr;
}
const float* pup_animation_translations(const pup_animation* a) {
  return a && !a->animation.translations.empty() ? a->animation.translations[0].data() : nullptr;
}

int pup_write_animated_glb(const char* path, const pup_mesh* mesh, const pup_rig* rig, const pup_animation* animation) {
  return c_guard("pup_write_animated_glb", [&]() -> int {
    PUP_C_REQUIRE(path && mesh && rig && animation, "pup_write_animated_glb",
                  "path, mesh, rig and animation must not be NULL");
    return finish(puppeteer::write_animated_glb(path, mesh->mesh, rig->rig, animation->animation));
  });
}

}  // extern "C"
